"""Process settings: one that keeps results the same on every x86 machine, and one that
makes rampbench's workloads cheaper without changing a result.

**The C library's transcendentals, everywhere** (:func:`libm_transcendentals`). On a
machine with AVX-512, numpy 2 dispatches ``sin``, ``cos``, ``exp``, ``log``, ``arctan2``
and others to SIMD kernels that differ from the C library's in the last bit, while the
compiled kernels (numba: the traffic core, the ego's controller, the safety field) call
the C library. The same seed then gives other bits, and the compiled-against-reference
equivalence tests fail, only on such machines. ``NPY_DISABLE_CPU_FEATURES`` keeps numpy
on its C-library paths; it must be set before numpy is first imported, so ``import
rampbench`` sets it (unless the user has set it) when numpy is not loaded yet, and the
processes rampbench starts inherit it. Cost: numpy's AVX-512 loops, which nothing here
is bound by.

**Freed memory kept** (:func:`keep_freed_memory`).

glibc's ``malloc`` hands blocks above its mmap threshold (128 KiB at first, adapting up
to 32 MiB) straight to ``mmap`` and gives freed heap above its trim threshold back to
the kernel. A learning step allocates and frees a few MiB of activations and gradients
every time (PER-HRL's GAT pair tensor alone is ~1 MiB a pass), so each step faults
every page of them in afresh: about a thousand minor page faults per forward pass, which
under a virtual machine cost a third of the pass. Keeping freed memory in the process
(mmap threshold at its maximum, no trimming) takes the faults away; the arithmetic is
the same, so results are the same to the bit. The price is resident memory that does
not shrink after a peak, tens of MiB here.

Set ``RAMPBENCH_KEEP_FREED_MEMORY=0`` to leave the allocator alone (e.g. when rampbench
runs inside a larger process that must return memory).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  # glibc's ceiling on 64-bit
_TRIM_THRESHOLD = 1 << 30

_configured: bool | None = None

# numpy 2.4's name of the AVX-512 group, and the names of the features in earlier numpy
AVX512_FEATURES = "X86_V4 AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX " \
    "AVX512_CNL AVX512_ICL AVX512_SPR"  # fmt: skip


def libm_transcendentals() -> bool:
    """Keep numpy off its AVX-512 transcendental kernels (see the module docstring);
    False when numpy was imported already (too late to choose) and the setting absent."""
    import sys

    if "NPY_DISABLE_CPU_FEATURES" in os.environ:
        return True
    if "numpy" in sys.modules:
        return False
    os.environ["NPY_DISABLE_CPU_FEATURES"] = AVX512_FEATURES
    return True


def keep_freed_memory() -> bool:
    """Ask glibc to keep freed memory for reuse (once per process); False where there is
    no glibc ``mallopt`` or the user opted out, True when both settings took."""
    global _configured
    if _configured is not None:
        return _configured
    _configured = False
    if os.environ.get("RAMPBENCH_KEEP_FREED_MEMORY", "1") == "0":
        return False
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (macOS, Windows, musl without it)
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    took = mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX) == 1
    took = mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD) == 1 and took
    _configured = took
    return took
