"""spl/runs/npy_rows.py: rows read through the file equal numpy's own indexing, bad files are named."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl.errors import InputFormatError
from spl.runs.npy_rows import NpyRows


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 40),
    cols=st.integers(1, 7),
    dtype=st.sampled_from(["uint8", "float32", "int64"]),
    picks=st.lists(st.integers(-40, 39), max_size=30),
    bounds=st.tuples(st.integers(-45, 45), st.integers(-45, 45)),
)
def test_rows_equal_numpys_indexing(tmp_path_factory, n, cols, dtype, picks, bounds):
    array = (np.arange(n * cols * 3).reshape(n, cols, 3) * 7 % 251).astype(dtype)
    path = tmp_path_factory.mktemp("rows") / "a.npy"
    np.save(path, array)
    rows = NpyRows(path)
    assert len(rows) == n and rows.shape == array.shape and rows.dtype == array.dtype
    picks = [p for p in picks if -n <= p < n]  # unsorted, repeated and negative rows
    np.testing.assert_array_equal(rows[np.array(picks, dtype=np.int64)], array[np.array(picks, dtype=np.int64)])
    np.testing.assert_array_equal(rows[bounds[0] : bounds[1]], array[bounds[0] : bounds[1]])
    np.testing.assert_array_equal(rows[::2], array[::2])
    np.testing.assert_array_equal(rows[n - 1], array[n - 1])


def test_a_truncated_file_is_named_before_any_row_is_read(tmp_path):
    path = tmp_path / "images.npy"
    np.save(path, np.ones((10, 4, 5), np.uint8))
    with open(path, "r+b") as fh:
        fh.truncate(path.stat().st_size - 7)
    with pytest.raises(InputFormatError, match=r"images\.npy holds .* bytes, .* expected for 10 rows"):
        NpyRows(path)


def test_not_an_npy_file_is_named(tmp_path):
    path = tmp_path / "images.npy"
    path.write_bytes(b"not numpy at all")
    with pytest.raises(InputFormatError, match=r"images\.npy is not a readable \.npy file"):
        NpyRows(path)


def test_out_of_range_rows_raise_index_error(tmp_path):
    np.save(tmp_path / "a.npy", np.zeros((3, 2)))
    with pytest.raises(IndexError, match="out of range for 3 rows"):
        NpyRows(tmp_path / "a.npy")[np.array([0, 3])]


def test_a_pickled_reader_opens_its_own_file(tmp_path):
    np.save(tmp_path / "a.npy", np.arange(12).reshape(4, 3))
    rows = NpyRows(tmp_path / "a.npy")
    rows[0:1]  # opens the descriptor
    copy = pickle.loads(pickle.dumps(rows))
    assert copy._fd is None
    np.testing.assert_array_equal(copy[np.array([3, 1])], [[9, 10, 11], [3, 4, 5]])
