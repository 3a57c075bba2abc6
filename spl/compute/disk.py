"""Disk space as a resource: what a stage will write is weighed against what is free before it
starts, and a write that still fails for want of space ends in one line naming the stage, the file
and the cause.

A stage module may define `estimate_bytes(ctx) -> int`, what it is about to write (04's images,
05's embeddings); every other stage is held to `MIN_FREE`, room for its tables, figures and
records. `require` refuses a stage whose estimate (with `MARGIN`) exceeds the free space of the
filesystem that holds its folder. Outputs are written to temporary names and renamed only when
whole (`spl.runs.atomic.atomic_path`), so a stage stopped by a full disk leaves nothing partial behind,
and `writing` turns the OSError into a `DiskSpaceError` that names the file as it would have been
called.
"""

from __future__ import annotations

import errno
import re
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from spl.errors import SplError

MIN_FREE = 64 << 20  # a stage's tables, figures and records
MARGIN = 1.10  # over an estimate: headers, tables beside the big arrays, the filesystem's own blocks
NO_SPACE = (errno.ENOSPC, errno.EDQUOT)
_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.tmp-\d+$")  # spl.runs.atomic.atomic_path's names


class DiskSpaceError(SplError):
    """Not enough free space for a stage's outputs (before it starts, or when a write failed)."""


def free_bytes(folder: str | Path) -> int:
    """Free bytes of the filesystem that holds `folder` (or would hold it: its nearest existing parent)."""
    path = Path(folder).absolute()
    while not path.exists():
        path = path.parent
    return shutil.disk_usage(path).free


def size_text(n: float) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if abs(n) >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n:.0f} B"


def require(stage: str, folder: str | Path, needed: int) -> None:
    """Refuse to start `stage` when `folder`'s filesystem has less than `needed` x MARGIN free."""
    want = int(max(needed, 0) * MARGIN)
    free = free_bytes(folder)
    if free < want:
        raise DiskSpaceError(
            f"{stage} needs about {size_text(want)} in {folder} and {size_text(free)} are free there: "
            "free some space, or point output_root (or data.root) at a larger disk, and run it again"
        )


def final_name(filename: str | Path | None) -> str:
    """The file a temporary name of `spl.runs.atomic.atomic_path` stands for (the name itself otherwise)."""
    if filename is None:
        return "an output"
    path = Path(filename)
    match = _TEMPORARY.match(path.name)
    return str(path.with_name(match["name"])) if match else str(path)


def is_no_space(exc: BaseException) -> bool:
    """An OSError of a full disk or quota (errno, or the message of a library that drops the errno)."""
    if not isinstance(exc, OSError):
        return False
    return exc.errno in NO_SPACE or "No space left on device" in str(exc) or "Disk quota exceeded" in str(exc)


@contextmanager
def writing(stage: str, folder: str | Path) -> Iterator[None]:
    """Turn a full disk met while `stage` writes into one line: the stage, the file, the cause."""
    try:
        yield
    except OSError as exc:
        if not is_no_space(exc):
            raise
        cause = exc.strerror or "no space left on device"
        raise DiskSpaceError(
            f"{stage}: writing {final_name(exc.filename)} failed: {cause} ({size_text(free_bytes(folder))} free "
            f"in {folder}); nothing partial was kept: free some space and run it again"
        ) from None
