"""Elementary functions whose last bits do not depend on the CPU: the C library's, element by element.

NumPy computes `arctan2`, `arctan`, `arcsin`, `exp`, `log`, `power`, `tan` (and so `np.angle` and
SciPy's Gaussian kernels and `Rotation.as_euler`) with SIMD loops chosen from the CPU at import:
on an AVX-512 machine its `X86_V4` loops round otherwise than the `X86_V3` ones of an AVX2 machine
(`spl doctor`'s probes; this made the twin's ground-truth poses, and from them 01-07, differ in
their 14th digits between the two). glibc's scalar libm is multi-versioned only up to FMA/AVX2,
so every x86-64-v3 machine computes these the same. They are for small arrays (route poses,
kernels, interpolated scan poses: ~0.1 µs per element), not for per-point hot paths.

`sin` and `cos` are here too: NumPy's float64 loops for them agree across the two levels today,
but nothing promises it, and the poses' rotations are built from them.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

_UNARY = {name: np.frompyfunc(getattr(math, name), 1, 1) for name in ("sin", "cos", "atan", "asin", "exp", "sqrt")}
_ATAN2 = np.frompyfunc(math.atan2, 2, 1)
_HYPOT = np.frompyfunc(math.hypot, 2, 1)


def _float(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float64)


def _unary(name: str, x) -> np.ndarray:
    return np.asarray(_UNARY[name](_float(x)), dtype=np.float64)


def sin(x) -> np.ndarray:
    return _unary("sin", x)


def cos(x) -> np.ndarray:
    return _unary("cos", x)


def arctan(x) -> np.ndarray:
    return _unary("atan", x)


def arcsin(x) -> np.ndarray:
    return _unary("asin", x)


def exp(x) -> np.ndarray:
    return _unary("exp", x)


def arctan2(y, x) -> np.ndarray:
    return np.asarray(_ATAN2(_float(y), _float(x)), dtype=np.float64)


def hypot(x, y) -> np.ndarray:
    return np.asarray(_HYPOT(_float(x), _float(y)), dtype=np.float64)


def wrap_angle(angle) -> np.ndarray:
    """Angles wrapped to (-pi, pi], as `np.angle(np.exp(1j * angle))` gives them."""
    angle = _float(angle)
    return arctan2(sin(angle), cos(angle))


def gaussian_kernel(sigma: float, truncate: float = 4.0) -> np.ndarray:
    """SciPy's order-0 Gaussian kernel (radius `int(truncate * sigma + 0.5)`), normalised by an
    exactly rounded sum."""
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0, got {sigma!r}")
    radius = int(truncate * float(sigma) + 0.5)
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    phi = exp(-0.5 / (float(sigma) * float(sigma)) * x * x)
    return phi / math.fsum(phi.tolist())


def gaussian_filter1d(values, sigma: float, axis: int = -1, mode: str = "reflect", truncate: float = 4.0) -> np.ndarray:
    """`scipy.ndimage.gaussian_filter1d` (order 0) with `gaussian_kernel`'s weights: SciPy's
    correlation is compiled C without run-time dispatch, its kernel is NumPy's `exp`."""
    weights = gaussian_kernel(sigma, truncate)[::-1]
    return ndimage.correlate1d(_float(values), weights, axis=axis, mode=mode, origin=0)


def gaussian_filter(values, sigma: float, mode: str = "reflect", truncate: float = 4.0) -> np.ndarray:
    """`scipy.ndimage.gaussian_filter` (order 0, one sigma): `gaussian_filter1d` along each axis in turn."""
    out = _float(values)
    for axis in range(out.ndim):
        out = gaussian_filter1d(out, sigma, axis=axis, mode=mode, truncate=truncate)
    return out
