"""spl/geometry/libm.py: the C library's elementary functions element by element, and the Gaussian filters on
their kernel: each equal to the explicit loop over `math`, and to NumPy's and SciPy's within rounding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy import ndimage

from spl.geometry import libm

finite = st.floats(-1e3, 1e3, allow_nan=False)
vectors = hnp.arrays(np.float64, st.integers(0, 40), elements=finite)

UNARY = {  # libm function, math's, NumPy's
    "sin": (libm.sin, math.sin, np.sin),
    "cos": (libm.cos, math.cos, np.cos),
    "arctan": (libm.arctan, math.atan, np.arctan),
    "exp": (libm.exp, math.exp, np.exp),
}


@pytest.mark.parametrize("name", list(UNARY))
@settings(max_examples=60, deadline=None)
@given(x=vectors)
def test_each_function_is_maths_element_by_element(name, x):
    ours, scalar, numpy_version = UNARY[name]
    if name == "exp":
        x = np.clip(x, -700, 700)
    got = ours(x)
    assert got.dtype == np.float64 and got.shape == x.shape
    assert got.tolist() == [scalar(v) for v in x.tolist()]
    np.testing.assert_allclose(got, numpy_version(x), rtol=4e-16, atol=1e-300)  # both within an ulp or so


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.float64, (2, 17), elements=finite))
def test_two_argument_functions_are_maths(yx):
    y, x = yx
    assert libm.arctan2(y, x).tolist() == [math.atan2(a, b) for a, b in zip(y.tolist(), x.tolist(), strict=True)]
    assert libm.hypot(y, x).tolist() == [math.hypot(a, b) for a, b in zip(y.tolist(), x.tolist(), strict=True)]
    np.testing.assert_allclose(libm.arctan2(y, x), np.arctan2(y, x), rtol=4e-16, atol=1e-15)
    assert libm.arcsin(np.clip(x / 1e3, -1, 1)).tolist() == [math.asin(v) for v in np.clip(x / 1e3, -1, 1).tolist()]


def test_scalars_and_shapes_are_kept():
    assert libm.sin(0.5).shape == () and float(libm.sin(0.5)) == math.sin(0.5)
    assert libm.arctan2(np.ones((2, 3)), 2.0).shape == (2, 3)
    assert libm.exp([]).shape == (0,)


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.float64, st.integers(1, 30), elements=st.floats(-50, 50)))
def test_wrap_angle_is_numpys_angle_of_the_phasor(angle):
    wrapped = libm.wrap_angle(angle)
    assert np.all(wrapped > -np.pi - 1e-15) and np.all(wrapped <= np.pi + 1e-15)
    np.testing.assert_allclose(wrapped, np.angle(np.exp(1j * angle)), atol=1e-13)


@pytest.mark.parametrize("mode", ["reflect", "nearest"])
@settings(max_examples=40, deadline=None)
@given(
    values=hnp.arrays(np.float64, st.tuples(st.integers(1, 60), st.integers(1, 4)), elements=st.floats(-100, 100)),
    sigma=st.floats(0.3, 25.0),
)
def test_gaussian_filter1d_is_scipys(mode, values, sigma):
    got = libm.gaussian_filter1d(values, sigma, axis=0, mode=mode)
    np.testing.assert_allclose(got, ndimage.gaussian_filter1d(values, sigma, axis=0, mode=mode), rtol=1e-12, atol=1e-11)
    kernel = libm.gaussian_kernel(sigma)
    assert len(kernel) == 2 * int(4.0 * sigma + 0.5) + 1 and math.fsum(kernel.tolist()) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_array_equal(kernel, kernel[::-1])  # symmetric: exp of the same squares either side


def test_gaussian_filter_is_scipys_on_a_grid():
    field = np.random.default_rng(0).standard_normal((37, 23))
    np.testing.assert_allclose(libm.gaussian_filter(field, 2.5), ndimage.gaussian_filter(field, 2.5), atol=1e-14)


def test_a_non_positive_sigma_is_refused():
    with pytest.raises(ValueError, match="sigma must be > 0"):
        libm.gaussian_kernel(0.0)
