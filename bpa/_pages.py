"""Memory of ordinary pages for a reconstruction: NumPy's huge-page advice held off meanwhile.

On Linux, NumPy advises the kernel to back every array of 4 MiB or more with transparent huge
pages (``madvise(MADV_HUGEPAGE)``). Where the first touch of a huge page is slow (a virtual
machine whose host supplies the 2 MiB at once, direct compaction of fragmented memory), that
first touch costs more than the work done in the memory, and a reconstruction writes most of
its memory once. Measured 2026-12-16 on the project's 2-core VM (Linux 6.18, NumPy 2.4.6,
transparent huge pages in ``madvise`` mode, commit c0165b6): touching every page of a fresh
200 MB ``np.empty`` in a fresh process took 2.32 s with the advice and 0.12 s without it, and
``bpa.reconstruct`` of the 1 M-point bunny on one thread (fresh process, after a warm-up
call) took 2.92-3.33 s with the advice (0.75-1.00 s of it system time) and 2.40-2.52 s without
it (0.13-0.16 s), the same user seconds (docs/bpa.md, "The first touch of huge pages").
C++ implementations (std::vector, malloc) get no such advice either.

:func:`small_pages` turns NumPy's advice off for the duration of a call and back to what it
was when the last such call in the process ends (a lock and a count make that hold for calls
in several threads at once). The setting is NumPy's, for the whole process: arrays that other
threads of the caller allocate meanwhile get ordinary pages too, which changes their speed and
nothing else. Memory that the allocator hands out again keeps the advice it was given before
(heap memory below glibc's mmap threshold, at most 32 MiB an array), and has usually had its
first touch already. NumPy's switch (``numpy._core.multiarray._set_madvise_hugepage``, the
run-time form of ``NUMPY_MADVISE_HUGEPAGE``, documented with that variable) is looked up
once; without it, :func:`small_pages` changes nothing.
"""
from __future__ import annotations

import functools
import threading
from contextlib import contextmanager

__all__ = ["small_pages", "in_small_pages", "numpy_advises_huge_pages"]

try:
    from numpy._core.multiarray import _get_madvise_hugepage, _set_madvise_hugepage
except ImportError:  # a NumPy without the switch: nothing to turn off
    _get_madvise_hugepage = _set_madvise_hugepage = None

_lock = threading.Lock()
_depth = 0          # calls inside small_pages now, in all threads
_saved = False      # NumPy's setting before the first of them


def numpy_advises_huge_pages() -> bool | None:
    """Whether NumPy gives new large arrays huge-page advice now (None: NumPy has no switch)."""
    return None if _get_madvise_hugepage is None else bool(_get_madvise_hugepage())


@contextmanager
def small_pages():
    """Hold NumPy's huge-page advice off while the block runs (see the module's docstring)."""
    global _depth, _saved
    if _set_madvise_hugepage is None:
        yield
        return
    with _lock:
        # turned off at every entry, not only the first: the caller (or a test) may have
        # turned it on again while another call in another thread was inside
        before = bool(_set_madvise_hugepage(False))
        if _depth == 0:
            _saved = before
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _set_madvise_hugepage(_saved)


def in_small_pages(fn):
    """``fn`` run inside :func:`small_pages` (a decorator; the wrapper keeps its signature)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with small_pages():
            return fn(*args, **kwargs)
    return wrapper
