"""The front's large arrays live in memory of small pages: no transparent-huge-page advice."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from bpa import _front
from bpa._front import SMALL_PAGES_FROM, empty_small_pages, grown, new_front

THP_MODE = Path("/sys/kernel/mm/transparent_hugepage/enabled")


def _thp_eligible(arr):
    """The ``THPeligible`` flag of the mapping that holds ``arr``'s middle byte (smaps; NumPy
    advises only the 2 MiB-aligned part of an array, which splits its mapping)."""
    addr = arr.ctypes.data + arr.nbytes // 2
    inside = False
    for line in Path("/proc/self/smaps").read_text().splitlines():
        head = line.split()[0]
        if "-" in head and not head.endswith(":"):
            lo, hi = (int(x, 16) for x in head.split("-"))
            inside = lo <= addr < hi
        elif inside and head == "THPeligible:":
            return int(line.split()[1])
    raise AssertionError("no THPeligible line for the array's mapping")


def test_large_arrays_are_writable_c_contiguous_views_like_np_empty():
    rows = SMALL_PAGES_FROM // 20 + 7
    arr = empty_small_pages((rows, 5), np.int32)
    assert arr.shape == (rows, 5) and arr.dtype == np.int32
    assert arr.flags.c_contiguous and arr.flags.writeable
    part = arr[10:20]
    assert part.base is arr          # what the slab threads' in-place merge relies on
    arr[:] = np.arange(rows * 5, dtype=np.int32).reshape(rows, 5)
    assert int(arr[-1, -1]) == rows * 5 - 1 and int(part[0, 0]) == 50


def test_small_and_empty_arrays_are_plain_np_empty():
    for shape in ((0, 5), (10, 3), (SMALL_PAGES_FROM // 8 - 1,)):
        arr = empty_small_pages(shape, np.int32)
        assert arr.shape == shape and arr.base is None


@pytest.mark.skipif(not sys.platform.startswith("linux") or not THP_MODE.exists()
                    or "[madvise]" not in THP_MODE.read_text(),
                    reason="needs Linux with transparent huge pages in 'madvise' mode")
def test_large_arrays_get_no_huge_page_advice_where_numpy_arrays_do():
    n = 4 * SMALL_PAGES_FROM
    ours = empty_small_pages((n // 4,), np.int32)
    numpys = np.empty(n // 4, np.int32)
    assert _thp_eligible(numpys) == 1     # the control: NumPy advises huge pages
    assert _thp_eligible(ours) == 0


def test_a_front_and_its_grown_copy_use_small_pages(monkeypatch):
    calls = []
    real = _front.empty_small_pages

    def spy(shape, dtype):
        calls.append(tuple(shape))
        return real(shape, dtype)

    monkeypatch.setattr(_front, "empty_small_pages", spy)
    n = 1000
    f = new_front(np.full(n, -1, np.int32), np.zeros(n, np.bool_), n)
    assert calls == [f.faces.shape, f.he.shape]
    f.sc[0] = f.he.shape[0] - 1                      # half-edge rows full: he must double
    f.sc[1] = f.faces.shape[0]                       # faces full: faces must double
    f.he[: f.sc[0]] = 3
    g = grown(f)
    assert calls[2:] == [g.faces.shape, g.he.shape]
    assert g.he.shape[0] == 2 * f.he.shape[0] and g.faces.shape[0] == 2 * f.faces.shape[0]
    np.testing.assert_array_equal(g.he[: f.sc[0]], f.he[: f.sc[0]])
