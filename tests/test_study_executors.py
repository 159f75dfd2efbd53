"""Study points and executors: deterministic points, the same rows from every executor, clear errors."""

from __future__ import annotations

import math

import pytest

from formulations.errors import NonFiniteError, ParameterError, ShapeError, UnknownNameError
from qphybrid.studies.executors import evaluate
from qphybrid.studies.spec import Study, Uniform


def kernel(point):
    """A picklable kernel (module level, so worker processes can import it)."""
    return {"y": math.sin(point["x"]) * point["c"], "c": point["c"]}


def test_grid_points_are_every_combination_in_order():
    study = Study({"x": [0.0, 1.0], "c": [1, 2, 3]}, fixed={"solver": "daqp"})
    points = study.points()
    assert len(study) == len(points) == 6
    assert points[0] == {"solver": "daqp", "x": 0.0, "c": 1}
    assert [p["c"] for p in points] == [1, 2, 3, 1, 2, 3]


def test_random_points_depend_only_on_the_seed():
    study = Study({"x": Uniform(0.0, 2.0), "c": [1, 2]}, kind="random", samples=50, seed=7)
    again = Study({"x": Uniform(0.0, 2.0), "c": [1, 2]}, kind="random", samples=50, seed=7)
    other = Study({"x": Uniform(0.0, 2.0), "c": [1, 2]}, kind="random", samples=50, seed=8)
    assert study.points() == again.points() != other.points()
    assert all(0.0 <= p["x"] <= 2.0 for p in study.points())


@pytest.mark.parametrize("executor", ["local", "dask"])
def test_every_executor_gives_the_serial_rows(executor):
    points = Study({"x": Uniform(0.0, 3.0), "c": [1, 2]}, kind="random", samples=40, seed=1).points()
    serial = evaluate(kernel, points, executor="serial", progress=False)
    assert serial == [kernel(p) for p in points]
    rows = evaluate(kernel, points, executor=executor, workers=2, chunk_size=7, progress=False)
    assert rows == serial


def test_bad_studies_and_executors():
    with pytest.raises(UnknownNameError, match=r"unknown executor 'spark'.*'serial', 'local', 'dask'"):
        evaluate(kernel, [{"x": 0.0, "c": 1}], executor="spark")
    with pytest.raises(ParameterError, match="workers must be > 0, got 0"):
        evaluate(kernel, [{"x": 0.0, "c": 1}], workers=0)
    with pytest.raises(UnknownNameError, match="unknown study kind 'sobol'"):
        Study({"x": [1.0]}, kind="sobol")
    with pytest.raises(ParameterError, match=r"parameters \['x'\] are both swept and fixed"):
        Study({"x": [1.0]}, fixed={"x": 2.0})
    with pytest.raises(ParameterError, match="grid parameter 'x' needs explicit values"):
        Study({"x": Uniform(0.0, 1.0)})
    with pytest.raises(ParameterError, match="a random study needs samples > 0, got 0"):
        Study({"x": Uniform(0.0, 1.0)}, kind="random")
    with pytest.raises(ParameterError, match=r"Uniform needs low <= high, got low=2\.0, high=1\.0"):
        Uniform(2.0, 1.0)
    with pytest.raises(NonFiniteError, match="Uniform high must be finite, got inf"):
        Uniform(0.0, float("inf"))
    with pytest.raises(ShapeError, match="Uniform low must be a number, got 'a'"):
        Uniform("a", 1.0)  # type: ignore[arg-type]
    for bad in (2.5, -1, "3"):
        with pytest.raises(ParameterError, match="samples must be a non-negative integer"):
            Study({"x": Uniform(0.0, 1.0)}, kind="random", samples=bad)  # type: ignore[arg-type]
        with pytest.raises(ParameterError, match="seed must be a non-negative integer"):
            Study({"x": [1.0]}, seed=bad)  # type: ignore[arg-type]
        with pytest.raises(ParameterError, match="workers must be a non-negative integer"):
            evaluate(kernel, [{"x": 0.0, "c": 1}], workers=bad)  # type: ignore[arg-type]
