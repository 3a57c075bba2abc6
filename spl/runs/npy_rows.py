"""Rows of a large .npy file read through the file, not through a memory map.

A memory map of 04's 2.8 GB `images.npy` counts every page it touched as resident memory of
the process that mapped it (05_train peaked at 3.55 GB with one process; two training workers
would each count the same pages). `NpyRows` reads the requested rows with `os.pread` into a
fresh array, so the pages stay in the page cache, shared and droppable, and a process holds
only the rows it asked for. Reading a consecutive run of rows is one call.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from spl.errors import InputFormatError


class NpyRows:
    """Read-only rows of an .npy file (C order): `rows[i]`, `rows[a:b]`, `rows[int_array]`, `len(rows)`."""

    def __init__(self, path: str | os.PathLike):
        self._fd: int | None = None
        self.path = Path(path)
        with open(self.path, "rb") as fh:
            try:
                version = np.lib.format.read_magic(fh)
                read_header = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
                if version not in read_header:
                    raise ValueError(f"format version {version} (1.0 or 2.0 expected)")
                shape, fortran, dtype = read_header[version](fh)
            except ValueError as err:
                raise InputFormatError(f"{self.path} is not a readable .npy file: {err}") from None
            self.offset = fh.tell()
        if fortran or not shape:
            raise InputFormatError(f"{self.path}: expected a C-ordered array of rows, got shape {shape}")
        self.shape, self.dtype = tuple(shape), np.dtype(dtype)
        self.row_bytes = int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize
        expected = self.offset + self.shape[0] * self.row_bytes
        size = self.path.stat().st_size
        if size < expected:
            raise InputFormatError(
                f"{self.path} holds {size} bytes, {expected} expected for {self.shape[0]} rows of "
                f"{self.shape[1:]} {self.dtype} (a truncated file: rewrite it with the stage that writes it)"
            )

    def __len__(self) -> int:
        return self.shape[0]

    def __getstate__(self) -> dict:  # a pool task gets the path, not the descriptor
        return {**self.__dict__, "_fd": None}

    def _read(self, start: int, count: int, out: np.ndarray) -> None:
        if self._fd is None:
            self._fd = os.open(self.path, os.O_RDONLY)
        view = memoryview(out).cast("B")
        done, want, position = 0, count * self.row_bytes, self.offset + start * self.row_bytes
        while done < want:
            n = os.preadv(self._fd, [view[done:]], position + done)
            if n <= 0:
                raise InputFormatError(f"{self.path}: file ended while reading rows {start}..{start + count - 1}")
            done += n

    def __getitem__(self, index) -> np.ndarray:
        if isinstance(index, slice):
            start, stop, step = index.indices(len(self))
            if step != 1:
                return self[np.arange(start, stop, step)]
            out = np.empty((max(stop - start, 0), *self.shape[1:]), dtype=self.dtype)
            if len(out):
                self._read(start, len(out), out)
            return out
        if np.ndim(index) == 0:
            return self[int(index) : int(index) + 1][0]
        return self.take(np.asarray(index, dtype=np.int64))

    def take(self, rows: np.ndarray) -> np.ndarray:
        """The given rows in the given order; each run of consecutive rows (in sorted order) is one read."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        if len(rows) and (rows.min() < -len(self) or rows.max() >= len(self)):
            raise IndexError(f"row index out of range for {len(self)} rows of {self.path}")
        rows = np.where(rows < 0, rows + len(self), rows)
        order = np.argsort(rows, kind="stable")
        ordered = rows[order]
        out = np.empty((len(rows), *self.shape[1:]), dtype=self.dtype)
        unique = np.unique(ordered)
        block = np.empty((len(unique), *self.shape[1:]), dtype=self.dtype)
        breaks = np.flatnonzero(np.diff(unique) != 1) + 1
        for run in np.split(np.arange(len(unique)), breaks):
            if len(run):
                self._read(int(unique[run[0]]), len(run), block[run[0] : run[-1] + 1])
        out[order] = block[np.searchsorted(unique, ordered)]
        return out

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __del__(self) -> None:
        self.close()
