"""What a result was computed on: the packages' versions and the CPU the kernels ran for.

The plans are bit-reproducible across CPUs, the closed loops are not (issue 45: numpy's
SIMD kernels, LLVM's code for the host and torch's CPU kernels each round differently with
and without AVX-512, and thirty searches in a row turn a last bit into another near-tied
action). So every figure someone may compare carries this record: ``phmcts --version``
prints it, ``bench --json`` and every experiment's ``run.json`` hold it (not the
``results.json`` settings, which ``--resume`` and ``merge`` compare: shards made on two
machines must still merge).

Reading it imports nothing heavy: versions come from the installed distributions'
metadata, the CPU from ``/proc/cpuinfo`` and llvmlite, numpy's SIMD from its own table.
"""

from __future__ import annotations

import os
import platform
import sys
from importlib import metadata

PACKAGES = ("phmcts", "numpy", "scipy", "pandas", "numba", "llvmlite", "torch", "lanelet2",
            "matplotlib", "tqdm", "ray")
"""The distributions whose versions the results depend on (``ray``: the optional extra)."""

CPU_SETTINGS = ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NPY_DISABLE_CPU_FEATURES",
                "ATEN_CPU_CAPABILITY", "OPENBLAS_CORETYPE", "OMP_NUM_THREADS")
"""Environment variables that change which machine code runs (set ones are recorded)."""


def package_versions() -> dict[str, str | None]:
    """``{distribution: version}`` (None: not installed)."""
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else the platform's processor string."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def numpy_simd() -> list[str]:
    """numpy's dispatched SIMD extensions that are enabled now (after
    ``NPY_DISABLE_CPU_FEATURES``), beyond its build's baseline."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # numpy < 2
        try:
            from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__
        except ImportError:
            return []
    return [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]


def llvm_cpu() -> str | None:
    """The CPU numba compiles for: ``NUMBA_CPU_NAME`` if set, else LLVM's host CPU."""
    if os.environ.get("NUMBA_CPU_NAME"):
        return os.environ["NUMBA_CPU_NAME"]
    try:
        from llvmlite import binding
        return binding.get_host_cpu_name()
    except Exception:  # noqa: BLE001 - a record, never a reason to fail
        return None


def environment() -> dict:
    """The record: python, platform, CPU, numpy's SIMD, numba's target CPU, torch's CPU
    capability (only when torch is already imported), the CPU settings that are set,
    and the package versions."""
    doc = {"python": platform.python_version(), "platform": platform.platform(),
           "cpu": cpu_model(), "cores": os.cpu_count(), "numpy_simd": numpy_simd(),
           "numba_cpu": llvm_cpu()}
    if "torch" in sys.modules:
        try:
            doc["torch_cpu_capability"] = sys.modules["torch"].backends.cpu.get_cpu_capability()
        except Exception:  # noqa: BLE001
            pass
    doc["cpu_settings"] = {k: os.environ[k] for k in CPU_SETTINGS if k in os.environ}
    doc["packages"] = package_versions()
    return doc


def version_text() -> str:
    """``phmcts --version``: the version, then the record one item a line."""
    env = environment()
    pk = env.pop("packages")
    lines = [f"phmcts {pk.pop('phmcts') or 'unknown'}"]
    lines += [f"  {k}: {v}" for k, v in env.items() if k != "cpu_settings"]
    lines.append("  cpu settings: " + (", ".join(f"{k}={v}" for k, v in
                                               env["cpu_settings"].items()) or "none set"))
    lines.append("  packages: " + ", ".join(f"{k} {v or '(not installed)'}"
                                            for k, v in pk.items()))
    return "\n".join(lines)
