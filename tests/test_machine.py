"""The platform fingerprint, `spl doctor`, the fixed thread counts and the portable cap.

The results of every stage must not depend on the thread counts it runs at nor on the machine's
cores: `parallel.fixed_threads` pins BLAS to one thread and torch to `train.threads` while a stage
computes. The probes here show why (the same product at 1 and 2 threads differs) and that the pin
removes it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_info, threadpool_limits

from spl.app import doctor
from spl.app.cli import main
from spl.compute import machine, parallel
from spl.descriptors import ringkey
from spl.retrieval import protocol


def _blas_threads() -> set[int]:
    return {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}


def test_the_fingerprint_names_every_dispatch_choice():
    record = machine.fingerprint()
    assert record["cpu"]["machine"] == "x86_64" or record["cpu"]["machine"]
    assert record["numpy"]["version"] == np.__version__ and record["numpy"]["baseline"]
    assert set(record["numpy"]["enabled"]) <= set(record["numpy"]["dispatch"])
    assert any(lib["user_api"] == "blas" for lib in record["blas"])
    assert all(lib["architecture"] for lib in record["blas"] if lib["internal_api"] == "openblas")
    assert record["mode"] in ("portable", "native") and f"{record['mode']} mode" in machine.summary(record)
    assert record["torch"]["capability"] == torch.backends.cpu.get_cpu_capability()
    assert len(record["key"]) == 12 and record["key"] == machine.current_key()
    assert record["key"] in machine.summary(record)
    json.dumps(record)  # it goes into every manifest


def _toggled(values: list[str], candidates) -> list[str]:
    """`values` with one candidate added that it lacks, or, holding every one, with one removed: a
    change to what the record holds on any machine."""
    absent = [c for c in candidates if c not in values]
    if absent:
        return [*values, absent[0]]
    present = [c for c in candidates if c in values]
    return [v for v in values if v != present[-1]]


def _other(value, candidates):
    return next(c for c in candidates if c != value)


#: Each change alters one kernel choice whatever the machine's record already holds.
KERNEL_CHANGES = {
    "numpy target": lambda r: r["numpy"].update(
        enabled=_toggled(r["numpy"]["enabled"], r["numpy"]["dispatch"] + ["X86_V5"])
    ),
    "blas kernel": lambda r: [
        lib.update(architecture=_other(lib["architecture"], ("SkylakeX", "Haswell")))
        for lib in r["blas"]
        if lib["user_api"] == "blas"
    ],
    "torch capability": lambda r: r["torch"].update(capability=_other(r["torch"]["capability"], ("AVX512", "AVX2"))),
    "cpu flag": lambda r: r["cpu"].update(flags=_toggled(r["cpu"]["flags"], machine.V3_DISPATCH_FLAGS)),
    "libc": lambda r: r.update(libc=_other(r["libc"], ("glibc-2.40", "glibc-2.36"))),
    "openblas blocking": lambda r: r["environment"].update(
        OPENBLAS_L2_SIZE=_other(r["environment"].get("OPENBLAS_L2_SIZE"), ("256", "512"))
    ),
}


@pytest.mark.parametrize("change", list(KERNEL_CHANGES))
@pytest.mark.parametrize("portable", [False, True], ids=["native", "portable"])
def test_the_platform_key_follows_kernels_not_names_or_threads(change, portable):
    record = _record(portable)
    key = machine.platform_key(record)
    renamed = json.loads(json.dumps(record))
    renamed["cpu"]["model"], renamed["cpu"]["logical_cores"] = "another name", 64
    for lib in renamed["blas"]:
        lib["num_threads"] = 64
    assert machine.platform_key(renamed) == key
    other = json.loads(json.dumps(record))
    KERNEL_CHANGES[change](other)
    assert machine.platform_key(other) != key
    above_v3 = [f for f in machine.DISPATCH_FLAGS if f not in machine.V3_DISPATCH_FLAGS]
    beyond = json.loads(json.dumps(record))
    beyond["cpu"]["flags"] = _toggled(beyond["cpu"]["flags"], above_v3)
    # a flag above x86-64-v3 is a kernel choice natively, none under the cap
    assert (machine.platform_key(beyond) == key) == portable


def _record(portable: bool) -> dict:
    """This machine's record, or the one it would have under the portable cap (as a v3 CPU)."""
    record = json.loads(json.dumps(machine.fingerprint()))
    if portable:
        record["cpu"]["x86_64_v3"] = True
        record["environment"].update(machine.PORTABLE_ENVIRONMENT)
    else:
        for k in machine.PORTABLE_ENVIRONMENT:
            record["environment"].pop(k, None)
    record["mode"] = machine.mode(record)
    return record


def test_a_capped_avx512_record_has_the_key_of_an_avx2_machine():
    """The key names the kernels that computed: an AVX-512 CPU under the cap runs what an AVX2 CPU
    runs natively (NumPy X86_V3, OpenBLAS Haswell, torch AVX2), and the caps themselves and the
    flags above v3 select nothing more. Built from this machine's record either way."""
    base = json.loads(json.dumps(machine.fingerprint()))
    for k in machine.PORTABLE_ENVIRONMENT:
        base["environment"].pop(k, None)
    base["cpu"]["x86_64_v3"] = True
    base["numpy"]["dispatch"] = ["X86_V3", "X86_V4", "AVX512_ICL", "AVX512_SPR"]
    for lib in base["blas"]:
        if lib["user_api"] == "blas":
            lib["architecture"] = "Haswell"
    avx2 = json.loads(json.dumps(base))
    avx2["cpu"]["flags"] = list(machine.V3_DISPATCH_FLAGS)
    avx2["numpy"]["enabled"], avx2["torch"]["capability"] = ["X86_V3"], "AVX2"
    avx512_native = json.loads(json.dumps(avx2))
    avx512_native["cpu"]["flags"] = [*machine.V3_DISPATCH_FLAGS, "avx512f", "avx512bw", "avx512vl"]
    avx512_native["numpy"]["enabled"], avx512_native["torch"]["capability"] = (
        ["X86_V3", "X86_V4", "AVX512_ICL"],
        "AVX512",
    )
    avx512_capped = json.loads(json.dumps(avx512_native))
    avx512_capped["environment"].update(machine.PORTABLE_ENVIRONMENT)
    avx512_capped["numpy"]["enabled"], avx512_capped["torch"]["capability"] = ["X86_V3"], "AVX2"
    assert [machine.mode(r) for r in (avx2, avx512_native, avx512_capped)] == ["native", "native", "portable"]
    assert machine.platform_key(avx512_capped) == machine.platform_key(avx2) != machine.platform_key(avx512_native)
    below_v3 = json.loads(json.dumps(avx512_capped))
    below_v3["cpu"]["x86_64_v3"] = False  # the variables alone do not make a capped run
    assert machine.mode(below_v3) == "native" and machine.platform_key(below_v3) != machine.platform_key(avx2)


def test_the_thread_probes_say_whether_threads_changed_the_bytes():
    """`1 thread | all` probes print both digests and flag a difference. Whether there is one depends
    on the machine's kernel (Haswell's dgemm differs at 1 and 2 threads, Sandybridge's did not), so
    the flag, not the premise, is what is tested."""
    probes = doctor.primitives()
    paired = {name: value for name, value in probes.items() if "1 thread | all" in name}
    assert {"blas.dgemm 1 thread | all", "torch.conv2d forward/backward 1 thread | all"} <= set(paired)
    for name, value in paired.items():
        one, every = value.split(" (")[0].split(" | ")
        assert (one != every) == value.endswith("(threads change it)"), name


def test_fixed_threads_pins_blas_and_torch_whatever_the_caller_set():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(301, 257)), rng.normal(size=(257, 203))
    with threadpool_limits(1, user_api="blas"):
        one = a @ b
    torch_before = torch.get_num_threads()
    for outer_blas, outer_torch in ((2, 1), (1, 2), (4, 3)):
        torch.set_num_threads(outer_torch)
        with threadpool_limits(outer_blas, user_api="blas"):
            with parallel.fixed_threads(2):
                assert _blas_threads() == {1} and torch.get_num_threads() == 2
                assert (a @ b).tobytes() == one.tobytes()
            assert torch.get_num_threads() == outer_torch  # restored
    torch.set_num_threads(torch_before)


def test_ringkey_ties_rolled_copies_exactly():
    """Ringkey is invariant to a column roll: an entry that is the correct one rolled by some
    sectors scores the same in exact arithmetic, whatever order its FFT-domain sums ran in, so it
    ties (and ranks before the correct one, ties being pessimistic) on every machine and at every
    thread count."""
    rng = np.random.default_rng(3)
    grid = np.where(rng.random((1, ringkey.RINGS, ringkey.SECTORS)) < 0.2, rng.integers(1, 200, (1, 20, 60)), 0)
    grid = grid.astype(np.float32) * np.float32(8 / 254)
    others = np.where(rng.random((20, 20, 60)) < 0.2, rng.integers(1, 200, (20, 20, 60)), 0).astype(np.float32) * 0.03
    database = np.concatenate([grid, np.roll(grid, 7, axis=2), np.roll(grid, 31, axis=2), others]).astype(np.float32)
    landmarks = np.arange(len(database))
    for threads in (1, 2):
        with threadpool_limits(threads, user_api="blas"):
            ranks = protocol.correct_ranks(grid, database, np.array([0]), landmarks, ringkey.similarity)
        assert ranks.tolist() == [2], threads


def test_similarities_equal_but_for_summation_order_tie_against_the_query():
    """Float64 similarities are compared at SIMILARITY_DECIMALS: 1e-14 apart is a tie (pessimistic)."""

    def similarity(q, d):
        base = np.full((len(q), len(d)), 0.5)
        base[:, 1] -= 1e-14  # entry 1: the same score, summed in another order
        base[:, 2] -= 1e-6  # entry 2: really less similar
        return base

    ranks = protocol.correct_ranks(np.zeros((1, 1)), np.zeros((3, 1)), np.array([0]), np.arange(3), similarity)
    assert ranks.tolist() == [1]  # entry 1 ties with the correct one and ranks before it; entry 2 does not


def test_doctor_compares_two_records(tmp_path, capsys):
    out = tmp_path / "here.json"
    assert main(["doctor", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["fingerprint"]["key"] == machine.current_key()
    assert set(record["primitives"]) == set(doctor.primitives())
    assert doctor.compare(record, record) == []
    there = json.loads(out.read_text())
    there["primitives"]["numpy.sin/cos float64"] = "0" * 16
    there["stages"] = {"02_detect/detections.parquet": "1" * 16}
    rows = doctor.compare(record, there)
    assert [r[0] for r in rows] == ["primitives/numpy.sin/cos float64", "stages/02_detect/detections.parquet"]
    (tmp_path / "there.json").write_text(json.dumps(there))
    assert main(["doctor", "--compare", str(tmp_path / "there.json")]) == 0
    printed = capsys.readouterr().out
    assert "2 differ" in printed and "numpy.sin/cos float64" in printed


def test_primitives_are_the_same_twice_in_one_process():
    assert doctor.primitives() == doctor.primitives()


def _python(code: str, **env) -> subprocess.CompletedProcess:
    dropped = {*machine.PORTABLE_ENVIRONMENT, "SPL_PORTABLE", machine.BEFORE_CAP}
    clean = {k: v for k, v in os.environ.items() if k not in dropped}
    return subprocess.run(
        [sys.executable, "-c", code], env={**clean, **env}, capture_output=True, text=True, timeout=120
    )


def test_spl_portable_caps_numpy_before_it_loads():
    code = (
        "import spl, numpy, os, json; from spl.compute import machine; "
        "print(json.dumps([os.environ.get(k) for k in machine.PORTABLE_ENVIRONMENT]) + '|' "
        "+ ' '.join(machine.numpy_dispatch()['enabled']) + '|' + machine.current()['mode'])"
    )
    done = _python(code, SPL_PORTABLE="1")
    assert done.returncode == 0, done.stderr
    values, enabled, mode = done.stdout.strip().split("|")
    if machine.cpu()["x86_64_v3"]:
        assert json.loads(values) == list(machine.PORTABLE_ENVIRONMENT.values()) and mode == "portable"
        assert not {"X86_V4", "AVX512_ICL", "AVX512_SPR"} & set(enabled.split())
    else:  # below x86-64-v3 the cap is not applied (OpenBLAS forced to Haswell would stop there)
        assert set(json.loads(values)) == {None} and mode == "native"
        assert "needs an x86-64-v3 CPU" in done.stderr


def test_spl_portable_0_runs_native_and_a_bad_value_is_a_clear_error():
    code = (
        "import spl, os; from spl.compute import machine as m; "
        "print(m.current()['mode'], os.getenv('ATEN_CPU_CAPABILITY'))"
    )
    done = _python(code, SPL_PORTABLE="0")
    assert done.returncode == 0 and done.stdout.split() == ["native", "None"], done.stderr
    done = _python("import spl", SPL_PORTABLE="yes")
    assert done.returncode != 0 and "SPL_PORTABLE must be 0 (native kernels) or 1" in done.stderr


def test_spl_portable_after_numpy_is_a_clear_error():
    done = _python("import numpy, spl", SPL_PORTABLE="1")
    if machine.cpu()["x86_64_v3"]:
        assert done.returncode != 0 and "imported before spl" in done.stderr
    else:
        assert done.returncode == 0 and "needs an x86-64-v3 CPU" in done.stderr


def test_the_test_suite_computes_in_the_portable_mode_where_the_cpu_allows():
    """tests/conftest.py asks for the cap before anything loads NumPy: the pinned bytes are the
    portable mode's, the same on every x86-64-v3 machine."""
    expected = "portable" if machine.cpu()["x86_64_v3"] and os.environ.get("SPL_PORTABLE") != "0" else "native"
    assert machine.current()["mode"] == expected


def test_the_manifest_records_the_platform(tmp_path):
    from spl import stages
    from spl.config import load_config
    from spl.runs.artifacts import Run, StageResult

    run = Run.create(load_config("quick", overrides={"output_root": str(tmp_path)}))
    run.record(stages.DECODE, StageResult(outputs=[], platform_key=machine.current_key()))
    manifest = json.loads(Path(run.dir / "manifest.json").read_text())
    assert manifest["platform"]["key"] == machine.current_key()
    assert manifest["platform"]["numpy"]["enabled"] == machine.numpy_dispatch()["enabled"]
    assert manifest["stages"][stages.DECODE.name]["platform_key"] == machine.current_key()


def test_the_stages_that_run_torch_load_it_at_import():
    """`fixed_threads` pins torch's threads only where a stage's modules loaded it (05 and 07)."""
    done = _python("import sys, spl.stages.train.stage, spl.stages.sweep.stage; print('torch' in sys.modules)")
    assert done.returncode == 0 and done.stdout.strip() == "True", done.stderr


def test_doctor_stages_digest_the_twin_and_every_key_output(tmp_path, capsys):
    """`spl doctor --stages` on a small stretch: the twin's sessions and every key output, as pinned."""
    from spl.runs.digests import KEY_OUTPUTS

    small = ["twin.max_scans=60", "train.epochs=1", "sweep.max_landmarks=2", "sweep.bearings=1"]
    flags = [f for s in small for f in ("--set", s)]
    out = tmp_path / "doctor.json"
    assert main(["doctor", "--stages", "--keep", str(tmp_path / "study"), "--json", str(out), *flags]) == 0
    stages = json.loads(out.read_text())["stages"]
    pinned = json.loads(Path(__file__).with_name("quick_digests.json").read_text())
    reference = pinned["platforms"][pinned["reference"]]["digests"]
    assert set(stages) == set(reference)  # the same names the pins use
    assert {f"{stage}/{name}" for stage, name in KEY_OUTPUTS} <= set(stages)
    assert all(len(v) == 64 for v in stages.values())
    assert "stages (quick profile" in capsys.readouterr().out


def test_a_native_child_of_a_capped_process_gets_the_machines_own_variables():
    """`native_environment` restores what the cap replaced (here OPENBLAS_CORETYPE unset, ONEDNN's
    cap absent), through a capped child's own child too."""
    code = (
        "import spl, os, json, subprocess, sys; from spl.compute import machine; "
        "env = machine.native_environment(); "
        "child = subprocess.run([sys.executable, '-c', 'import spl, os; from spl.compute import machine as m; "
        'print(m.current()["mode"], os.getenv("OPENBLAS_CORETYPE"), os.getenv("ONEDNN_MAX_CPU_ISA"))\'], '
        "env=env, capture_output=True, text=True, check=True); print(child.stdout.strip())"
    )
    done = _python(code, SPL_PORTABLE="1")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["native", "None", "None"]


def test_an_avx512_machines_recorded_runs_key_as_the_kernels_that_computed_them():
    """The fingerprints an AVX-512 machine (AMD EPYC, NumPy X86_V4, torch AVX512) recorded, native and
    under SPL_PORTABLE=1. Its portable run made the AVX2 reference machine's 22 pinned bytes, so it
    must carry that machine's native key; its native run computed with other kernels."""
    recorded = json.loads((Path(__file__).parent / "avx512_fingerprints.json").read_text())
    native, portable = recorded["native"], recorded["portable"]
    for record in (native, portable):
        # recorded before cpu() said so; its flags (AVX2, FMA, BMI2 among them) are a v3 CPU's
        record["cpu"]["x86_64_v3"] = True
    assert [machine.mode(native), machine.mode(portable)] == ["native", "portable"]
    assert machine.platform_key(portable) == "d106223dc11a"  # the AVX2 reference machine's key
    assert machine.platform_key(native) == "edc302011d24" != machine.platform_key(portable)
    assert "portable mode" in machine.summary(portable)


def test_every_notebook_imports_spl_before_numpy():
    """A notebook kernel started with SPL_PORTABLE=1 (JupyterLab, papermill) caps NumPy only if spl
    is imported before anything that loads NumPy: the first import of every notebook is spl's."""
    import nbformat

    for path in sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb")):
        cells = [c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"]
        imports = [line for src in cells for line in src.splitlines() if line.startswith(("import ", "from "))]
        assert imports and imports[0].startswith("import spl"), f"{path.name}: first import {imports[:1]}"
