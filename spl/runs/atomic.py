"""Atomic writes: every file a run writes appears whole under its name or not at all (written under a
temporary name beside it and renamed when complete), including `.npy` files too large to hold, written row
block by row block (`NpyRowWriter`)."""

from __future__ import annotations

import contextlib
import errno
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        if exc.filename is None and exc.errno in (errno.ENOSPC, errno.EDQUOT):  # a write's error names no file
            raise OSError(exc.errno, exc.strerror, str(tmp)) from exc
        raise
    finally:
        if tmp.exists():
            tmp.unlink()


class NpyRowWriter:
    """An .npy file of a known shape written row block by row block through the file.

    Not a memory map: the rows written go to the page cache, not into this process's resident
    set (a memmap of the paper profile's 2.8 GB of images kept 3.4 GB resident in 04_pole_image,
    and writing through its page faults was a third of the stage). The file has its full size
    from the start, so rows never written read as zeros. The header is numpy's own (format 1.0,
    as `np.lib.format.open_memmap` writes it): the bytes are those of a memmap filled the same way.
    """

    def __init__(self, path: str | os.PathLike, shape: tuple[int, ...], dtype) -> None:
        self.path = Path(path)
        self.shape, self.dtype = tuple(int(k) for k in shape), np.dtype(dtype)
        self.row_bytes = int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape}
        self._file = open(path, "wb")  # noqa: SIM115 (closed by close() / the context manager)
        np.lib.format.write_array_header_1_0(self._file, header)
        self.offset = self._file.tell()
        self._file.truncate(self.offset + self.shape[0] * self.row_bytes)

    def write(self, rows: np.ndarray, block: np.ndarray) -> None:
        """Write block[j] into row rows[j] (rows increasing); each consecutive run is one write."""
        rows = np.asarray(rows, dtype=np.int64)
        block = np.ascontiguousarray(block, dtype=self.dtype)
        if block.shape != (len(rows), *self.shape[1:]):
            raise ValueError(f"block of shape {block.shape} for {len(rows)} rows of {self.shape[1:]}")
        breaks = np.flatnonzero(np.diff(rows) != 1) + 1
        try:
            for run in np.split(np.arange(len(rows)), breaks):
                if len(run):
                    self._file.seek(self.offset + int(rows[run[0]]) * self.row_bytes)
                    self._file.write(memoryview(block[run[0] : run[-1] + 1]).cast("B"))
        except OSError as exc:  # a full disk: name the file (a write's error names none)
            raise OSError(exc.errno, exc.strerror, str(self.path)) from exc

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> NpyRowWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: str | os.PathLike, obj: Any) -> None:
    write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def write_parquet(path: str | os.PathLike, frame: pd.DataFrame) -> None:
    with atomic_path(path) as tmp:
        frame.to_parquet(tmp, index=False)


def write_csv(path: str | os.PathLike, frame: pd.DataFrame) -> None:
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (Path,)):
        return str(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
