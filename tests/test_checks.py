"""The input validators of ``formulations._checks``: real numbers only, counts, and the one form of torque limits."""

from __future__ import annotations

import numpy as np
import pytest

from formulations._checks import as_matrix, as_vector, count, finite, real_array, torque_limits
from formulations.errors import NonFiniteError, ParameterError, QPHybridError, ShapeError

NAMES = ("left/joint1", "left/joint2")


# --------------------------------------------------------------------------- real numbers only


@pytest.mark.parametrize(
    ("value", "kind"),
    [
        (["1.0", "2.0"], "strings"),
        ([1.0 + 0.0j, 2.0], "complex numbers"),
        ([True, False], "booleans"),
        ([None, 1.0], "objects"),
        ([b"1", b"2"], "bytes"),
    ],
)
def test_vectors_refuse_what_numpy_would_silently_convert(value, kind):
    with pytest.raises(ShapeError, match=f"tau must be a real numeric vector, got {kind}"):
        as_vector(value, 2, "tau")
    with pytest.raises(ShapeError, match=f"M must be a real numeric matrix, got {kind}"):
        as_matrix([value, value], (2, 2), "M")


def test_ragged_input_is_a_shape_error_naming_the_value():
    with pytest.raises(ShapeError, match=r"x must be a real numeric array, got \[\[1\], \[1, 2\]\]"):
        real_array([[1], [1, 2]], "x")


def test_integers_and_floats_are_read_as_floats():
    out = as_vector([1, np.int8(2), np.float32(0.5)], 3, "v")
    assert out.dtype == np.float64 and out.tolist() == [1.0, 2.0, 0.5]
    x = np.arange(3.0)
    assert real_array(x, "x") is x  # no copy on the fast path


@pytest.mark.parametrize("value", ["1.5", b"1", True, np.bool_(False)])
def test_finite_refuses_what_float_would_read_as_a_number(value):
    with pytest.raises(ShapeError, match=r"dt must be a number, got"):
        finite(value, "dt")


@pytest.mark.parametrize("value", [1j, complex(2.0, 0.0), np.complex128(1.0)])
def test_finite_refuses_complex_numbers(value):
    with pytest.raises(ShapeError, match=r"dt must be a real number, got"):
        finite(value, "dt")


def test_finite_accepts_numbers_and_refuses_nan():
    assert finite(np.float32(0.25), "dt") == 0.25 and finite(3, "dt") == 3.0
    with pytest.raises(NonFiniteError, match="dt must be finite, got nan"):
        finite(float("nan"), "dt")


# --------------------------------------------------------------------------- counts


@pytest.mark.parametrize("value", [0, 7, np.int64(3), np.uint8(2)])
def test_count_accepts_non_negative_integers(value):
    assert count(value, "steps") == int(value) and type(count(value, "steps")) is int


@pytest.mark.parametrize("value", [-1, 2.0, 2.5, "3", True, None, np.float64(1.0)])
def test_count_refuses_anything_else(value):
    with pytest.raises(ParameterError, match=r"steps must be a non-negative integer, got"):
        count(value, "steps")


# --------------------------------------------------------------------------- torque limits


def test_a_scalar_is_symmetric_on_every_joint():
    lo, hi = torque_limits(30.0, 2, NAMES)
    np.testing.assert_array_equal(lo, [-30.0, -30.0])
    np.testing.assert_array_equal(hi, [30.0, 30.0])


@pytest.mark.parametrize("value", [(30.0, 40.0), [30.0, 40.0], np.array([30.0, 40.0])])
def test_a_tuple_is_per_joint_like_a_list_never_a_box(value):
    lo, hi = torque_limits(value, 2, NAMES)
    np.testing.assert_array_equal(lo, [-30.0, -40.0])
    np.testing.assert_array_equal(hi, [30.0, 40.0])


def test_an_explicit_box_as_a_dict_or_two_rows():
    lo, hi = torque_limits({"lower": [-10.0, 0.0], "upper": 20.0}, 2, NAMES)
    np.testing.assert_array_equal(lo, [-10.0, 0.0])
    np.testing.assert_array_equal(hi, [20.0, 20.0])
    lo, hi = torque_limits([[-10.0, 0.0], [20.0, 5.0]], 2, NAMES)
    np.testing.assert_array_equal(lo, [-10.0, 0.0])
    np.testing.assert_array_equal(hi, [20.0, 5.0])


def test_zero_and_infinite_bounds_are_allowed():
    lo, hi = torque_limits([0.0, np.inf], 2, NAMES)
    np.testing.assert_array_equal(lo, [0.0, -np.inf])
    np.testing.assert_array_equal(hi, [0.0, np.inf])


@pytest.mark.parametrize(
    ("value", "error", "message"),
    [
        ([30.0, -1.0], ParameterError, r"must be >= 0 .*negative at joints 'left/joint2'"),
        (-5.0, ParameterError, r"must be >= 0"),
        ([30.0, np.nan], NonFiniteError, r"NaN at joints 'left/joint2'"),
        ([30.0, 40.0, 50.0], ShapeError, r"a scalar or have shape \(2,\) \(one value per joint\), got shape \(3,\)"),
        ("30", ShapeError, r"real numeric array, got strings"),
        ([30.0 + 1j, 4.0], ShapeError, r"got complex numbers"),
        ({"lower": -1.0}, ParameterError, r"exactly the keys 'lower' and 'upper', got \['lower'\]"),
        (
            {"lower": [0.0, 5.0], "upper": [1.0, 4.0]},
            ParameterError,
            r"lower <= upper; violated at joints 'left/joint2'",
        ),
        (np.zeros((3, 2)), ShapeError, r"shape \(2, 2\) \(rows lower, upper\), got \(3, 2\)"),
    ],
)
def test_bad_torque_limits_name_the_value(value, error, message):
    with pytest.raises(error, match=message) as exc:
        torque_limits(value, 2, NAMES)
    assert isinstance(exc.value, QPHybridError)


def test_torque_limits_need_one_name_per_joint():
    with pytest.raises(ShapeError, match="1 joint names given for 2 joints"):
        torque_limits(1.0, 2, NAMES[:1])
