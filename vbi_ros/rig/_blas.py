"""Run small dense eigen-solves single-threaded.

The FE eigenproblems of model updating are small (~200 DOFs) and solved thousands of times.
Multi-threaded OpenBLAS gains nothing at that size and, on a loaded machine, its spinning
threads make each solve 10-100x slower. :func:`single_threaded_blas` sets the thread count of
every OpenBLAS loaded in the process to 1 for the duration of a block (via its C API, found
with ctypes; ``threadpoolctl`` is not a dependency) and restores it afterwards. Where no
OpenBLAS can be found (other BLAS, other OS) it does nothing.
"""
from __future__ import annotations

import contextlib
import ctypes
import threading
from typing import List, Tuple

_PAIRS = (("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
          ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
          ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
          ("openblas_set_num_threads", "openblas_get_num_threads"))
_lock = threading.Lock()
_depth = 0
_saved: List[Tuple[object, object, int]] = []


def _openblas_handles():
    paths = set()
    try:
        with open("/proc/self/maps", "r") as fh:
            for line in fh:
                p = line.split()[-1]
                if "openblas" in p.lower() and ".so" in p:
                    paths.add(p)
    except OSError:
        return []
    out = []
    for p in sorted(paths):
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        for s, g in _PAIRS:
            if hasattr(lib, s) and hasattr(lib, g):
                setter, getter = getattr(lib, s), getattr(lib, g)
                setter.argtypes = [ctypes.c_int]
                getter.restype = ctypes.c_int
                out.append((setter, getter))
                break
    return out


@contextlib.contextmanager
def single_threaded_blas():
    """Context manager: OpenBLAS uses one thread inside the block (re-entrant)."""
    global _depth, _saved
    with _lock:
        if _depth == 0:
            try:
                handles = _openblas_handles()
                _saved = [(s, g, int(g())) for s, g in handles]
                for s, _, _ in _saved:
                    s(1)
            except Exception:  # pragma: no cover - never fail because of an optimisation
                _saved = []
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                for s, _, n in _saved:
                    try:
                        s(max(1, n))
                    except Exception:  # pragma: no cover
                        pass
                _saved = []
