"""The descriptor contract: every built-in descriptor keeps it, a user's descriptor is scored by
configuration alone (installed from a package, as docs/descriptors.md shows, or by import path),
and what breaks the contract is refused with the entry named."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl import stages
from spl.config import load_config
from spl.descriptors import Descriptor, registry
from spl.descriptors.methods import available_methods, training_seeds
from spl.errors import ConfigError
from spl.retrieval import protocol
from spl.runs import catalog
from spl.runs.pipeline import cache_key, run_stage
from tests.test_evaluate import _small_study, _sparse_patterns

DOC = Path(__file__).resolve().parents[1] / "docs" / "descriptors.md"


class Constant(Descriptor):
    """Every observation alike: every entry ties with the right one, so Recall@K is 0 until K = D."""

    name = "constant"

    def describe(self, batch):
        return np.ones((len(batch), 4), dtype=np.float32) / 2


class NotADescriptor:
    name = "nope"

    def describe(self, batch):
        return np.zeros((len(batch), 1))


class Reserved(Constant):
    name = "sl"


class Undescribed(Descriptor):
    name = "undescribed"


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 6), cut=st.integers(1, 5))
def test_a_built_in_descriptor_of_a_row_does_not_depend_on_its_batch(seed, n, cut):
    images = _sparse_patterns(seed, n)
    cut = min(cut, n - 1)
    config = load_config("quick")
    for name in ("raw", "fourier", "ringkey"):
        d = registry.BUILT_IN[name].from_config(config)
        whole = d.describe(images)
        parts = [d.describe(images[:cut]), d.describe(images[cut:])]
        if name == "raw":
            whole, parts = whole.toarray(), [p.toarray() for p in parts]
        np.testing.assert_array_equal(np.concatenate(parts), whole, err_msg=name)
        sim = d.similarity(d.describe(images), d.describe(images))
        assert sim.shape == (n, n) and sim.dtype == np.float64, name


def _doc_blocks() -> dict[str, str]:
    blocks = re.findall(r"```(python|toml)\n(.*?)```", DOC.read_text(), flags=re.S)
    return {kind: text for kind, text in blocks}


def _install_doc_example(tmp_path: Path) -> Path:
    """docs/descriptors.md's package, built and installed into a folder of its own: its site."""
    package = tmp_path / "spl-radial"
    package.mkdir()
    blocks = _doc_blocks()
    (package / "spl_radial.py").write_text(blocks["python"])
    (package / "pyproject.toml").write_text(blocks["toml"])
    site = tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--no-index"]
    done = subprocess.run([*pip, "--target", str(site), str(package)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    return site


def test_the_documented_descriptor_installed_from_its_package_is_scored_in_every_table(tmp_path, monkeypatch):
    site = _install_doc_example(tmp_path)
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", str(site))  # the stage's spawned workers import it too
    assert "radial" in registry.registered()
    run = _small_study(tmp_path / "run", _sparse_patterns(7), **{"evaluate.extra_descriptors": ["radial"]})
    result = run_stage(stages.EVALUATE, run, progress=False, figures=False)
    assert result.counts["methods"] == ["cl", "raw", "fourier", "ringkey", "radial"]
    tables = catalog.recall_tables(run)
    overall = tables["recall_overall"]
    assert (overall["method"] == "radial").any()
    paired = tables["recall_paired"]
    partners = set(paired.loc[paired["method_a"] == "radial", "method_b"]) | set(
        paired.loc[paired["method_b"] == "radial", "method_a"]
    )
    assert partners == {"cl", "raw", "fourier", "ringkey"}
    # its ranks are the protocol's, computed here from the documented describe itself
    import spl_radial

    described = spl_radial.RadialProfile()
    ranks = catalog.ranks(run)
    database, queries = catalog.draws(run)
    images = np.asarray(catalog.images(run))
    mine = ranks[ranks["method"] == "radial"]
    assert len(mine) == (ranks["method"] == "cl").sum()
    for (seed, size, query_set, session), got in mine.groupby(["seed", "database", "query_set", "session"]):
        d = database[(database["seed"] == seed) & (database["database"] == size)]
        q = queries[
            (queries["seed"] == seed)
            & (queries["database"] == size)
            & (queries["query_set"] == query_set)
            & (queries["session"] == session)
        ]
        expected = protocol.correct_ranks(
            described.describe(images[q["row"].to_numpy()]),
            described.describe(images[d["row"].to_numpy()]),
            q["landmark_id"].to_numpy(),
            d["landmark_id"].to_numpy(),
            described.similarity,
        )
        np.testing.assert_array_equal(got["rank"].to_numpy(), expected)


def test_an_import_path_needs_no_package_and_ties_count_against_the_query(tmp_path):
    run = _small_study(tmp_path, _sparse_patterns(8), **{"evaluate.extra_descriptors": [f"{__name__}:Constant"]})
    assert training_seeds(run.config, "constant") == [(-1, 0)] and training_seeds(run.config, "cl") == [(0, 0)]
    run_stage(stages.EVALUATE, run, progress=False, figures=False)
    overall = catalog.recall_tables(run)["recall_overall"]
    constant = overall[(overall["method"] == "constant") & (overall["landmarks"] == "all")].set_index("database")
    assert constant["R@1"].tolist() == [0.0, 0.0]
    assert constant.loc[0, "R@10"] == 0.0 and constant.loc[10, "R@10"] == 100.0  # K = 10 entries: all found


def test_a_change_to_a_users_descriptor_code_changes_the_stages_key(tmp_path, monkeypatch):
    module = tmp_path / "my_descriptor.py"
    module.write_text(
        "import numpy as np\nfrom spl.descriptors import Descriptor\n\n"
        "class Mine(Descriptor):\n    name = 'mine'\n\n    def describe(self, batch):\n"
        "        return np.ones((len(batch), 2))\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    run = _small_study(tmp_path / "run", **{"evaluate.extra_descriptors": ["my_descriptor:Mine"]})
    import importlib

    from spl.stages.evaluate import stage as evaluate_stage

    before = cache_key(stages.EVALUATE, run, evaluate_stage)
    module.write_text(module.read_text().replace("np.ones", "np.zeros"))
    importlib.invalidate_caches()
    sys.modules.pop("my_descriptor", None)
    assert cache_key(stages.EVALUATE, run, evaluate_stage) != before
    plain = _small_study(tmp_path / "plain")
    assert registry.fingerprint(plain.config) == {}  # built-in descriptors only: their code is the stage's


@pytest.mark.parametrize(
    "spec, message",
    [
        ("no_such_module_here:Thing", r"'no_such_module_here:Thing' cannot be imported"),
        (f"{__name__}:NotADescriptor", r"not a subclass of spl.descriptors.Descriptor"),
        (f"{__name__}:Reserved", r"name 'sl' must be"),
        (f"{__name__}:Undescribed", r"does not implement describe"),
        ("unregistered", r"'unregistered' is neither a registered descriptor"),
    ],
)
def test_what_breaks_the_contract_is_refused_naming_the_entry(tmp_path, spec, message):
    run = _small_study(tmp_path, **{"evaluate.extra_descriptors": [spec]})
    with pytest.raises(ConfigError, match=message):
        available_methods(run.config, run)


def test_a_name_another_method_has_and_a_malformed_path_are_refused(tmp_path):
    class Fourier2(Constant):
        name = "fourier"

    sys.modules[__name__].Fourier2 = Fourier2
    try:
        run = _small_study(tmp_path, **{"evaluate.extra_descriptors": [f"{__name__}:Fourier2"]})
        with pytest.raises(ConfigError, match=r"name \['fourier'\] twice"):
            available_methods(run.config, run)
    finally:
        del sys.modules[__name__].Fourier2
    with pytest.raises(ConfigError, match="evaluate.extra_descriptors must be distinct registered names"):
        load_config("quick", overrides={"evaluate.extra_descriptors": ["not a path!"]}).validate()
