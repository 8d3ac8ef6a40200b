"""A reconstruction's memory is of ordinary pages: NumPy's huge-page advice is held off meanwhile,
and given back as it was found."""
from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import bpa
from bpa import _pages, _tiles
from bpa import pivoting as PV
from bpa._front import grown, new_front
from bpa._pages import in_small_pages, numpy_advises_huge_pages, small_pages

THP_MODE = Path("/sys/kernel/mm/transparent_hugepage/enabled")
LARGE = 64 << 20          # NumPy advises huge pages for arrays of 4 MiB or more

needs_switch = pytest.mark.skipif(numpy_advises_huge_pages() is None,
                                  reason="this NumPy has no huge-page switch")


def _thp_eligible(arr):
    """The ``THPeligible`` flag of the mapping that holds ``arr``'s middle byte (smaps; NumPy
    advises only the 2 MiB-aligned part of an array, which splits its mapping), and whether
    that mapping is the heap."""
    addr = arr.ctypes.data + arr.nbytes // 2
    inside = heap = False
    for line in Path("/proc/self/smaps").read_text().splitlines():
        head = line.split()[0]
        if "-" in head and not head.endswith(":"):
            lo, hi = (int(x, 16) for x in head.split("-"))
            inside = lo <= addr < hi
            heap = inside and line.rstrip().endswith("[heap]")
        elif inside and head == "THPeligible:":
            return int(line.split()[1]), heap
    raise AssertionError("no THPeligible line for the array's mapping")


@pytest.fixture
def advice_on():
    """NumPy's advice on for the test (the default), and put back as it was after it."""
    if _pages._set_madvise_hugepage is None:
        pytest.skip("this NumPy has no huge-page switch")
    # a reconstruction an earlier test left running in a thread (a distributed client's
    # worker, say) holds the advice off until it ends: wait for it
    deadline = time.monotonic() + 30.0
    while _pages._depth and time.monotonic() < deadline:
        time.sleep(0.05)
    if _pages._depth:
        pytest.skip("a reconstruction is still running in another thread of this process")
    before = _pages._set_madvise_hugepage(True)
    yield
    _pages._set_madvise_hugepage(before)


@pytest.mark.skipif(not sys.platform.startswith("linux") or not THP_MODE.exists()
                    or "[madvise]" not in THP_MODE.read_text(),
                    reason="needs Linux with transparent huge pages in 'madvise' mode")
def test_large_arrays_get_no_huge_page_advice_inside_where_they_do_outside():
    # in a fresh process: after other tests the allocator may serve a large array from heap
    # memory that an earlier array's advice still covers (bpa._pages says so), and then smaps
    # cannot tell what NumPy did
    script = textwrap.dedent("""
        import numpy as np
        from bpa._pages import small_pages
        from test_front_pages import LARGE, _thp_eligible
        before = np.empty(LARGE // 4, np.int32)
        with small_pages():
            inside = np.empty(LARGE // 4, np.int32)
        after = np.empty(LARGE // 4, np.int32)
        print([_thp_eligible(a) for a in (before, inside, after)])
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=Path(__file__).parent, timeout=120, check=True)
    (before, _), (inside, heap), (after, _) = ast.literal_eval(out.stdout.strip())
    assert not heap
    assert before == 1 and after == 1      # the controls: NumPy advises huge pages
    assert inside == 0


@needs_switch
def test_the_setting_is_given_back_after_nesting_and_after_an_exception(advice_on):
    with small_pages():
        assert numpy_advises_huge_pages() is False
        with small_pages():
            assert numpy_advises_huge_pages() is False
        assert numpy_advises_huge_pages() is False   # the outer call still runs
    assert numpy_advises_huge_pages() is True
    with pytest.raises(KeyError, match="x"):
        with small_pages():
            raise KeyError("x")
    assert numpy_advises_huge_pages() is True


@needs_switch
def test_an_entry_turns_the_advice_off_even_while_another_call_is_inside(advice_on):
    # another thread's call inside, and the caller turns the advice on meanwhile (what the
    # fixture does when an earlier test left a reconstruction running in a thread)
    with small_pages():
        _pages._set_madvise_hugepage(True)
        with small_pages():
            assert numpy_advises_huge_pages() is False
    assert numpy_advises_huge_pages() is True


@needs_switch
def test_a_caller_who_turned_the_advice_off_finds_it_off(advice_on):
    _pages._set_madvise_hugepage(False)
    with small_pages():
        pass
    assert numpy_advises_huge_pages() is False


@needs_switch
def test_overlapping_calls_in_threads_give_it_back_only_when_the_last_ends(advice_on):
    # a ends first while b is still inside: the advice must stay off until b ends
    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    seen = {}

    def a():
        with small_pages():
            a_in.set()
            b_in.wait(5)
        a_out.set()

    def b():
        a_in.wait(5)
        with small_pages():
            b_in.set()
            a_out.wait(5)
            seen["b, after a left"] = numpy_advises_huge_pages()
    threads = [threading.Thread(target=a), threading.Thread(target=b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert seen == {"b, after a left": False}
    assert numpy_advises_huge_pages() is True


def test_the_decorator_keeps_the_name_and_the_signature():
    import inspect

    @in_small_pages
    def f(x, *, y=2):
        """Doc."""
        return x + y
    assert f(1) == 3 and f.__name__ == "f" and f.__doc__ == "Doc."
    assert str(inspect.signature(f)) == "(x, *, y=2)"
    assert "radii" in inspect.signature(bpa.reconstruct).parameters


@needs_switch
def test_reconstruct_and_a_tile_run_without_the_advice_and_give_it_back(advice_on, monkeypatch):
    seen = []
    real_first, real_passes = PV._first_pass, _tiles._passes

    def first_pass(*args):
        seen.append(("reconstruct", numpy_advises_huge_pages()))
        return real_first(*args)

    def passes(*args):
        seen.append(("tile", numpy_advises_huge_pages()))
        return real_passes(*args)
    monkeypatch.setattr(PV, "_first_pass", first_pass)
    monkeypatch.setattr(_tiles, "_passes", passes)
    rng = np.random.default_rng(3)
    p = rng.normal(size=(400, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    mesh = bpa.reconstruct(p, 0.3, normals=p)
    assert len(mesh.faces) > 0
    assert numpy_advises_huge_pages() is True
    _tiles.reconstruct_tile(p, p, np.ones(len(p), np.bool_), (0.3,))
    assert numpy_advises_huge_pages() is True
    with pytest.raises(ValueError, match="radii must be > 0"):
        bpa.reconstruct(p, -1.0, normals=p)        # refused: the setting is given back too
    assert numpy_advises_huge_pages() is True
    assert seen == [("reconstruct", False), ("tile", False)]


def test_a_grown_front_keeps_its_rows():
    n = 1000
    f = new_front(np.full(n, -1, np.int32), np.zeros(n, np.bool_), n)
    assert f.faces.flags.c_contiguous and f.he.flags.c_contiguous
    f.sc[0] = f.he.shape[0] - 1                      # half-edge rows full: he must double
    f.sc[1] = f.faces.shape[0]                       # faces full: faces must double
    f.he[: f.sc[0]] = 3
    f.faces[:] = 7
    g = grown(f)
    assert g.he.shape[0] == 2 * f.he.shape[0] and g.faces.shape[0] == 2 * f.faces.shape[0]
    np.testing.assert_array_equal(g.he[: f.sc[0]], f.he[: f.sc[0]])
    np.testing.assert_array_equal(g.faces[: f.faces.shape[0]], f.faces)
