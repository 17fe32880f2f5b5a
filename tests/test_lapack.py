"""The per-tick inverse and SVD are numpy's own results, bit for bit, and fail as numpy does."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from robot_io import lapack


@pytest.mark.parametrize("n", [6, 12])
def test_same_numbers_as_numpy(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        a = rng.normal(size=(n, n)) * rng.choice([1e-3, 1.0, 50.0], size=(n, 1))
        np.testing.assert_array_equal(lapack.inv(a), np.linalg.inv(a))
        for mine, theirs in zip(lapack.svd(a), np.linalg.svd(a), strict=True):
            np.testing.assert_array_equal(mine, theirs)


def test_a_view_is_read_as_numpy_reads_it():
    j = np.random.default_rng(1).normal(size=(6, 18))
    np.testing.assert_array_equal(lapack.inv(j[:, :6]), np.linalg.inv(j[:, :6]))


def test_singular_matrix_raises_numpys_error():
    with pytest.warns(RuntimeWarning), pytest.raises(np.linalg.LinAlgError):
        lapack.inv(np.zeros((6, 6)))  # the routine's own warning, then numpy's error
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # also when warnings are errors
        with pytest.raises(np.linalg.LinAlgError):
            lapack.inv(np.ones((3, 3)))


def test_svd_of_a_non_finite_matrix_raises_numpys_error():
    a = np.eye(4)
    a[1, 2] = np.nan
    with pytest.warns(RuntimeWarning), pytest.raises(np.linalg.LinAlgError):
        lapack.svd(a)
