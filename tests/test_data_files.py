"""The shipped data files are the documented, unmodified public files."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from spl.artifacts import file_sha256

DATA = Path(__file__).resolve().parent.parent / "spl" / "data"
DOCUMENTED = dict(
    (name, digest)
    for name, digest in re.findall(r"\| `([^`]+)` \|.*\| `([0-9a-f]{64})` \|", (DATA / "README.md").read_text())
)


def test_every_data_file_is_documented_with_its_checksum():
    shipped = {str(p.relative_to(DATA)) for p in DATA.rglob("*") if p.is_file() and p.name != "README.md"}
    assert shipped == set(DOCUMENTED)


@pytest.mark.parametrize("name", sorted(DOCUMENTED))
def test_checksum(name):
    assert file_sha256(DATA / name) == DOCUMENTED[name]


def test_pole_maps_have_the_documented_arrays():
    gt = np.load(DATA / "nclt_polemap" / "globalmap_gt_cluster.npz")
    assert gt["poleparams"].shape == (1205, 3)
    extracted = np.load(DATA / "nclt_polemap" / "extracted_globalmap_8_0.50_0.08_108.npz")
    path = extracted["mappos"]
    assert path.shape == (12999, 2)
    steps = np.hypot(*np.diff(path, axis=0).T)
    assert steps.max() < 5.0 and steps.sum() == pytest.approx(6470, rel=0.01)
