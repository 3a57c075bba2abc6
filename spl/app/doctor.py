"""`spl doctor`: where this machine's numbers may part from another's, primitive by primitive and
stage by stage.

It prints the platform fingerprint (spl/compute/machine.py), then digests of small fixed computations on
every numerical path the study uses (NumPy's dispatched ufuncs and reductions, BLAS products at
one and at every thread, FFTs, torch's kernels forward and backward, Open3D's ray casting), and
with `--stages` the quick study itself, computed without notebooks in a temporary folder: the
twin's sessions and every key output (spl/runs/digests.py). `--json FILE` saves all of it and
`--compare FILE` names every digest that differs from another machine's (or another setting's)
file, so the first stage that drifts is read off directly.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


class ThreadPair(tuple):
    """A probe's result at one thread and at every thread."""

    def __new__(cls, one, every):
        return super().__new__(cls, (one, every))


def _flat(result) -> tuple:
    return result if isinstance(result, tuple) else (result,)


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a))
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def _numpy_probes() -> dict[str, Callable[[], Any]]:
    rng = np.random.default_rng(25)
    x64 = rng.uniform(-20, 20, 100_002)
    y64 = rng.uniform(-20, 20, 100_002)
    pos64 = np.abs(x64) + 1e-3
    x32, y32, pos32 = x64.astype(np.float32), y64.astype(np.float32), pos64.astype(np.float32)
    return {
        "numpy.sin/cos float64": lambda: (np.sin(x64), np.cos(x64)),
        "numpy.sin/cos float32": lambda: (np.sin(x32), np.cos(x32)),
        "numpy.arctan2 float64": lambda: np.arctan2(y64, x64),
        "numpy.arctan2 float32": lambda: np.arctan2(y32, x32),
        "numpy.exp/log float64": lambda: (np.exp(x64 / 10), np.log(pos64)),
        "numpy.exp/log float32": lambda: (np.exp(x32 / 10), np.log(pos32)),
        "numpy.hypot/sqrt float64": lambda: (np.hypot(x64, y64), np.sqrt(pos64)),
        "numpy.power float64": lambda: np.power(pos64, 1.7),
        "numpy.sum/mean float32": lambda: (
            x32.sum(),
            x32.reshape(-1, 7).mean(axis=1),
            np.add.reduce(x32[:99_999].reshape(3, -1), axis=0),
        ),
        "numpy.sum/mean float64": lambda: (x64.sum(), x64.reshape(-1, 7).mean(axis=1)),
        "numpy.linalg.norm float32": lambda: np.linalg.norm(x32.reshape(-1, 7), axis=1),
        "numpy.fft.rfft/irfft": lambda: np.fft.irfft(np.fft.rfft(np.resize(x64, (1000, 60)), axis=1), n=60, axis=1),
    }


def _blas_probes() -> dict[str, Callable[[], Any]]:
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(26)
    a64, b64 = rng.normal(size=(301, 257)), rng.normal(size=(257, 203))
    a32, b32 = a64.astype(np.float32), b64.astype(np.float32)
    # ringkey's product: (frequencies, queries, rings) @ (frequencies, rings, entries), complex
    qc = rng.normal(size=(31, 64, 20)) + 1j * rng.normal(size=(31, 64, 20))
    dc = rng.normal(size=(31, 20, 1116)) + 1j * rng.normal(size=(31, 20, 1116))

    def both(fn):
        def run():
            with threadpool_limits(1, user_api="blas"):
                one = fn()
            return ThreadPair(one, fn())

        return run

    return {
        "blas.dgemm 1 thread | all": both(lambda: a64 @ b64),
        "blas.sgemm 1 thread | all": both(lambda: a32 @ b32),
        "blas.zgemm (ringkey) 1 thread | all": both(lambda: qc @ dc),
        "blas.sgemm (cosine, 38 x 56 x 128)": lambda: a32[:38, :128] @ b32[:128, :56],
    }


def _torch_probes() -> dict[str, Callable[[], Any]]:
    import torch

    def conv():
        torch.manual_seed(0)
        layer = torch.nn.Conv2d(1, 8, 3, padding=1)
        x = torch.randn(4, 1, 80, 360, requires_grad=True)
        y = torch.nn.functional.relu(layer(x)).mean()
        y.backward()
        return layer(x).detach().numpy(), layer.weight.grad.numpy(), x.grad.numpy()

    def linear():
        torch.manual_seed(0)
        a, b = torch.randn(257, 301), torch.randn(301, 203)
        return (a @ b).numpy(), torch.nn.functional.normalize(a, dim=1).numpy()

    def transcendental():
        torch.manual_seed(0)
        x = torch.randn(100_002) * 10
        return torch.exp(x / 10).numpy(), torch.sin(x).numpy(), torch.log_softmax(x.reshape(-1, 7)[:, :6], 1).numpy()

    def one_thread(fn):
        def run():
            threads = torch.get_num_threads()
            torch.set_num_threads(1)
            try:
                one = fn()
            finally:
                torch.set_num_threads(threads)
            return ThreadPair(one, fn())

        return run

    return {
        "torch.conv2d forward/backward 1 thread | all": one_thread(conv),
        "torch.matmul/normalize": linear,
        "torch.exp/sin/log_softmax": transcendental,
    }


def _open3d_probes() -> dict[str, Callable[[], Any]]:
    def cast():
        import open3d as o3d

        scene = o3d.t.geometry.RaycastingScene()
        for radius, centre in ((0.15, (8.0, 1.0, 0.0)), (0.3, (15.0, -4.0, 0.0)), (0.12, (23.0, 9.0, 0.0))):
            pole = o3d.geometry.TriangleMesh.create_cylinder(radius, 6.0, resolution=24)
            pole.translate(centre)
            scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(pole))
        ground = o3d.geometry.TriangleMesh.create_box(80, 80, 0.01)
        ground.translate((-40, -40, -3.0))
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(ground))
        az = np.linspace(-np.pi, np.pi, 2000, endpoint=False)
        el = np.deg2rad(np.linspace(-30.67, 10.67, 32))
        a, e = np.meshgrid(az, el)
        d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)
        rays = np.concatenate([np.zeros_like(d), d], 1).astype(np.float32)
        hit = scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy()
        # the twin's codec keeps 5 mm: the bytes it writes, beside the raw distances
        return t, np.round(np.where(np.isfinite(t), t, 0) / 0.005).astype(np.int32)

    return {"open3d.cast_rays (raw | 5 mm)": cast}


def primitives() -> dict[str, str]:
    """`name` -> digest of one fixed computation (for `1 thread | all` probes: both digests and
    whether they agree), computed here and now."""
    probes = {**_numpy_probes(), **_blas_probes(), **_open3d_probes(), **_torch_probes()}
    out = {}
    for name, fn in probes.items():
        result = fn()
        if isinstance(result, ThreadPair):
            one, every = (_digest(*_flat(r)) for r in result)
            out[name] = f"{one} | {every}" + ("" if one == every else " (threads change it)")
        else:
            out[name] = _digest(*_flat(result))
    return out


def stage_digests(folder: Path, profile: str = "quick", overrides: dict[str, Any] | None = None) -> dict[str, str]:
    """The twin and every stage of `profile`, computed CLI-only under `folder`: twin session
    digests and every key output's digest (spl/runs/digests.py), `twin/...` and `stage/file` keys, as
    tests/quick_digests.json pins them."""
    from spl import stages
    from spl.app.reproduce import ensure_twin
    from spl.config import load_config
    from spl.runs.artifacts import Run
    from spl.runs.digests import KEY_OUTPUTS, digest, twin_digests
    from spl.runs.pipeline import run_stage

    config = load_config(
        profile, overrides={"output_root": str(folder / "runs"), "data.root": str(folder / "twin"), **(overrides or {})}
    )
    ensure_twin(config)
    out = twin_digests(config.data_root, config.data.sessions) if config.data.source == "twin" else {}
    run = Run.create(config)
    for stage in stages.STAGES:
        run_stage(stage, run, progress=False, figures=False)  # digests only
        for name, file in KEY_OUTPUTS:
            if name == stage.name and (run.dir / name / file).exists():
                out[f"{name}/{file}"] = digest(run.dir / name / file)
    return out


def compare(here: dict[str, Any], there: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(section/name, here, there) of every digest that differs between two doctor records."""
    rows = []
    for section in ("primitives", "stages"):
        a, b = here.get(section) or {}, there.get(section) or {}
        for name in [*a, *(k for k in b if k not in a)]:
            if a.get(name) != b.get(name):
                rows.append((f"{section}/{name}", str(a.get(name, "-")), str(b.get(name, "-"))))
    return rows


def run(args: argparse.Namespace) -> int:
    from spl.compute import machine
    from spl.config import parse_set_flags

    record: dict[str, Any] = {"fingerprint": machine.fingerprint()}
    print(machine.summary(record["fingerprint"]))
    print(json.dumps({k: v for k, v in record["fingerprint"].items() if k != "key"}, indent=1))
    record["primitives"] = primitives()
    width = max(map(len, record["primitives"]))
    print("\nprimitives (digest of a fixed computation):")
    for name, value in record["primitives"].items():
        print(f"  {name:<{width}}  {value}")
    if args.stages:
        print(f"\nstages ({args.profile} profile, computed without notebooks):", flush=True)
        overrides = parse_set_flags(args.sets)
        if args.keep:
            record["stages"] = stage_digests(Path(args.keep), args.profile, overrides)
        else:
            with tempfile.TemporaryDirectory(prefix="spl-doctor-") as tmp:
                record["stages"] = stage_digests(Path(tmp), args.profile, overrides)
        for name, value in record["stages"].items():
            print(f"  {name:<40}  {value[:16]}")
    if args.json:
        from spl.runs.atomic import write_json

        write_json(args.json, record)
        print(f"\nwritten: {args.json}")
    if args.compare:
        there = json.loads(Path(args.compare).read_text())
        rows = compare(record, there)
        print(f"\nagainst {args.compare} (key {there.get('fingerprint', {}).get('key', '?')}): ", end="")
        print("every digest agrees" if not rows else f"{len(rows)} differ")
        for name, a, b in rows:
            print(f"  {name}\n    here  {a}\n    there {b}")
    return 0
