"""What a study is: named parameters swept on a grid or sampled at random, one row per point.

The points are generated up front, in the calling process, from the study alone
(and its ``seed`` for random samples), so the same study gives the same points
in the same order whichever executor evaluates them.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formulations._checks import count, finite
from formulations.errors import ParameterError, UnknownNameError


@dataclass(frozen=True)
class Uniform:
    """A parameter drawn uniformly from ``[low, high]`` in random studies."""

    low: float
    high: float

    def __post_init__(self) -> None:
        low, high = finite(self.low, "Uniform low"), finite(self.high, "Uniform high")
        if high < low:
            raise ParameterError(f"Uniform needs low <= high, got low={low}, high={high}")


@dataclass(frozen=True)
class Study:
    """A parameter sweep.

    Parameters
    ----------
    parameters:
        ``name -> values``.  On a ``"grid"`` every combination is a point (the
        first parameter varies slowest).  In a ``"random"`` study each value is
        a :class:`Uniform` range or a sequence of choices, sampled ``samples``
        times with ``numpy.random.default_rng(seed)``.
    fixed:
        values shared by every point (e.g. the solver).
    kind:
        ``"grid"`` or ``"random"``.
    """

    parameters: Mapping[str, Sequence[Any] | Uniform]
    fixed: Mapping[str, Any] = field(default_factory=dict)
    kind: str = "grid"
    samples: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in ("grid", "random"):
            raise UnknownNameError("study kind", self.kind, ("grid", "random"))
        if not self.parameters:
            raise ParameterError("a study needs at least one parameter")
        clash = sorted(set(self.parameters) & set(self.fixed))
        if clash:
            raise ParameterError(f"parameters {clash} are both swept and fixed")
        for name, values in self.parameters.items():
            if isinstance(values, Uniform):
                if self.kind == "grid":
                    raise ParameterError(f"grid parameter {name!r} needs explicit values, not {values}")
            elif len(values) == 0:
                raise ParameterError(f"parameter {name!r} has no values")
        count(self.seed, "seed")
        if self.kind == "random" and count(self.samples, "samples") == 0:
            raise ParameterError(f"a random study needs samples > 0, got {self.samples}")

    def __len__(self) -> int:
        if self.kind == "random":
            return self.samples
        return int(np.prod([0 if isinstance(v, Uniform) else len(v) for v in self.parameters.values()]))

    def points(self) -> list[dict[str, Any]]:
        """Every point as a dict (the fixed values included), in a deterministic order."""
        names = list(self.parameters)
        if self.kind == "grid":
            axes: list[Sequence[Any]] = []
            for n in names:
                values = self.parameters[n]
                axes.append([] if isinstance(values, Uniform) else values)  # Uniform is refused on grids
            combos = itertools.product(*axes)
            return [{**self.fixed, **dict(zip(names, combo, strict=True))} for combo in combos]
        rng = np.random.default_rng(self.seed)
        columns: dict[str, list[Any]] = {}
        for name in names:
            values = self.parameters[name]
            if isinstance(values, Uniform):
                columns[name] = [float(x) for x in rng.uniform(values.low, values.high, self.samples)]
            else:
                picks = rng.integers(0, len(values), self.samples)
                columns[name] = [values[int(k)] for k in picks]
        return [{**self.fixed, **{n: columns[n][k] for n in names}} for k in range(self.samples)]
