"""What a run's numbers depend on besides its inputs and code: the machine's numerical platform.

The same lock file computes different bytes on different x86-64 machines because each numerical
library picks its code path at run time from the CPU it finds:

- NumPy dispatches ufunc loops (transcendentals, reductions, comparisons) to the widest SIMD
  target the CPU has among those it was built for (`X86_V3` = AVX2 + FMA3, `X86_V4` = AVX-512,
  ...); `NPY_DISABLE_CPU_FEATURES` removes targets;
- OpenBLAS (NumPy's BLAS) picks per-CPU GEMM kernels (`Haswell`, `SkylakeX`, `Zen`, ...);
  `OPENBLAS_CORETYPE` forces one; `OPENBLAS_L2_SIZE` changes its blocking;
- PyTorch picks ATen's kernels (`ATEN_CPU_CAPABILITY`: default, avx2, avx512), MKL its code
  path (`MKL_CBWR`) and oneDNN its ISA (`ONEDNN_MAX_CPU_ISA`);
- Open3D's Embree picks its ray-casting ISA (no switch exposed through Open3D);
- glibc's libm computes what NumPy does not vectorise.

`fingerprint()` records each choice (and, for the record only, the CPU's name, flags and thread
counts); `platform_key()` hashes the choices that select code paths, so that two machines with
the same key run the same kernels. Pinned digests are kept per platform key (tests/), and
every run's manifest records the fingerprint.

`PORTABLE_ENVIRONMENT` caps every library that lets itself be capped at the x86-64-v3 level
(AVX2 + FMA3), the widest level every machine since ~2015 has: on an AVX-512 machine it selects
the kernels an AVX2 machine runs. It must be in the environment before NumPy or torch is
imported: `SPL_PORTABLE=1` has `import spl` set it (`apply_portable`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

#: The variables that select a library's numerical code path (or its threads), recorded as found.
NUMERICAL_VARIABLES = (
    "NPY_DISABLE_CPU_FEATURES",
    "NPY_ENABLE_CPU_FEATURES",
    "OPENBLAS_CORETYPE",
    "OPENBLAS_L2_SIZE",
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "MKL_CBWR",
    "ATEN_CPU_CAPABILITY",
    "ONEDNN_MAX_CPU_ISA",
    "SPL_PORTABLE",
)

#: The x86-64-v3 cap (see the module docstring); names are NumPy 2.4's dispatch targets.
PORTABLE_ENVIRONMENT = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "OPENBLAS_CORETYPE": "Haswell",
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "AVX2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
}

#: CPU flags that some library dispatches on (the rest of /proc/cpuinfo's flags select nothing).
DISPATCH_FLAGS = (
    "sse4_2",
    "avx",
    "avx2",
    "fma",
    "f16c",
    "avx512f",
    "avx512cd",
    "avx512bw",
    "avx512dq",
    "avx512vl",
    "avx512_vnni",
    "avx512_bf16",
    "avx512_fp16",
    "avx512ifma",
    "avx512vbmi",
    "avx512vbmi2",
    "avx512_bitalg",
    "avx512_vpopcntdq",
    "amx_tile",
)


def cpu() -> dict[str, Any]:
    """The CPU's model name, vendor, the dispatch-relevant flags it has, and its logical cores."""
    info: dict[str, Any] = {"machine": platform.machine(), "model": "", "vendor": ""}
    flags: set[str] = set()
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key, value = key.strip(), value.strip()
        if key == "model name" and not info["model"]:
            info["model"] = value
        elif key == "vendor_id":
            info["vendor"] = value
        elif key == "flags" and not flags:
            flags = set(value.split())
    info["model"] = info["model"] or platform.processor()
    info["flags"] = [f for f in DISPATCH_FLAGS if f in flags]
    info["logical_cores"] = os.cpu_count()
    return info


def numpy_dispatch() -> dict[str, Any]:
    """NumPy's version, its baseline, its dispatch targets and those this CPU enables."""
    import numpy as np

    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # NumPy 1.x
        from numpy.core import _multiarray_umath as umath
    enabled = [t for t in umath.__cpu_dispatch__ if umath.__cpu_features__.get(t)]
    return {
        "version": np.__version__,
        "baseline": list(umath.__cpu_baseline__),
        "dispatch": list(umath.__cpu_dispatch__),
        "enabled": enabled,
    }


def blas() -> list[dict[str, Any]]:
    """Every BLAS and OpenMP library loaded (threadpoolctl): its kind, version, kernel, threads."""
    from threadpoolctl import threadpool_info

    keep = ("user_api", "internal_api", "prefix", "version", "architecture", "threading_layer", "num_threads")
    return [{k: lib.get(k) for k in keep} for lib in threadpool_info()]


def torch_dispatch() -> dict[str, Any]:
    import torch

    return {
        "version": torch.__version__,
        "capability": torch.backends.cpu.get_cpu_capability(),
        "mkl": torch.backends.mkl.is_available(),
        "mkldnn": torch.backends.mkldnn.is_available(),
        "threads": torch.get_num_threads(),
        "cuda": torch.cuda.is_available(),
    }


def fingerprint() -> dict[str, Any]:
    """Everything recorded about the numerical platform (JSON-ready); `key` = `platform_key`."""
    import open3d
    import scipy
    import scipy.linalg  # noqa: F401  loads SciPy's own OpenBLAS: the BLAS list must not depend on what ran before

    record: dict[str, Any] = {
        "cpu": cpu(),
        "python": platform.python_version(),
        "libc": "-".join(platform.libc_ver()),
        "numpy": numpy_dispatch(),
        "scipy": scipy.__version__,
        "open3d": open3d.__version__,
    }
    record["torch"] = torch_dispatch()
    record["blas"] = blas()  # after torch and SciPy: every BLAS and OpenMP runtime is then loaded
    record["environment"] = {v: os.environ[v] for v in NUMERICAL_VARIABLES if v in os.environ}
    record["key"] = platform_key(record)
    return record


@functools.cache
def current() -> dict[str, Any]:
    """This process's fingerprint, taken once (its code paths are fixed once its libraries load)."""
    return fingerprint()


def current_key() -> str:
    return current()["key"]


def platform_key(record: dict[str, Any]) -> str:
    """12 hex digits over what selects a code path: library versions, NumPy's enabled targets,
    each BLAS's kernel, torch's capability, the CPU's dispatch flags and libc. Not the CPU's
    name, its core count or any thread count: those select no kernel (thread counts are tested
    not to change outputs)."""
    torch = record.get("torch", {})
    selected = {
        "machine": record["cpu"]["machine"],
        "flags": record["cpu"]["flags"],
        "python": record["python"],
        "libc": record["libc"],
        "numpy": [record["numpy"]["version"], record["numpy"]["enabled"]],
        "scipy": record["scipy"],
        "open3d": record["open3d"],
        "torch": [torch.get("version"), torch.get("capability")],
        "blas": sorted(
            (lib["internal_api"] or "", lib["version"] or "", lib["architecture"] or "")
            for lib in record["blas"]
            if lib["user_api"] == "blas"
        ),
        "environment": {
            k: v for k, v in record["environment"].items() if k in PORTABLE_ENVIRONMENT or k == "OPENBLAS_L2_SIZE"
        },
    }
    return hashlib.sha256(json.dumps(selected, sort_keys=True).encode()).hexdigest()[:12]


def summary(record: dict[str, Any]) -> str:
    """One line: what a reader compares first."""
    torch = record.get("torch", {})
    kernels = ", ".join(f"{lib['internal_api']} {lib['architecture']}" for lib in record["blas"] if lib["architecture"])
    return (
        f"{record['cpu']['model']} ({record['cpu']['logical_cores']} cores); "
        f"numpy {record['numpy']['version']} [{' '.join(record['numpy']['enabled']) or 'baseline only'}]; "
        f"{kernels or 'no BLAS kernel reported'}; torch {torch.get('version', '-')} [{torch.get('capability', '-')}]; "
        f"open3d {record['open3d']}; key {record['key']}"
    )


def apply_portable() -> bool:
    """With SPL_PORTABLE=1, put `PORTABLE_ENVIRONMENT` into this process's environment before
    NumPy loads (`spl/__init__.py` calls this first; workers and notebook kernels inherit it).
    True when the cap is in force; a clear error when NumPy was imported before spl."""
    if os.environ.get("SPL_PORTABLE", "0") != "1":
        return False
    missing = {k: v for k, v in PORTABLE_ENVIRONMENT.items() if os.environ.get(k) != v}
    if missing and "numpy" in sys.modules:
        raise RuntimeError(
            "SPL_PORTABLE=1, but NumPy was imported before spl, too late to cap it: import spl first, or set "
            + " ".join(f"{k}='{v}'" for k, v in missing.items())
            + " in the environment"
        )
    os.environ.update(missing)
    return True
