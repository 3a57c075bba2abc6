"""The shipped data files are the documented, unmodified public files."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from spl.runs.fingerprints import file_sha256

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


def test_real_polex_output_gives_the_documented_statistics():
    """spl/data/nclt_polex on 2012-01-15 as the shared data's README measured it: 6.0 poles per
    local map (median 5), range p50 10.5 m, 11.0 % within 5 m and 35.0 % in (5, 10] m; the
    session map's 1,579 poles 51 % on a PRBonn pole (1 m), its route 7.52 km."""
    from spl.stages.detect import real_polex

    table, n_maps = real_polex.real_local_maps("2012-01-15")
    assert n_maps == 5054 and len(table) == 30331
    stats = real_polex.local_map_statistics(np.bincount(table["map"], minlength=n_maps), table["range"])
    assert round(stats["poles per local map, mean"], 1) == 6.0 and stats["poles per local map, median"] == 5
    assert round(stats["range p50 (m)"], 1) == 10.5
    assert round(100 * stats["share within 5 m"], 1) == 11.0 and round(100 * stats["share 5-10 m"], 1) == 35.0
    poles, route = real_polex.real_session_map("2012-01-15")
    assert len(poles) == 1579 and np.hypot(*np.diff(route, axis=0).T).sum() == pytest.approx(7520, abs=10)
    on_map = real_polex.session_map_statistics(poles, route, near=1e9)
    assert round(100 * on_map["session map on a ground-truth pole"]) == 51


def test_a_changed_real_polex_file_is_refused_before_it_is_unpickled(tmp_path, monkeypatch):
    from spl.errors import InputFormatError
    from spl.stages.detect import real_polex

    (tmp_path / "2012-01-15").mkdir()
    (tmp_path / "2012-01-15" / "localmaps_6_7.npz").write_bytes(b"not the shipped file")
    monkeypatch.setattr(real_polex, "REAL_DIR", tmp_path)
    with pytest.raises(InputFormatError, match="localmaps_6_7.npz: sha256"):
        real_polex.real_local_maps("2012-01-15")
    with pytest.raises(InputFormatError, match="no real Polex output is shipped for session 2013-01-10"):
        real_polex.real_local_maps("2013-01-10")
