"""The pivot's landing checks and its new face walk each vertex chain once: the shortcuts of
:func:`bpa._kernels.advance` against the plain walks and :func:`bpa._kernels._add_face`."""
from __future__ import annotations

import numpy as np
import pytest

from bpa import _kernels as K
from bpa._front import new_front
from bpa._grid import in_cell_order
from surfaces import bunny_with_radii


def _naive_landed_chain(k, a, b, v_head, he):
    """Walk k's chain in Python: (a half-edge of k is not interior, k→b exists, first k→a)."""
    on_front, to_b, to_a = False, False, -1
    e = v_head[k]
    while e != -1:
        on_front |= he[e, K.HE_STATE] != K.INTERIOR
        to_b |= he[e, K.HE_TO] == b
        if he[e, K.HE_TO] == a and to_a == -1:
            to_a = int(e)
        e = he[e, K.HE_NEXT]
    return on_front, to_b, to_a


def _random_chains(rng, n_vertices, n_rows):
    """Half-edge rows (n_rows, 5) int32 linked into one chain per vertex, random ends/states."""
    he = np.zeros((n_rows, 5), np.int32)
    v_head = np.full(n_vertices, -1, np.int32)
    for e in range(n_rows):
        u = rng.integers(n_vertices)
        he[e, K.HE_FROM] = u
        he[e, K.HE_TO] = rng.integers(n_vertices)
        he[e, K.HE_STATE] = rng.integers(4)
        he[e, K.HE_NEXT] = v_head[u]
        v_head[u] = e
    return he, v_head


def test_ring_index_is_the_modulo_for_every_position_up_to_three_laps():
    for cap in (1, 2, 7, 4096):
        for i in range(3 * cap + 2):
            assert K._ring(np.int64(i), np.int64(cap)) == i % cap


def test_landed_chain_answers_what_the_separate_walks_answer():
    rng = np.random.default_rng(3)
    checked = {"on_front": 0, "to_b": 0, "to_a": 0}
    for trial in range(40):
        he, v_head = _random_chains(rng, 12, 60)
        for k in range(12):
            a, b = (int(x) for x in rng.choice(12, size=2, replace=False))
            got = K._landed_chain(np.int64(k), np.int64(a), np.int64(b), v_head, he)
            want = _naive_landed_chain(k, a, b, v_head, he)
            assert tuple(got) == want, (trial, k, a, b)
            checked["on_front"] += want[0]
            checked["to_b"] += want[1]
            checked["to_a"] += want[2] != -1
    assert min(checked.values()) > 20, checked   # every answer was seen both ways


def _copy(f):
    return K.Front(*(np.copy(x) for x in f))


@pytest.fixture(scope="module")
def half_built():
    """A front of the bunny stopped part way (budget), with its grid and inputs."""
    points, normals, radii = bunny_with_radii(6_000, seed=2)
    rho = radii[0]
    co = in_cell_order(points, normals / np.linalg.norm(normals, axis=1)[:, None], 2.0 * rho)
    pts, g, nrm, slab_cells = co.points, co.grid, co.rows, co.slab_cells
    n = len(pts)
    f = new_front(np.full(n, -1, np.int32), np.zeros(n, np.bool_), n)
    owner = np.zeros(n, np.int8)
    status = K.advance(pts, nrm, rho, g, owner, -1, 0, int(slab_cells[1]), f, 4_000)
    assert status == K.STATUS_BUDGET
    return pts, nrm, rho, g, owner, f


def test_pivot_face_leaves_the_front_exactly_as_add_face_does(half_built):
    """For every queued edge whose pivot would add a face (new vertex or a glue onto the
    front), both ways of adding it give the same faces, rows, chains, states and queue."""
    pts, nrm, rho, g, owner, f = half_built
    center, cells = np.empty(3), np.empty(27, np.int64)
    near = np.empty(K.PIVOT_CHUNK, np.int64)
    count = int(f.sc[K.SC_QCOUNT])
    queued = f.queue[(int(f.sc[K.SC_QHEAD]) + np.arange(count)) % len(f.queue)]
    tried = glued = 0
    for e in queued:
        e = np.int64(e)
        if f.he[e, K.HE_STATE] != K.ACTIVE:
            continue
        a, b = np.int64(f.he[e, K.HE_FROM]), np.int64(f.he[e, K.HE_TO])
        k = np.int64(K._pivot(e, pts, rho, g, owner, -1, f, center, cells, near))
        if k < 0 or k == f.he[e, K.HE_OPP] or not K._normals_agree(pts, nrm, b, a, k):
            continue
        on_front, to_b, to_a = K._landed_chain(k, a, b, f.v_head, f.he)
        if f.v_used[k] and (not on_front or to_b or K._find_he(a, k, f.v_head, f.he) != -1):
            continue
        plain, short = _copy(f), _copy(f)
        K._add_face(b, a, k, plain)
        K._add_pivot_face(b, a, k, e, np.int64(to_a), short)
        for name, x, y in zip(K.Front._fields, plain, short):
            np.testing.assert_array_equal(x, y, err_msg=name)
        tried += 1
        glued += to_a != -1
    assert tried > 50 and glued > 5, (tried, glued)   # new vertices and glues both covered
