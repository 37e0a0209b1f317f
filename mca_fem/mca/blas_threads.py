"""One OpenBLAS thread for a block of small BLAS calls (:func:`one_blas_thread`).

numpy and scipy each load their own OpenBLAS, which by default starts a thread per core. For
the many short vector operations of an iterative eigen-solve (ARPACK's Lanczos steps on the
automata's linearised stiffness: a few hundred dot products and axpys of ~10⁴–10⁵ entries) the
threads' hand-offs cost more than the work, and on a machine loaded by other processes much
more: the stable step of a 7,500-automaton FCC block (45,126 dofs) took 2.4 s in ``eigsh``
with two OpenBLAS threads against 0.32 s with one (and the 30 power iterations before it
0.50 s against 0.056 s), the same eigenvalue to 1e-14. The context manager sets every loaded
OpenBLAS to one thread and puts the previous counts back on exit; without an OpenBLAS (or
its thread calls) it does nothing.
"""

from __future__ import annotations

import ctypes
from contextlib import contextmanager
from typing import Iterator

__all__ = ["one_blas_thread"]

#: (set, get) symbol names of the thread count, per OpenBLAS build (plain, scipy's, numpy's)
_SYMBOLS = (("openblas_set_num_threads", "openblas_get_num_threads"),
            ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
            ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"))

_LIBS: list[tuple] | None = None  # (set, get) function pairs of the loaded OpenBLAS libraries


def _loaded_openblas() -> list[str]:
    """Paths of the shared libraries with 'openblas' in their name mapped in this process."""
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            paths = {line.split()[-1] for line in fh if "openblas" in line.lower()}
    except OSError:
        return []
    return sorted(p for p in paths if p.startswith("/") and ".so" in p)


def _thread_calls() -> list[tuple]:
    global _LIBS
    if _LIBS is None:
        import numpy  # noqa: F401  (load numpy's and scipy's OpenBLAS before looking)
        import scipy.linalg  # noqa: F401

        calls = []
        for path in _loaded_openblas():
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for set_name, get_name in _SYMBOLS:
                if hasattr(lib, set_name) and hasattr(lib, get_name):
                    setter, getter = getattr(lib, set_name), getattr(lib, get_name)
                    setter.argtypes, setter.restype = [ctypes.c_int], None
                    getter.argtypes, getter.restype = [], ctypes.c_int
                    calls.append((setter, getter))
                    break
        _LIBS = calls
    return _LIBS


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with one thread in every loaded OpenBLAS (module docstring)."""
    calls = _thread_calls()
    before = [get() for _, get in calls]
    for setter, _ in calls:
        setter(1)
    try:
        yield
    finally:
        for (setter, _), n in zip(calls, before):
            setter(max(1, int(n)))
