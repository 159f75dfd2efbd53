"""Where a study's points are evaluated: serially, on a local process pool, or on Dask.

The same kernel (a picklable function ``point -> row``) runs under each.
Points travel in chunks to keep the per-task overhead small, results come back
with their index and are put in study order, so the table does not depend on
the executor or on the order in which workers finish.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from tqdm.auto import tqdm

from formulations._checks import count
from formulations.errors import ParameterError, QPHybridError, UnknownNameError

Kernel = Callable[[dict[str, Any]], dict[str, Any]]
EXECUTORS = ("serial", "local", "dask")
#: Seconds to wait for a Dask scheduler at a given address.
CONNECT_TIMEOUT = 10.0


class ClusterUnreachableError(QPHybridError, ConnectionError):
    """The Dask scheduler at the given address did not answer within :data:`CONNECT_TIMEOUT`."""


def _run_chunk(kernel: Kernel, chunk: Sequence[tuple[int, dict[str, Any]]]) -> list[tuple[int, dict[str, Any]]]:
    return [(k, kernel(point)) for k, point in chunk]


def _chunks(points: Sequence[dict[str, Any]], size: int) -> Iterator[list[tuple[int, dict[str, Any]]]]:
    indexed = list(enumerate(points))
    for start in range(0, len(indexed), size):
        yield indexed[start : start + size]


def _chunk_size(n_points: int, n_workers: int, chunk_size: int | None) -> int:
    if chunk_size is not None:
        if count(chunk_size, "chunk_size") == 0:
            raise ParameterError(f"chunk_size must be > 0, got {chunk_size}")
        return chunk_size
    return max(1, min(500, n_points // (8 * max(1, n_workers)) or 1))


def evaluate(
    kernel: Kernel,
    points: Sequence[dict[str, Any]],
    *,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    chunk_size: int | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Evaluate ``kernel`` at every point and return the rows in the points' order.

    ``executor``: ``"serial"`` (this process), ``"local"`` (a process pool over
    ``workers`` cores, default all), or ``"dask"`` (a ``dask.distributed``
    cluster at ``address``, e.g. ``"tcp://10.0.0.5:8786"``; without an address
    an embedded ``LocalCluster`` with ``workers`` single-threaded worker
    processes is started on loopback and closed afterwards).
    """
    if executor not in EXECUTORS:
        raise UnknownNameError("executor", executor, EXECUTORS)
    if workers is not None and count(workers, "workers") == 0:
        raise ParameterError(f"workers must be > 0, got {workers}")
    n_workers = workers or os.cpu_count() or 1
    rows: list[dict[str, Any] | None] = [None] * len(points)
    bar = tqdm(total=len(points), disable=not progress, unit="pt", desc=f"study ({executor})")
    size = _chunk_size(len(points), n_workers, chunk_size)
    try:
        if executor == "serial":
            for chunk in _chunks(points, size):
                for k, row in _run_chunk(kernel, chunk):
                    rows[k] = row
                bar.update(len(chunk))
        elif executor == "local":
            with ProcessPoolExecutor(max_workers=n_workers) as pool:
                futures = [pool.submit(_run_chunk, kernel, chunk) for chunk in _chunks(points, size)]
                for future in as_completed(futures):
                    done = future.result()
                    for k, row in done:
                        rows[k] = row
                    bar.update(len(done))
        else:
            _evaluate_dask(kernel, points, size, n_workers, address, rows, bar)
    finally:
        bar.close()
    missing = [k for k, row in enumerate(rows) if row is None]
    if missing:
        raise RuntimeError(f"{len(missing)} points were not evaluated (first: {missing[:5]})")
    return [row for row in rows if row is not None]


def _evaluate_dask(
    kernel: Kernel,
    points: Sequence[dict[str, Any]],
    size: int,
    n_workers: int,
    address: str | None,
    rows: list[dict[str, Any] | None],
    bar: Any,
) -> None:
    try:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
    except ImportError as exc:  # pragma: no cover - dask is a dependency
        raise ParameterError("executor='dask' needs dask.distributed: pip install 'dask[distributed]'") from exc
    cluster = None
    if address is None:
        cluster = LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        )
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout=f"{CONNECT_TIMEOUT}s")
        except (OSError, TimeoutError) as exc:
            raise ClusterUnreachableError(
                f"cannot reach the Dask scheduler at {address!r} within {CONNECT_TIMEOUT:g} s ({exc}); "
                "start one with 'dask scheduler' on that host, or leave out the address for a local cluster"
            ) from exc
    try:
        futures = [client.submit(_run_chunk, kernel, chunk, pure=False) for chunk in _chunks(points, size)]
        for future in dask_completed(futures):
            done = future.result()
            for k, row in done:
                rows[k] = row
            bar.update(len(done))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
