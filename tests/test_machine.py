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
import torch
from threadpoolctl import threadpool_info, threadpool_limits

from spl import doctor, machine, parallel, protocol
from spl.cli import main
from spl.descriptors import ringkey


def _blas_threads() -> set[int]:
    return {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}


def test_the_fingerprint_names_every_dispatch_choice():
    record = machine.fingerprint()
    assert record["cpu"]["machine"] == "x86_64" or record["cpu"]["machine"]
    assert record["numpy"]["version"] == np.__version__ and record["numpy"]["baseline"]
    assert set(record["numpy"]["enabled"]) <= set(record["numpy"]["dispatch"])
    assert any(lib["user_api"] == "blas" and lib["architecture"] for lib in record["blas"])
    assert record["torch"]["capability"] == torch.backends.cpu.get_cpu_capability()
    assert len(record["key"]) == 12 and record["key"] == machine.current_key()
    assert record["key"] in machine.summary(record)
    json.dumps(record)  # it goes into every manifest


def test_the_platform_key_follows_kernels_not_names_or_threads():
    record = machine.fingerprint()
    key = machine.platform_key(record)
    renamed = json.loads(json.dumps(record))
    renamed["cpu"]["model"], renamed["cpu"]["logical_cores"] = "another name", 64
    for lib in renamed["blas"]:
        lib["num_threads"] = 64
    assert machine.platform_key(renamed) == key
    for change in (
        lambda r: r["numpy"]["enabled"].append("X86_V4"),
        lambda r: [lib.update(architecture="SkylakeX") for lib in r["blas"] if lib["user_api"] == "blas"],
        lambda r: r["torch"].update(capability="AVX512"),
        lambda r: r["environment"].update(OPENBLAS_CORETYPE="Haswell"),
        lambda r: r["cpu"]["flags"].append("avx512f"),
        lambda r: r.update(libc="glibc-2.40"),
    ):
        other = json.loads(json.dumps(record))
        change(other)
        assert machine.platform_key(other) != key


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
    clean = {k: v for k, v in os.environ.items() if k not in machine.PORTABLE_ENVIRONMENT and k != "SPL_PORTABLE"}
    return subprocess.run(
        [sys.executable, "-c", code], env={**clean, **env}, capture_output=True, text=True, timeout=120
    )


def test_spl_portable_caps_numpy_before_it_loads():
    code = (
        "import spl, numpy, os, json; from spl import machine; "
        "print(json.dumps([os.environ.get(k) for k in machine.PORTABLE_ENVIRONMENT]) + '|' "
        "+ ' '.join(machine.numpy_dispatch()['enabled']))"
    )
    done = _python(code, SPL_PORTABLE="1")
    assert done.returncode == 0, done.stderr
    values, enabled = done.stdout.strip().split("|")
    assert json.loads(values) == list(machine.PORTABLE_ENVIRONMENT.values())
    assert not {"X86_V4", "AVX512_ICL", "AVX512_SPR"} & set(enabled.split())


def test_spl_portable_after_numpy_is_a_clear_error():
    done = _python("import numpy, spl", SPL_PORTABLE="1")
    assert done.returncode != 0 and "imported before spl" in done.stderr


def test_the_manifest_records_the_platform(tmp_path):
    from spl import stages
    from spl.artifacts import Run, StageResult
    from spl.config import load_config

    run = Run.create(load_config("quick", overrides={"output_root": str(tmp_path)}))
    run.record(stages.DECODE, StageResult(outputs=[], platform_key=machine.current_key()))
    manifest = json.loads(Path(run.dir / "manifest.json").read_text())
    assert manifest["platform"]["key"] == machine.current_key()
    assert manifest["platform"]["numpy"]["enabled"] == machine.numpy_dispatch()["enabled"]
    assert manifest["stages"][stages.DECODE.name]["platform_key"] == machine.current_key()


def test_the_stages_that_run_torch_load_it_at_import():
    """`fixed_threads` pins torch's threads only where a stage's modules loaded it (05 and 07)."""
    done = _python("import sys, spl.train.stage, spl.sweep.stage; print('torch' in sys.modules)")
    assert done.returncode == 0 and done.stdout.strip() == "True", done.stderr


def test_doctor_stages_digest_the_twin_and_every_key_output(tmp_path, capsys):
    """`spl doctor --stages` on a small stretch: the twin's sessions and every key output, as pinned."""
    from spl.digests import KEY_OUTPUTS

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
