"""Grid runtime through the Python bindings: layout, interpolation, FD, stamping, frustum."""
import ctypes

import numpy as np
import pytest

from vdsl.toolchain.cbuild import load_library
from vdsl.runtime import gridmath as gm
from vdsl.runtime.grid import Frustum, Grid

KINDS = ["dense", "sparse1", "sparse2"]


def make(kind, shape=(24, 24, 24), **kw):
    return Grid(shape, kind, **kw)


# ---------------------------------------------------------------------------------------------
# basics
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("block", [4, 8])
@pytest.mark.parametrize("channels", [1, 4])
def test_set_get_roundtrip(kind, block, channels):
    rng = np.random.default_rng(0)
    bg = np.float32(-2.0)
    with Grid((30, 17, 9), kind, block=block, channels=channels, background=bg) as g:
        ijk = np.unique(rng.integers(0, [30, 17, 9], size=(200, 3)), axis=0)
        vals = rng.normal(size=(len(ijk),) + (() if channels == 1 else (channels,)))
        g.set(ijk, vals)
        np.testing.assert_array_equal(g.get(ijk), vals.astype(np.float32))
        dense = np.full((30, 17, 9) + (() if channels == 1 else (channels,)), bg, np.float32)
        dense[tuple(ijk.T)] = vals
        np.testing.assert_array_equal(g.to_dense(), dense)
        out = g.get([[-1, 0, 0], [30, 0, 0], [0, 17, 0]])
        assert np.all(out == bg)
        with pytest.raises(IndexError):
            g.set([[30, 0, 0]], 1.0)
        if kind != "dense":
            blocks = {tuple(b) for b in (ijk // block)}
            assert g.blocks_allocated == len(blocks)
            assert g.fraction_allocated == pytest.approx(len(blocks) * block ** 3 / (30 * 17 * 9))
            assert sorted(map(tuple, g.block_coords)) == sorted(blocks)


@pytest.mark.parametrize("kind", KINDS)
def test_numpy_views_are_zero_copy(kind):
    g = make(kind, block=4)
    g.set([[5, 6, 7]], 3.0)
    d = g.data
    off = int(np.flatnonzero(d == 3.0)[0])
    g.set([[5, 6, 7]], 9.0)                  # a later write shows in the view: no copy
    assert d[off] == 9.0
    with pytest.raises(ValueError):          # read-only: writes go through set/stamp
        d[off] = 1.0
    if kind != "dense":
        idx = g.index
        empty = -1 if kind == "sparse1" else 0       # two-level: slot 0 = empty tile / bg block
        assert idx.dtype == np.int32 and (idx == empty).sum() == len(idx) - (1 if kind == "sparse1" else 2)
    h = g.header
    assert (h.nx, h.ny, h.nz, h.channels) == (24, 24, 24, 1)
    assert g.nbytes > 0 and g.capacity_bytes >= g.nbytes
    g.close()
    g.close()
    with pytest.raises(ValueError):
        g.get([[0, 0, 0]])


def test_two_level_layout_by_hand():
    """The two-level layout of docs/grids.md, checked entry by entry: top entries name tile slots
    (0 = the shared all-empty tile), tile entries name data blocks (0 = the shared background
    block), so every entry is a valid slot and lookups test nothing."""
    bg = np.float32(-0.5)
    g = Grid((24, 24, 24), "sparse2", block=4, tile=2, background=bg)
    h = g.header
    assert (h.bx, h.tx, h.ntop) == (6, 3, 27)
    T3, B3 = 8, 64
    assert len(g.index) == 27 + T3 and not g.index.any()            # top + the empty tile
    np.testing.assert_array_equal(g.data, np.full(B3, bg))          # the background block
    g.set([[5, 6, 17]], 3.0)     # block (1, 1, 4) -> tile (0, 0, 2), local block (1, 1, 0)
    idx, data = g.index, g.data
    top = idx[:27]
    assert top[0 + 3 * (0 + 3 * 2)] == 1 and np.count_nonzero(top) == 1
    assert not idx[27:27 + T3].any()                                 # empty tile stays empty
    tile1 = idx[27 + T3:27 + 2 * T3]
    assert tile1[1 + 2 * (1 + 2 * 0)] == 1 and np.count_nonzero(tile1) == 1
    assert len(data) == 2 * B3 and (data[:B3] == bg).all()
    assert data[B3 + (5 % 4) + 4 * ((6 % 4) + 4 * (17 % 4))] == 3.0
    assert (h.nblocks, h.ntiles) == (1, 1) and g.block_coords.tolist() == [[1, 1, 4]]
    # empty voxels, in an allocated tile or not, read the background through the shared slots
    np.testing.assert_array_equal(g.get([[0, 0, 0], [4, 4, 20], [23, 23, 23]]), [bg] * 3)
    g.close()


@pytest.mark.parametrize("kind", ["sparse1", "sparse2"])
def test_huge_2750_cubed(kind):
    """The appendix's 2750^3 grid (2.08e10 voxels > 2^34): far corner set/get, no dense volume."""
    g = Grid((2750, 2750, 2750), kind, block=8)
    assert g.header.nvoxels == 2750 ** 3
    g.set([[2749, 2749, 2749], [2749, 0, 2749]], [1.5, 2.5])
    np.testing.assert_array_equal(g.get([[2749, 2749, 2749], [2749, 0, 2749], [2748, 2749, 2749]]),
                                  [1.5, 2.5, 0.0])
    assert g.blocks_allocated == 2
    assert g.nbytes < 200e6                  # the dense float volume would be 83 GB
    assert g.sample([[2749.5, 2749.5, 2749.5]])[0] == 1.5
    g.close()


def test_bad_arguments():
    with pytest.raises(ValueError):
        Grid((8, 8, 8), "sparse1", block=6)
    with pytest.raises(ValueError):
        Grid((8, 8, 8), "sparse1", channels=3)
    with pytest.raises(ValueError):
        Grid((8, 8, 8), "octree")


# ---------------------------------------------------------------------------------------------
# interpolation and finite differences
def _fill(g, f):
    nx, ny, nz = g.shape
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    ijk = np.stack([i.ravel(), j.ravel(), k.ravel()], 1)
    pos = g.sample_positions(ijk[:, 0], ijk[:, 1], ijk[:, 2]).astype(np.float64)
    g.set(ijk, f(pos))


def _poly(rng, deg):
    """Random tensor-product-plus-sum polynomial with per-variable degree <= deg (on [-1,1])."""
    cs = rng.normal(size=(6, deg + 1))
    P = [np.polynomial.Polynomial(c) for c in cs]

    def f(x):
        u = (x - 0.0) / 8.0
        return (P[0](u[:, 0]) * P[1](u[:, 1]) * P[2](u[:, 2]) + P[3](u[:, 0]) + P[4](u[:, 1])
                + P[5](u[:, 2]))

    def grad(x):
        u = x / 8.0
        D = [p.deriv() for p in P]
        gx = D[0](u[:, 0]) * P[1](u[:, 1]) * P[2](u[:, 2]) + D[3](u[:, 0])
        gy = P[0](u[:, 0]) * D[1](u[:, 1]) * P[2](u[:, 2]) + D[4](u[:, 1])
        gz = P[0](u[:, 0]) * P[1](u[:, 1]) * D[2](u[:, 2]) + D[5](u[:, 2])
        return np.stack([gx, gy, gz], 1) / 8.0
    return f, grad


@pytest.mark.parametrize("N", range(1, 9))
def test_interp_exact_to_degree_2N_minus_1(N):
    """float64 build: order-N interpolation reproduces per-variable degree 2N-1, not 2N."""
    rng = np.random.default_rng(N)
    n = 2 * N + 6
    org = -(n / 2) * 1.0
    g = Grid((n, n, n), "sparse2", block=4, dtype=np.float64, origin=(org,) * 3, voxel_size=1.0)
    f, _ = _poly(rng, 2 * N - 1)
    _fill(g, f)
    pts = rng.uniform(-1.5, 1.5, size=(40, 3))
    got = g.sample(pts, interp=N)
    np.testing.assert_allclose(got, f(pts), rtol=1e-10, atol=1e-10)
    f2, _ = _poly(np.random.default_rng(100 + N), 2 * N)
    _fill(g, f2)
    assert np.max(np.abs(g.sample(pts, interp=N) - f2(pts))) > 1e-8


@pytest.mark.parametrize("N", range(1, 9))
def test_fd_exact_to_degree_2N(N):
    """float64 build: order-N central differences are exact for degree 2N (at samples, and
    off-sample with an interpolant of order N+1 <= 8), and not for degree 2N+1."""
    rng = np.random.default_rng(N)
    M = min(N + 1, 8)
    n = 2 * (N + M) + 6
    org = -(n / 2) * 1.0
    g = Grid((n, n, n), "sparse1", block=8, dtype=np.float64, origin=(org,) * 3)
    f, grad = _poly(rng, 2 * N)
    _fill(g, f)
    nodes = g.sample_positions(*rng.integers(n // 2 - 2, n // 2 + 2, size=(3, 10)))
    np.testing.assert_allclose(g.gradient(nodes, fd_order=N, interp=1), grad(nodes),
                               rtol=1e-9, atol=1e-9)
    if 2 * M - 1 >= 2 * N:
        pts = rng.uniform(-1, 1, size=(5, 3))
        np.testing.assert_allclose(g.gradient(pts, fd_order=N, interp=M), grad(pts),
                                   rtol=1e-9, atol=1e-9)
    f2, grad2 = _poly(np.random.default_rng(50 + N), 2 * N + 1)
    _fill(g, f2)
    assert np.max(np.abs(g.gradient(nodes, fd_order=N) - grad2(nodes))) > 1e-9


def test_weights_in_c_match_gridmath():
    """The C tables (generated header) give the same weights as gridmath (float64 build)."""
    g = Grid((40, 1, 1), "dense", dtype=np.float64)
    for N in range(1, 9):
        for t in (0.0, 0.3, 0.71):
            w = gm.lagrange_weights(N, t)
            # a delta at sample 20 read at cell coordinate 20.5 - j + t has weight w_j
            g.set(np.c_[np.arange(40), np.zeros(40), np.zeros(40)], 0.0)
            g.set([[20, 0, 0]], 1.0)
            for jj, j in enumerate(gm.stencil(N)):
                x = 20.5 - j + t
                got = g.sample([[x, 0.5, 0.5]], interp=N, boundary="clamp")[0]
                assert got == pytest.approx(w[jj], abs=1e-12)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("channels", [1, 4])
@pytest.mark.parametrize("interp", [1, 2, 3])
def test_kinds_give_identical_samples(kind, channels, interp):
    rng = np.random.default_rng(7)
    ref = Grid((20, 20, 20), "dense", channels=channels, background=0.25, voxel_size=0.1,
               origin=(-1, -1, -1))
    g = Grid((20, 20, 20), kind, channels=channels, block=4, background=0.25, voxel_size=0.1,
             origin=(-1, -1, -1))
    ijk = rng.integers(3, 17, size=(300, 3))
    vals = rng.normal(size=(300,) + (() if channels == 1 else (channels,)))
    ref.set(ijk, vals)
    g.set(ijk, vals)
    pts = rng.uniform(-1.2, 1.2, size=(500, 3))
    for boundary in ("background", "clamp"):
        a = ref.sample(pts, interp=interp, boundary=boundary)
        b = g.sample(pts, interp=interp, boundary=boundary)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ref.gradient(pts, fd_order=2, interp=interp, boundary=boundary),
                                      g.gradient(pts, fd_order=2, interp=interp, boundary=boundary))


def test_boundary_rules():
    g = Grid((4, 4, 4), "sparse1", block=4, background=-1.0)
    _fill(g, lambda p: np.full(len(p), 5.0))
    # far outside: background / clamped edge value
    assert g.sample([[100, 2, 2]])[0] == -1.0
    assert g.sample([[100, 2, 2]], boundary="clamp")[0] == 5.0
    # half a voxel outside the last sample: trilinear blends with background
    assert g.sample([[4.0, 2, 2]])[0] == pytest.approx(0.5 * 5 + 0.5 * -1)
    assert g.sample([[4.0, 2, 2]], boundary="clamp")[0] == 5.0
    assert g.sample([[np.nan, 2, 2]])[0] == -1.0


# ---------------------------------------------------------------------------------------------
# stamping
def _field(p):
    p = np.asarray(p, np.float32)
    r = np.sqrt((p * p).sum(1, dtype=np.float32))
    return np.where(r < np.float32(0.6), np.float32(1.5) + np.sin(np.float32(3) * p[:, 0]),
                    np.float32(0)).astype(np.float32)


def _ref_stamp(ref, pos, f, lo, hi, blend, alpha, channels):
    inside = np.all((pos >= np.float32(lo)) & (pos <= np.float32(hi)), axis=-1)
    v = f(pos[inside])
    if channels > 1:
        v = np.stack([v * (c + 1) for c in range(channels)], -1).astype(np.float32)
    g = ref[inside]
    a = np.float32(alpha)
    out = {"add": lambda: g + v, "replace": lambda: v + np.zeros_like(g),
           "max": lambda: np.maximum(g, v), "min": lambda: np.minimum(g, v),
           "alpha": lambda: g * a + v * (np.float32(1) - a)}[blend]()
    ref[inside] = out


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("blend", ["add", "replace", "max", "min", "alpha"])
@pytest.mark.parametrize("channels", [1, 4])
def test_blend_matches_numpy_reference(kind, blend, channels):
    n = 24
    g = Grid((n, n, n), kind, block=4, channels=channels, voxel_size=2 / n, origin=(-1, -1, -1))
    ii, jj, kk = np.meshgrid(*(np.arange(n),) * 3, indexing="ij")
    pos = g.sample_positions(ii, jj, kk)
    ref = np.zeros((n, n, n) + (() if channels == 1 else (channels,)), np.float32)

    def fch(p):
        v = _field(p)
        return v if channels == 1 else np.stack([v * (c + 1) for c in range(channels)], -1)

    def shifted(p):
        return _field(p - np.float32([0.3, 0.1, 0.0])) - np.float32(0.5) * (p[:, 1] > 0.2)

    def sch(p):
        v = shifted(p).astype(np.float32)
        return v if channels == 1 else np.stack([v * (c + 1) for c in range(channels)], -1)

    g.stamp(fch, ((-1, -1, -1), (1, 1, 1)), blend="replace")
    _ref_stamp(ref, pos, _field, (-1, -1, -1), (1, 1, 1), "replace", 0, channels)
    lo, hi = (-0.7, -0.33, -0.9), (0.8, 0.7, 0.05)
    g.stamp(sch, (lo, hi), blend=blend, alpha=0.3)
    _ref_stamp(ref, pos, shifted, lo, hi, blend, 0.3, channels)
    np.testing.assert_array_equal(g.to_dense(), ref)
    if kind != "dense":
        # blocks holding a non-background value are allocated; nothing outside the first
        # stamp's non-background blocks and the second box is
        nonbg = lambda a: np.any(a != 0, axis=-1) if channels > 1 else a != 0
        need = {tuple(x) for x in np.argwhere(nonbg(ref)) // 4}
        first = np.zeros_like(ref)
        _ref_stamp(first, pos, _field, (-1, -1, -1), (1, 1, 1), "replace", 0, channels)
        box2 = np.all((pos >= np.float32(lo)) & (pos <= np.float32(hi)), -1)
        allowed = {tuple(x) for x in np.argwhere(nonbg(first) | box2) // 4}
        have = {tuple(b) for b in g.block_coords}
        assert need <= have <= allowed


SPHERE_C = r"""
#include <stdint.h>
#include <math.h>
float CX = 1000.3f, CY = 2000.7f, CZ = 3000.1f, R = 40.0f;
int64_t evals = 0, intervals = 0;
void sphere(int64_t n, const float *xyz, float *out) {
    evals += n;
    for (int64_t p = 0; p < n; p++) {
        float dx = xyz[3*p] - CX, dy = xyz[3*p+1] - CY, dz = xyz[3*p+2] - CZ;
        float r = sqrtf(dx*dx + dy*dy + dz*dz);
        out[p] = r < R ? 1.0f - r / R : 0.0f;
    }
}
void sphere_iv(const float *lo, const float *hi, float *out) {
    intervals++;
    const float c[3] = {CX, CY, CZ};
    double dmin = 0, dmax = 0;
    for (int d = 0; d < 3; d++) {
        double a = lo[d] - c[d], b = hi[d] - c[d];
        double m = a > 0 ? a : (b < 0 ? -b : 0), M = fabs(a) > fabs(b) ? fabs(a) : fabs(b);
        dmin += m * m; dmax += M * M;
    }
    dmin = sqrt(dmin); dmax = sqrt(dmax);
    out[0] = dmax < R ? (float)(1.0 - dmax / R) : 0.0f;
    out[1] = dmin < R ? (float)(1.0 - dmin / R) : 0.0f;
    if (dmin >= R) out[0] = out[1] = 0.0f;   /* exactly zero outside the ball */
}
"""


@pytest.fixture(scope="module")
def sphere_lib():
    return load_library({"sphere.c": SPHERE_C}, name="test_grid_sphere")


def _blocks_touching_ball(c, R, B, slack=0.0):
    """Blocks of size B holding at least one sample centre strictly inside the ball."""
    lo = np.floor(np.asarray(c) - R - 1).astype(int)
    hi = np.ceil(np.asarray(c) + R + 1).astype(int)
    ax = [np.arange(lo[d], hi[d]) for d in range(3)]
    i, j, k = np.meshgrid(*ax, indexing="ij")
    p = np.stack([i, j, k], -1).astype(np.float32) + np.float32(0.5)
    d = p - np.float32(c)
    r = np.sqrt((d * d).sum(-1, dtype=np.float32))
    inside = r < np.float32(R)
    return {tuple(x) for x in np.stack([i[inside], j[inside], k[inside]], 1) // B}


@pytest.mark.parametrize("kind", ["sparse1", "sparse2"])
@pytest.mark.parametrize("whole_box", [False, True])
def test_stamp_cost_is_the_spheres_not_the_grids(sphere_lib, kind, whole_box):
    """A radius-40 sphere into a 4096^3 grid: allocated blocks are exactly the blocks holding a
    sample inside the ball (~1e3), evaluations are within those blocks' voxels (its wall time
    is measured by benchmarks/grid_bench.py, stamp_cost)."""
    B = 8
    g = Grid((4096, 4096, 4096), kind, block=B)
    ctypes.c_int64.in_dll(sphere_lib, "evals").value = 0
    c = (1000.3, 2000.7, 3000.1)
    box = ((0, 0, 0), (4096, 4096, 4096)) if whole_box else (
        tuple(x - 41 for x in c), tuple(x + 41 for x in c))
    g.stamp(ctypes.cast(sphere_lib.sphere, ctypes.c_void_p).value, box, blend="add",
            interval=ctypes.cast(sphere_lib.sphere_iv, ctypes.c_void_p).value)
    need = _blocks_touching_ball(c, 40.0, B)
    have = {tuple(b) for b in g.block_coords}
    assert have == need
    evals = ctypes.c_int64.in_dll(sphere_lib, "evals").value
    assert evals <= len(need) * B ** 3 * 1.3          # shell blocks only; interior ones too
    ball_blocks = 4 / 3 * np.pi * (40 / B) ** 3
    assert 0.8 * ball_blocks < len(have) < 3 * ball_blocks
    assert g.fraction_allocated < 1e-4
    # values: the field at a sample position
    p = g.sample_positions(1000, 2000, 3000)
    r = np.linalg.norm(p - np.array(c, np.float32))
    assert g.get([[1000, 2000, 3000]])[0] == pytest.approx(1 - r / 40, rel=1e-5)
    g.close()


@pytest.mark.parametrize("kind", ["sparse1", "sparse2"])
def test_stamp_python_callbacks_and_ctypes_function(kind):
    c, R = np.array([40.2, 50.1, 30.7]), 9.0
    calls = []

    def f(p):
        calls.append(len(p))
        return (np.linalg.norm(p - c, axis=1) < R).astype(np.float32)

    def iv(lo, hi):
        near = np.clip(c, lo, hi)
        far = np.where(np.abs(lo - c) > np.abs(hi - c), lo, hi)
        if np.linalg.norm(near - c) >= R:
            return 0.0, 0.0
        if np.linalg.norm(far - c) < R:
            return 1.0, 1.0
        return 0.0, 1.0

    g = Grid((128, 128, 128), kind, block=4)
    g.stamp(f, ((0, 0, 0), (128, 128, 128)), blend="max", interval=iv)
    assert max(calls) <= 64                              # one block per batch call
    need = _blocks_touching_ball(c, R, 4)
    assert {tuple(b) for b in g.block_coords} == need
    # interior blocks are constant 1: filled without calling the field
    assert sum(calls) < len(need) * 64
    ref = Grid((128, 128, 128), kind, block=4)
    from vdsl.runtime.grid import batch_fn_type
    cf = batch_fn_type()(lambda n, xyz, out: np.ctypeslib.as_array(out, shape=(n,)).__setitem__(
        slice(None), f(np.ctypeslib.as_array(xyz, shape=(3 * n,)).reshape(n, 3))))
    ref.stamp(cf, ((0, 0, 0), (128, 128, 128)), blend="max")   # no interval: everything evaluated
    ijk = np.argwhere(np.ones((20, 20, 20))) + np.array([30, 40, 20])
    np.testing.assert_array_equal(g.get(ijk), ref.get(ijk))


def test_stamp_replace_with_constant_updates_allocated_blocks():
    g = Grid((64, 64, 64), "sparse2", block=4)
    g.set([[10, 10, 10], [50, 50, 50]], [3.0, 4.0])
    g.stamp(lambda p: np.zeros(len(p)), ((0, 0, 0), (32, 32, 32)), blend="replace",
            interval=lambda lo, hi: (0.0, 0.0))
    assert g.get([[10, 10, 10], [50, 50, 50]]).tolist() == [0.0, 4.0]
    assert g.blocks_allocated == 2


# ---------------------------------------------------------------------------------------------
# frustum grids
def test_frustum_round_trip_and_sampling():
    fr = Frustum(eye=(1, 2, 3), view=(0.2, -0.1, -1), up=(0, 1, 0), fov_deg=60, aspect=16 / 9,
                 near=0.5, far=12.0, res=(64, 36, 48), dtype=np.float64)
    rng = np.random.default_rng(3)
    cells = rng.uniform(0, 1, size=(500, 3)) * [64, 36, 48]
    w = fr.cell_to_world(cells)
    np.testing.assert_allclose(fr.world_to_cell(w), cells, atol=1e-9)
    # eq. 4.4: cell depth is distance from the eye
    d = np.linalg.norm(w - [1, 2, 3], axis=1)
    np.testing.assert_allclose(0.5 + cells[:, 2] / 48 * 11.5, d, atol=1e-9)
    # float build round trip
    f32 = Frustum(eye=(1, 2, 3), view=(0.2, -0.1, -1), up=(0, 1, 0), fov_deg=60, aspect=16 / 9,
                  near=0.5, far=12.0, res=(64, 36, 48))
    np.testing.assert_allclose(f32.world_to_cell(f32.cell_to_world(cells)), cells, atol=2e-3)
    # a frustum grid stamped with a field of world position samples it back at voxel centres
    g = Grid((64, 36, 48), "sparse1", block=4, frustum=fr, dtype=np.float64)
    field = lambda p: p[:, 0] + 2 * p[:, 1] - p[:, 2]          # linear: trilinear-exact? no
    g.stamp(field, ((-100, -100, -100), (100, 100, 100)))
    ijk = rng.integers(0, [64, 36, 48], size=(50, 3))
    centres = fr.cell_to_world(ijk + 0.5)
    np.testing.assert_allclose(g.sample(centres), field(centres), atol=1e-9)
    assert g.sample([[1, 2, 10]])[0] == 0.0                     # behind the camera
