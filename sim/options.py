"""Checks of the options every command takes (step, duration, Dask address), made before any work starts.

Each raises :class:`sim.runlog.ScenarioError` (a :class:`~formulations.errors.ParameterError`) whose
message names the option and its value; the CLI prints it as one line and exits with code 2.

- :func:`check_step`: a finite ``dt > 0`` that does not exceed the largest step the law accepts
  (a :class:`StepLimit`, computed by each scenario from its gains, see :func:`zoh_limit`);
- :func:`check_duration`: a finite duration of at least ``min_steps`` steps; returns the step count;
- :func:`check_address`: a Dask scheduler address that accepts a TCP connection within a short timeout.
"""

from __future__ import annotations

import math
import socket
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from formulations._checks import finite
from formulations.errors import QPHybridError
from sim.runlog import ScenarioError

#: More steps than this in one run is refused (the run would not finish, and its history would not fit in memory).
MAX_STEPS = 100_000_000
#: Seconds to wait for a Dask scheduler to accept a connection.
ADDRESS_TIMEOUT = 3.0
#: The largest ``rate * dt`` accepted on a closed-loop mode (:func:`zoh_limit`); 2 is the stability limit.
ZOH_LIMIT = 1.5

__all__ = [
    "ADDRESS_TIMEOUT",
    "MAX_STEPS",
    "StepLimit",
    "check_address",
    "check_duration",
    "check_step",
    "sliding_limit",
    "tracking_limit",
    "zoh_limit",
]


class StepLimit(NamedTuple):
    """The largest step ``dt_max`` [s] a law accepts, and why: ``reason`` names the law and the mode,
    e.g. ``"law 'robust_adaptive': its sliding mode ... needs rate * dt <= 1.5, dt <= 0.00113 s"``."""

    dt_max: float
    reason: str


def zoh_limit(rate: float, what: str) -> StepLimit:
    """The limit ``dt <= 1.5 / rate`` of a closed-loop mode decaying at ``rate`` [1/s] under a zero-order hold.

    The control torque is held over a step; on the error mode ``x' = -rate x`` the sampled loop is
    ``x_{k+1} = (1 - rate dt) x_k``: stable for ``rate dt < 2``, and halving the error at least every
    step for ``rate dt <= 1.5`` (:data:`ZOH_LIMIT`).  The margin matters: the cooperative robust adaptive
    law (rate 1332 1/s) tracks to 0.5 mm at dt = 1.1 ms and loses the box at 1.5 ms (rate dt = 2.0).
    ``what`` names the law and where the rate comes from.
    """
    dt_max = ZOH_LIMIT / rate
    return StepLimit(dt_max, f"{what} = {rate:.4g} 1/s needs rate * dt <= {ZOH_LIMIT:g}, dt <= {dt_max:.3g} s")


def tracking_limit(law: str, k_p: float, k_v: float) -> StepLimit:
    """The limit of a computed-torque law: its error mode ``s^2 + k_v s + k_p``, the fastest root as the rate."""
    from sim.stability import mode_roots

    rate = max(abs(r) for r in mode_roots(k_p, k_v))
    return zoh_limit(rate, f"law {law!r}: its tangent error mode s^2 + {k_v:g} s + {k_p:g}")


def sliding_limit(law: str, k: float, M_t: NDArray[np.float64], what: str) -> StepLimit:
    """The limit of a robust adaptive law ``-k s``: its sliding variable decays at ``k / lambda_min(M_t)``.

    ``M_t`` is the tangent block ``E_t^T M E_t`` of the constraint-space inertia (``what`` names it).
    """
    m_t = float(np.linalg.eigvalsh(M_t)[0])
    return zoh_limit(k / m_t, f"law {law!r}: its sliding mode k / lambda_min({what}) = {k:g} / {m_t:.4g}")


def _number(value: object, option: str) -> float:
    try:
        return finite(value, option)  # type: ignore[arg-type]
    except QPHybridError as exc:
        raise ScenarioError(f"{option} must be a finite number, got {value!r}") from exc


def check_step(dt: object, limits: Iterable[StepLimit] = (), *, option: str = "--dt") -> float:
    """``dt`` as a float if it is finite, > 0 and at most every limit's ``dt_max``; else :class:`ScenarioError`
    naming the tightest limit exceeded."""
    x = _number(dt, option)
    if x <= 0.0:
        raise ScenarioError(f"{option} must be > 0 s, got {x:g}")
    for limit in sorted(limits, key=lambda lim: lim.dt_max):
        if x > limit.dt_max:
            raise ScenarioError(
                f"{option} {x:g} s is too large for {limit.reason}; use {option} {_round_down(limit.dt_max)} or less"
            )
    return x


def _round_down(x: float) -> str:
    """``x`` rounded down to two significant digits, as text (a step that is surely below the limit)."""
    e = math.floor(math.log10(x)) - 1
    return f"{math.floor(x / 10.0**e) * 10.0**e:.{max(0, -e)}f}"


def check_duration(duration: object, dt: float, *, min_steps: int = 1, option: str = "--duration") -> int:
    """The number of steps ``round(duration / dt)`` if ``duration`` is finite and gives ``min_steps`` to
    :data:`MAX_STEPS` steps; else :class:`ScenarioError`."""
    x = _number(duration, option)
    if x <= 0.0:
        raise ScenarioError(f"{option} must be > 0 s, got {x:g}")
    ratio = x / dt
    if not ratio <= MAX_STEPS:
        raise ScenarioError(f"{option} {x:g} s is {ratio:.3g} steps of dt = {dt:g} s, more than {MAX_STEPS:.0e}")
    steps = round(ratio)
    if steps < min_steps:
        need = f"{min_steps} steps" if min_steps > 1 else "one step"
        raise ScenarioError(
            f"{option} {x:g} s is shorter than {need} of dt = {dt:g} s; give at least {min_steps * dt:g}"
        )
    return steps


def check_address(address: str, *, timeout: float = ADDRESS_TIMEOUT) -> str:
    """``address`` (``scheme://HOST:PORT``) if a TCP connection to it opens within ``timeout`` s.

    Else :class:`ScenarioError` saying why (refused, timed out, unknown host).
    """
    hostport = address.split("://", 1)[-1]
    host, _, port_text = hostport.rpartition(":")
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not host or not 0 < port < 65536:
        raise ScenarioError(f"--address must be HOST:PORT with a port in 1..65535, got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), port), timeout=timeout):
            pass
    except OSError as exc:
        why = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise ScenarioError(
            f"cannot reach the Dask scheduler at --address {address} within {timeout:g} s ({why}); "
            "start it with 'dask scheduler' on that host"
        ) from exc
    return address
