"""Fingerprints and digests: a stable sha256 of a JSON-able object, of a file, of a folder by its
files' names, sizes and times, and the outputs' digests a stage records and is checked against
(`changed_outputs`: the size always, the sha256 where the file is small or its time moved)."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from spl.runs.atomic import _json_default

#: Recorded outputs up to this size are hashed again before they are reused or read; larger ones
#: (04's images.npy: 2.8 GB on the paper profile, 2-4 s to hash) are checked by size, and hashed
#: again only where their modification time is not the recorded one.
VERIFY_SHA256_BYTES = 64 << 20


def fingerprint(obj: Any) -> str:
    """Stable sha256 of a JSON-able object (dict keys sorted)."""
    blob = json.dumps(obj, sort_keys=True, default=_json_default).encode()
    return hashlib.sha256(blob).hexdigest()


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def folder_fingerprint(folder: str | os.PathLike, suffix: str = "") -> dict[str, Any]:
    """Names, sizes and modification times of a folder's files (no contents read)."""
    entries = []
    with os.scandir(folder) as it:
        for entry in it:
            if entry.is_file() and entry.name.endswith(suffix) and not entry.name.startswith("."):
                st = entry.stat()
                entries.append((entry.name, st.st_size, st.st_mtime_ns))
    entries.sort()
    return {"n_files": len(entries), "sha256": fingerprint(entries)}


def output_digests(folder: str | os.PathLike, outputs: Iterable[str]) -> dict[str, dict[str, Any]]:
    """Size, sha256 and modification time of each output (relative to `folder`)."""
    folder, digests = Path(folder), {}
    for name in outputs:
        st = (folder / name).stat()
        digests[name] = {"size": st.st_size, "sha256": file_sha256(folder / name), "mtime_ns": st.st_mtime_ns}
    return digests


def changed_outputs(
    folder: str | os.PathLike, digests: dict[str, dict[str, Any]], verify_bytes: int | None = None
) -> list[str]:
    """How each recorded output differs from its record ([]: none does), one line per file.

    Every file's size is compared; its sha256 where it is at most `verify_bytes`
    (`VERIFY_SHA256_BYTES`) or its modification time is not the recorded one.
    """
    verify_bytes = VERIFY_SHA256_BYTES if verify_bytes is None else verify_bytes
    changed = []
    for name, recorded in digests.items():
        path = Path(folder) / name
        was = f"{recorded['size']:,} bytes, sha256 {recorded['sha256'][:12]}"
        try:
            st = path.stat()
        except FileNotFoundError:
            changed.append(f"{path}: recorded {was}, found no file")
            continue
        if st.st_size != recorded["size"]:
            changed.append(f"{path}: recorded {was}, found {st.st_size:,} bytes")
        elif st.st_size <= verify_bytes or st.st_mtime_ns != recorded.get("mtime_ns"):
            sha256 = file_sha256(path)
            if sha256 != recorded["sha256"]:
                changed.append(f"{path}: recorded {was}, found {st.st_size:,} bytes, sha256 {sha256[:12]}")
    return changed
