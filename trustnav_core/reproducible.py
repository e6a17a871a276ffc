"""The reproducibility mode: one seed gives the same bits on every x86-64 CPU with AVX2.

The torch wheel, numpy and numba pick their floating-point kernels for the CPU they run on: an
AVX-512 machine sums in other vector widths and other blocking than an AVX2 one, and a reinforcement
learning run amplifies one ulp into another policy. The mode pins each library's choice to one
common baseline, AVX2 + FMA (x86-64-v3: every x86-64 CPU since Intel Haswell, 2013, and AMD Zen,
2017), through the environment variables each library reads when it loads:

============================  ==============  ==========================================================
variable                      value           what it pins
============================  ==============  ==========================================================
``ONEDNN_MAX_CPU_ISA``        ``AVX2``        oneDNN's convolutions: its AVX-512 kernels block and sum
                                              in another order
``MKL_CBWR``                  ``COMPATIBLE``  MKL's GEMMs and vector maths: the one branch of MKL's
                                              conditional numerical reproducibility that holds on every
                                              vendor's CPU (its ``AVX2`` branch is Intel's only: on an
                                              AMD CPU MKL falls back to ``AUTO``)
``NPY_DISABLE_CPU_FEATURES``  AVX-512 groups  numpy's AVX-512 loops (sin, cos, exp, … of the env)
``OPENBLAS_CORETYPE``         ``Haswell``     numpy's OpenBLAS: its AVX2 kernels, not SkylakeX's (the
                                              EKF's larger products)
``OMP_NUM_THREADS``           ``1``           torch's intra-op threads (two threads split the moment
                                              forward's sums differently); training pins one anyway
============================  ==============  ==========================================================

Measured and left out: ATen's capability (``ATEN_CPU_CAPABILITY=avx2`` gave every digest of the
fingerprint the AVX-512 kernels give; only ``F.elu``, which the networks do not call, rounds
differently, and the pin cost 10–20 % of the batched forward), numba's target CPU (``NUMBA_CPU_NAME``: the env's kernels compile without
fastmath, so no FMA contraction or reordering, and ``haswell`` and ``generic`` gave the same bits as
the host), MKL's instruction cap (``MKL_ENABLE_INSTRUCTIONS=AVX2``: no change), and pymunk (compiled
C, no dispatch). A process that sets more torch threads itself (``torch.set_num_threads``) leaves
the mode: :func:`status` checks the count.

The book's appendix "The same numbers on every CPU" measures which knob changes which result and what
the mode costs; ``tools/fingerprint.py`` and ``results/fingerprint/`` hold the check and the CPUs
it was reproduced on.

The variables must be set before torch, numpy and numba are imported, so ``import trustnav_core``
sets them first thing (a process started with them in its environment — a test worker, a book
kernel — has them from its start). A library imported before they were set keeps the kernels it
chose (``import torch`` loads numpy too): :func:`status` says so, :func:`~trustnav_core.manifest.write_manifest` records it with every result,
and training warns. ``TRUSTNAV_REPRODUCIBLE=0`` in the environment turns the mode off (for speed,
or to measure it); a variable the user set keeps the user's value, and :func:`status` reports it.
"""

from __future__ import annotations

import os
import sys

__all__ = ["SETTINGS", "SWITCH", "enabled", "apply", "status", "environment", "environment_without", "warn_if_off"]

SWITCH = "TRUSTNAV_REPRODUCIBLE"  # "0" turns the mode off
# variable -> (value, the module that must not be loaded before it is set)
SETTINGS: dict[str, tuple[str, str]] = {
    "ONEDNN_MAX_CPU_ISA": ("AVX2", "torch"),
    "MKL_CBWR": ("COMPATIBLE", "torch"),
    "NPY_DISABLE_CPU_FEATURES": ("X86_V4 AVX512_ICL AVX512_SPR", "numpy"),  # numpy 2's x86-64-v4 dispatch groups
    "OPENBLAS_CORETYPE": ("Haswell", "numpy"),
    "OMP_NUM_THREADS": ("1", "torch"),
}
MKL_BRANCHES = {0: "OFF", 1: "OFF", 2: "AUTO", 3: "COMPATIBLE", 4: "SSE2", 6: "SSSE3", 7: "SSE4_1", 8: "SSE4_2",
                9: "AVX", 10: "AVX2", 12: "AVX512", 14: "AVX512_E1"}  # mkl_cbwr.h
BASELINE_FLAGS = ("avx2", "fma")  # the CPU features the mode's kernels need (x86-64-v3)

_applied: list[bool] = []
_too_late: set[str] = set()  # libraries imported before apply() set a variable they read at load
_user_set: dict[str, str] = {}  # variable -> the value the user had set, where it differs from the mode's
_set_here: set[str] = set()  # the variables apply() set (absent from the environment the process started with)


def enabled() -> bool:
    """Whether the mode is asked for (``TRUSTNAV_REPRODUCIBLE`` unset or not ``"0"``)."""
    return os.environ.get(SWITCH, "1").strip() != "0"


def environment() -> dict[str, str]:
    """The variables of the mode, for a subprocess that does not import trustnav_core first."""
    return {var: value for var, (value, _) in SETTINGS.items()}


def environment_without() -> dict[str, str]:
    """This process's environment minus the variables the mode set in it: what a child process needs
    to run *outside* the mode (with ``TRUSTNAV_REPRODUCIBLE=0``), as the machine would have it."""
    return {k: v for k, v in os.environ.items() if k not in _set_here}


def apply() -> None:
    """Set the mode's variables (once, at ``import trustnav_core``); a user's own value is kept."""
    if _applied:
        return
    _applied.append(True)
    if not enabled():
        return
    for var, (value, module) in SETTINGS.items():
        if var in os.environ:
            if os.environ[var] != value:
                _user_set[var] = os.environ[var]
            continue  # set before the process's libraries loaded (a parent's environment): in force
        os.environ[var] = value
        _set_here.add(var)
        if module in sys.modules:  # loaded already: it read the environment without this variable
            _too_late.add(module)


def status() -> dict:
    """What the mode does in this process: ``on`` (asked for, every variable at the mode's value and
    set before its library loaded), ``asked``, the variables as they are, the libraries that were
    imported too early, the users' overrides, and the kernels torch actually dispatches to."""
    import torch

    late = sorted(_too_late)
    values = {var: os.environ.get(var) for var in SETTINGS}
    at_mode = all(values[var] == value for var, (value, _) in SETTINGS.items())
    aten, mkl = torch.backends.cpu.get_cpu_capability(), mkl_branch()
    dispatched = mkl in ("COMPATIBLE", None) and torch.get_num_threads() == 1
    return {"on": enabled() and at_mode and not late and dispatched and cpu_has_baseline(), "asked": enabled(),
            "variables": values, "imported_before": late, "user_set": dict(_user_set), "aten_capability": aten,
            "mkl_branch": mkl, "cpu_baseline": cpu_has_baseline(), "torch_threads": torch.get_num_threads()}


def mkl_branch() -> str | None:
    """The branch torch's MKL computes on (``mkl_cbwr_get``), or None where torch has no MKL."""
    import ctypes

    import torch

    try:
        lib = ctypes.CDLL(os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so"))
        get = lib.mkl_serv_cbwr_get
    except (OSError, AttributeError):
        return None
    get.restype, get.argtypes = ctypes.c_int, [ctypes.c_int]
    branch = get(1)  # MKL_CBWR_BRANCH
    return MKL_BRANCHES.get(branch, str(branch))


def cpu_has_baseline() -> bool:
    """Whether this CPU has the mode's baseline (AVX2 and FMA), from ``/proc/cpuinfo`` (Linux x86-64)."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((ln.split(":", 1)[1].split() for ln in f if ln.startswith("flags")), [])
    except OSError:
        return False
    return all(flag in flags for flag in BASELINE_FLAGS)


def warn_if_off(what: str) -> bool:
    """Warn (``UserWarning``) that ``what`` runs outside the mode, and why; True if it does."""
    import warnings

    s = status()
    if s["on"]:
        return False
    why = ("TRUSTNAV_REPRODUCIBLE=0" if not s["asked"] else
           f"{', '.join(s['imported_before'])} imported before trustnav_core" if s["imported_before"] else
           f"variables set by the user: {s['user_set']}" if s["user_set"] else
           "this CPU lacks AVX2/FMA" if not s["cpu_baseline"] else
           f"dispatch is ATen {s['aten_capability']}, MKL {s['mkl_branch']}, {s['torch_threads']} torch threads")
    warnings.warn(f"{what} runs outside the reproducibility mode ({why}): its floats may differ on another CPU; "
                  "import trustnav_core before torch and numpy, or start Python with the mode's variables set "
                  "(trustnav_core.reproducible.environment())", UserWarning, stacklevel=3)
    return True
