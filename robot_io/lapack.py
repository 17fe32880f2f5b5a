"""numpy.linalg's inverse and SVD without its per-call wrapper, for the per-tick path.

np.linalg.inv and np.linalg.svd check types, enter an error state and wrap their result on every
call: about 10 µs on the 6×6 and 12×12 matrices a tick solves, more than the routine takes. These
call the same LAPACK gufunc with the same signature, so their numbers are numpy's bit for bit.
A routine that fails leaves NaN (and warns); then numpy's own call runs and raises its LinAlgError.
"""

from __future__ import annotations

import numpy as np

try:  # numpy ≥ 2: the gufuncs np.linalg itself calls
    from numpy.linalg import _umath_linalg as _gufuncs
except ImportError:  # pragma: no cover - another numpy layout: the public calls
    _gufuncs = None


def inv(a: np.ndarray) -> np.ndarray:
    """np.linalg.inv(a) of a float64 square matrix."""
    if _gufuncs is None:
        return np.linalg.inv(a)
    try:
        out = _gufuncs.inv(a, signature="d->d")
    except RuntimeWarning:  # warnings as errors: the failure's warning
        return np.linalg.inv(a)
    if out[0, 0] != out[0, 0]:  # NaN: singular
        return np.linalg.inv(a)
    return out


def svd(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """np.linalg.svd(a) (full matrices) of a float64 matrix: u, s, vt."""
    if _gufuncs is None:
        return tuple(np.linalg.svd(a))
    try:
        u, s, vt = _gufuncs.svd_f(a, signature="d->ddd")
    except RuntimeWarning:  # warnings as errors: the failure's warning
        return tuple(np.linalg.svd(a))
    if s[0] != s[0]:  # NaN: did not converge
        return tuple(np.linalg.svd(a))
    return u, s, vt


__all__ = ["inv", "svd"]
