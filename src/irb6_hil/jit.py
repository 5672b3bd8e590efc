"""A typed front for numba: ``njit`` compiles a per-cycle kernel, or leaves it as plain Python.

Kernels are ordinary Python functions over preallocated numpy arrays, written so that they are
valid both compiled and interpreted. ``njit`` compiles them in nopython mode with numpy's floating
point semantics (division by zero gives inf or nan, no exception) and caches the machine code on
disk (``__pycache__`` next to the source, or ``$NUMBA_CACHE_DIR``), so only the first run after
an install or an edit pays the compile time. Where no cache location is writable the kernels are
compiled in every process (a few seconds at start-up).

Two rules for kernel modules, both from how numba's cache works:

* A cached kernel may call only kernels defined in the same file: the cache is keyed on the
  caller's source file alone, so an edit to a callee in another file would leave stale machine
  code in use.
* Module constants used inside a kernel are frozen into the machine code; they must be true
  constants (row indices, not settings).

Without numba (not installed, or no executable memory under systemd's MemoryDenyWriteExecute=yes)
or with ``NUMBA_DISABLE_JIT=1`` the kernels run as the Python they are: the same results, slower.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType
from typing import Any, TypeVar, cast

KernelT = TypeVar("KernelT", bound=Callable[..., Any])

_numba: ModuleType | None
try:
    _numba = importlib.import_module("numba")
except (ImportError, OSError) as err:  # OSError: llvmlite found no executable memory
    _numba = None
    UNAVAILABLE_REASON = f"{type(err).__name__}: {err}"
else:
    UNAVAILABLE_REASON = "NUMBA_DISABLE_JIT is set" if _numba.config.DISABLE_JIT else ""
    if UNAVAILABLE_REASON:
        _numba = None

JIT_AVAILABLE = _numba is not None


def njit(function: KernelT) -> KernelT:
    """Compile ``function`` lazily (at its first call) with numba, cached; or return it as is."""
    if _numba is None:
        return function
    try:
        compiled = _numba.njit(cache=True, nogil=True, error_model="numpy")(function)
    except RuntimeError:  # no writable cache location: compile in every process instead
        compiled = _numba.njit(cache=False, nogil=True, error_model="numpy")(function)
    return cast(KernelT, compiled)
