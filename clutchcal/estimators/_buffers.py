"""Log-sized output arrays without transparent huge pages.

numpy asks the kernel for transparent huge pages on every allocation of 4 MiB or more
(``madvise(MADV_HUGEPAGE)``). On a host whose free memory is fragmented the kernel
then compacts memory on the first write to each 2 MiB page: 40-110 ms for a 1 h, 1 kHz
column (29 MB) on the benchmark machine, against ~12 ms with ordinary 4 KiB pages.
:func:`empty` undoes that advice for the one array it returns (numpy's global setting
is left alone) before anything is written to it. Elsewhere (no ``madvise``, other
systems) it is ``np.empty``.

Only when the memory is likely fresh, i.e. outputs of the previous call are still
alive (a caller that keeps its results): if they have all been freed (a caller that
drops them, e.g. a benchmark loop) the allocator hands back those just-released huge
pages, which costs no compaction, and the advice is skipped; likewise on the first
call. :func:`begin` decides once per call.
"""

from __future__ import annotations

import sys
import weakref

import numpy as np

_MADV_NOHUGEPAGE = 15
_MIN_BYTES = 1 << 22          # numpy's own threshold for the huge-page advice
_PAGE = 4096


def _load_madvise():
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes
        import mmap

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.madvise
        fn.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
        fn.restype = ctypes.c_int
        global _PAGE
        _PAGE = mmap.PAGESIZE
        return fn
    except Exception:   # no libc symbol: plain np.empty
        return None


_madvise = _load_madvise()


_handed: list[weakref.ref] = []     # the large arrays of the last call
_small_pages = False


def begin() -> None:
    """Start a call: 4 KiB pages if a large array of the last call is still alive."""
    global _small_pages
    _small_pages = any(r() is not None for r in _handed)
    _handed.clear()


def empty(n: int, dtype=np.float64) -> np.ndarray:
    """``np.empty(n, dtype)``, on 4 KiB pages when large and fresh (module docstring)."""
    out = np.empty(n, dtype=dtype)
    if out.nbytes >= _MIN_BYTES:
        _handed.append(weakref.ref(out))
    if _small_pages and _madvise is not None and out.nbytes >= _MIN_BYTES:
        start = out.ctypes.data
        lo = -(-start // _PAGE) * _PAGE
        hi = (start + out.nbytes) // _PAGE * _PAGE
        if hi > lo:
            _madvise(lo, hi - lo, _MADV_NOHUGEPAGE)     # advice only: errors ignored
    return out
