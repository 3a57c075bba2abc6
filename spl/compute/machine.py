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
(AVX2 + FMA3), the widest level every x86-64 machine since ~2015 has: on an AVX-512 machine it
selects the kernels an AVX2 machine runs (measured: an AVX-512 machine's quick study under the
cap gave the AVX2 reference machine's 22 pinned digests byte for byte, Embree included). It must
be in the environment before NumPy or torch is imported: `import spl` sets it (`apply_portable`)
when `SPL_PORTABLE` asks for it. A CPU below x86-64-v3 (or not x86-64) cannot be raised to that
level, so there the cap is not applied and the run is native.

The platform key names the kernels that computed a run, not the machine: a portable run on an
AVX-512 machine carries the key of an AVX2 machine's native run, whose bytes it makes.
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
    # OpenBLAS sizes its blocks by the L2 cache it detects unless told: one size everywhere
    "OPENBLAS_L2_SIZE": "512",
}

#: The /proc/cpuinfo flags of the x86-64-v3 level (with v2's below it): what the portable cap needs.
X86_64_V3_FLAGS = (
    "cx16",
    "lahf_lm",
    "popcnt",
    "sse4_1",
    "sse4_2",
    "ssse3",
    "avx",
    "avx2",
    "bmi1",
    "bmi2",
    "f16c",
    "fma",
    "abm",  # LZCNT
    "movbe",
    "xsave",
)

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
    info["x86_64_v3"] = info["machine"] in ("x86_64", "AMD64") and all(f in flags for f in X86_64_V3_FLAGS)
    info["logical_cores"] = os.cpu_count()
    return info


#: The dispatch flags at or below x86-64-v3: all a capped run's libraries may select on.
V3_DISPATCH_FLAGS = ("sse4_2", "avx", "avx2", "fma", "f16c")

#: Variables whose effect the record shows itself (NumPy's enabled targets, each BLAS's kernel,
#: torch's capability), so the key holds the effect, not the variable.
SHOWN_BY_THEIR_EFFECT = (
    "NPY_DISABLE_CPU_FEATURES",
    "NPY_ENABLE_CPU_FEATURES",
    "OPENBLAS_CORETYPE",
    "ATEN_CPU_CAPABILITY",
)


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
    record["mode"] = mode(record)
    record["key"] = platform_key(record)
    return record


def capped(record: dict[str, Any]) -> bool:
    """Whether the portable cap was in force for this record: every capping variable at its value
    on a CPU that reaches x86-64-v3 (below it, `apply_portable` does not set them)."""
    environment = record.get("environment", {})
    return bool(record["cpu"].get("x86_64_v3")) and all(
        environment.get(k) == v for k, v in PORTABLE_ENVIRONMENT.items()
    )


def mode(record: dict[str, Any]) -> str:
    """'portable' (every library capped at x86-64-v3: the reference bytes) or 'native'."""
    return "portable" if capped(record) else "native"


@functools.cache
def current() -> dict[str, Any]:
    """This process's fingerprint, taken once (its code paths are fixed once its libraries load)."""
    return fingerprint()


def current_key() -> str:
    return current()["key"]


def platform_key(record: dict[str, Any]) -> str:
    """12 hex digits over the kernels that computed: library versions, NumPy's enabled targets,
    each BLAS's kernel, torch's capability, the CPU's dispatch flags (Embree and libm pick their
    code by them) and libc. Not the CPU's name, its core count or any thread count: those select
    no kernel (thread counts are tested not to change outputs).

    Under the portable cap the flags above x86-64-v3 are left out, and so are the caps themselves:
    NumPy's targets, the BLAS kernel and torch's capability show what they selected, and MKL's and
    oneDNN's AVX2 caps on a CPU taken at the v3 level select what an AVX2 CPU runs anyway. libm's
    multi-versioned functions stop at FMA/AVX2; Embree's ISA is the one choice not capped, and the
    measurement says it changes no byte (the twin's scans are the same natively on AVX2 and
    AVX-512 machines)."""
    torch = record.get("torch", {})
    portable = capped(record)
    flags = [f for f in record["cpu"]["flags"] if f in V3_DISPATCH_FLAGS] if portable else record["cpu"]["flags"]
    hidden = set(SHOWN_BY_THEIR_EFFECT) | (set(PORTABLE_ENVIRONMENT) if portable else set())
    selected = {
        "machine": record["cpu"]["machine"],
        "flags": flags,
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
            k: v
            for k, v in record["environment"].items()
            if (k in PORTABLE_ENVIRONMENT or k == "OPENBLAS_L2_SIZE") and k not in hidden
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
        f"open3d {record['open3d']}; {record.get('mode', mode(record))} mode; key {record['key']}"
    )


#: What a run computes with when SPL_PORTABLE is not set (docs/reproducibility.md).
PORTABLE_BY_DEFAULT = False


def portable_requested() -> bool:
    """SPL_PORTABLE=1 asks for the cap, SPL_PORTABLE=0 for native kernels; unset, the default."""
    value = os.environ.get("SPL_PORTABLE", "").strip()
    if value not in ("", "0", "1"):
        raise ValueError(f"SPL_PORTABLE must be 0 (native kernels) or 1 (capped at x86-64-v3), got {value!r}")
    return PORTABLE_BY_DEFAULT if value == "" else value == "1"


def apply_portable() -> bool:
    """Put `PORTABLE_ENVIRONMENT` into this process's environment before NumPy loads when the cap
    is asked for (`spl/__init__.py` calls this first; workers and notebook kernels inherit it).
    True when the cap is in force. A CPU below x86-64-v3 cannot take it (OpenBLAS forced to
    Haswell would stop on an illegal instruction): native then, said once on stderr when
    SPL_PORTABLE=1 asked for it. A clear error when NumPy was imported before spl."""
    if not portable_requested():
        return False
    if not cpu()["x86_64_v3"]:
        if os.environ.get("SPL_PORTABLE") == "1":
            print(
                f"spl: SPL_PORTABLE=1 needs an x86-64-v3 CPU (AVX2, FMA, BMI2, ...), and this {platform.machine()} "
                "CPU is not one: running on its native kernels (results checked with tolerances, not bytes)",
                file=sys.stderr,
            )
        return False
    missing = {k: v for k, v in PORTABLE_ENVIRONMENT.items() if os.environ.get(k) != v}
    if missing and "numpy" in sys.modules:
        raise RuntimeError(
            "the portable mode was asked for, but NumPy was imported before spl, too late to cap it: import spl "
            "first, or set " + " ".join(f"{k}='{v}'" for k, v in missing.items()) + " in the environment"
        )
    # what the cap replaces, for a child that is to run natively (`native_environment`); a child
    # of a capped process inherits both, so the first process's values are kept
    os.environ.setdefault(BEFORE_CAP, json.dumps({k: os.environ.get(k) for k in PORTABLE_ENVIRONMENT}))
    os.environ.update(missing)
    return True


#: The variable in which `apply_portable` keeps the capped variables' values from before the cap.
BEFORE_CAP = "SPL_ENVIRONMENT_BEFORE_CAP"


def native_environment() -> dict[str, str]:
    """This process's environment for a child that computes on the machine's own kernels
    (SPL_PORTABLE=0): the capped variables as they were before `apply_portable` set them."""
    env = dict(os.environ)
    before = json.loads(env.pop(BEFORE_CAP, "{}"))
    for name in PORTABLE_ENVIRONMENT:
        if name in before:
            if before[name] is None:
                env.pop(name, None)
            else:
                env[name] = before[name]
    env["SPL_PORTABLE"] = "0"
    return env
