"""The deep shadow map (seed 3.3, eqs. 3.29-3.30) against closed forms and the secondary march:
chord integrals through a uniform box (light outside and inside, all six faces), convergence as
the voxel shrinks, the build's cost, finiteness, and C vs OpenCL stores."""
from __future__ import annotations

import numpy as np
import pytest

from vdsl.model.values import Shadow
from vdsl.runtime import march as M
from vdsl.runtime.abi import SHADOW
from vdsl.runtime.dsm import dsm_block_dims

from . import _march_helpers as H
from ._march_helpers import box_chord, prelude

RHO = 1.5
BOX = M.AABB((-1, -1, -1), (1, 1, 1))
CAM = M.Camera(eye=(0, 0, 4), look_at=(0, 0, 0))
SETTINGS = M.RenderSettings(width=4, height=4, step=0.02, kappa=1.0, threshold=1e-6)
_cache: dict = {}


def scene(density: str, backend: str = "c"):
    key = (density, backend)
    if key not in _cache:
        _cache[key] = M.compile_scene(prelude(density, lights=1), backend=backend)
    return _cache[key]


def build(density, light, settings=SETTINGS, volume=BOX):
    sc = scene(density)
    p, _ = M.make_params(CAM, [volume], [light], settings)
    store, _, sts = sc.build_dsm(p)
    return sc, p, store, sum(st.samples for st in sts)


def chord_integral(pts, light):
    """rho * (length of the segment x -> light inside the box), exactly (float64 slabs)."""
    d = np.asarray(light, float) - pts
    D = np.linalg.norm(d, axis=1)
    n = d / D[:, None]
    return RHO * np.array([box_chord(x, u, BOX.lo, BOX.hi, 0.0, dd) for x, u, dd in zip(pts, n, D)])


PTS = np.random.default_rng(1).uniform(-0.98, 0.98, (3000, 3))


@pytest.mark.parametrize("light", [(3.0, 2.0, 1.5), (-0.4, 5.0, -2.0), (0.13, -0.21, 0.07)],
                         ids=["outside", "far-above", "inside"])
def test_dsm_is_the_chord_integral_and_converges(light):
    errs = []
    for h in (0.2, 0.1, 0.05):
        sc, p, store, _ = build(f"return {RHO}f;", M.Light(light, (1, 1, 1), Shadow("dsm", h)))
        got = H.dsm_lookup(p, store, 0, PTS)
        err = np.abs(got - chord_integral(PTS, light))
        errs.append((err.max(), err.mean()))
    # the ray integrals are exact for a uniform box (events at its faces), so all of the error
    # is interpolation: O(h^2) on average, O(h) at the kinks where the exit face changes
    assert errs[-1][0] < 1.6 * RHO * 0.05, errs
    assert errs[-1][1] < 0.06 * RHO * 0.05, errs
    assert all(b[1] < 0.4 * a[1] for a, b in zip(errs, errs[1:])), errs
    assert all(b[0] < a[0] for a, b in zip(errs, errs[1:])), errs


@pytest.mark.parametrize("distance", [1e3, 1e5])
def test_far_light_is_as_accurate_as_a_near_one(distance):
    """Rays start a step before the boxes (a local frame) and are set up in double: at 1e5 a
    float ray parameter would have an ulp of 0.008, a third of the voxel."""
    dens = "float r2 = x*x + y*y + z*z; return r2 < 1.0f ? 2.0f * (1.0f - r2) * (1.2f + sinf(4.0f * x)) : 0.0f;"
    pts = PTS[np.sum(PTS ** 2, axis=1) < 0.95]
    u = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
    errs = {}
    for D in (10.0, distance):
        sc, p, store, _ = build(dens, M.Light(tuple(D * u), (1, 1, 1), Shadow("dsm", 0.025)))
        march = H.shadow_integral(prelude(dens, lights=1), p, 0, pts)
        errs[D] = np.abs(H.dsm_lookup(p, store, 0, pts) - march).max()
    assert errs[distance] < 1.5 * errs[10.0] and errs[distance] < 0.01, errs


def test_light_inside_uses_all_six_faces_and_its_vertex_is_zero():
    light = (0.0, 0.0, 0.0)                       # exactly on a vertex of the h = 0.1 grid
    sc, p, store, _ = build(f"return {RHO}f;", M.Light(light, (1, 1, 1), Shadow("dsm", 0.1)))
    assert sorted(f.id for f in M.dsm_faces(p, 0)) == [0, 1, 2, 3, 4, 5]
    # every vertex is written by exactly one face: on the grid DSM = rho |x - L| everywhere
    g = np.arange(-1.0, 1.0001, 0.1)
    verts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    got = H.dsm_lookup(p, store, 0, verts)
    ref = RHO * np.linalg.norm(verts - light, axis=1)
    # bilinear in (u, v) of rho A sqrt(1 + u^2 + v^2) with A du <= h: O(h^2)
    assert np.abs(got - ref).max() < 0.3 * RHO * 0.1 ** 2
    at = np.argmin(ref)
    assert got[at] < 1e-6                          # the vertex at the light (to rounding)
    assert np.all(np.delete(got, at) > 0.0)        # no vertex left unwritten


def test_vertices_on_diagonals_outside_light_are_written():
    """Light on the box's diagonal: many vertices tie |d_a| = |d_b| (= |d_c|); each goes to one
    face, none is left 0."""
    light = (3.0, 3.0, 3.0)
    sc, p, store, _ = build(f"return {RHO}f;", M.Light(light, (1, 1, 1), Shadow("dsm", 0.1)))
    g = np.arange(-0.9, 0.9001, 0.1)                   # vertices off the faces x, y, z = 1
    verts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    got = H.dsm_lookup(p, store, 0, verts)
    ref = chord_integral(verts, light)
    assert np.all(got > 0.0)
    assert np.abs(got - ref).max() < 1.6 * RHO * 0.1


def test_dsm_converges_to_the_secondary_march():
    dens = "float r2 = x*x + y*y + z*z; return r2 < 1.0f ? 2.0f * (1.0f - r2) * (1.2f + sinf(4.0f * x)) : 0.0f;"
    light = (2.5, 1.5, -1.0)
    pts = PTS[np.sum(PTS ** 2, axis=1) < 0.95]
    errs = []
    for h in (0.2, 0.1, 0.05, 0.025):
        sc, p, store, _ = build(dens, M.Light(light, (1, 1, 1), Shadow("dsm", h)))
        march = H.shadow_integral(prelude(dens, lights=1), p, 0, pts)
        errs.append(np.abs(H.dsm_lookup(p, store, 0, pts) - march).max())
    assert all(b < 0.6 * a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 0.01 * march.max(), (errs, march.max())


def test_build_cost_grows_with_texels_not_vertices():
    """Halving the voxel multiplies the vertices by 8; a per-vertex secondary march would
    multiply the density samples by >= 8 too. The face rays: ~4 (texels) at a fixed step."""
    light = M.Light((3.0, 2.0, 1.5), (1, 1, 1), Shadow("dsm"))
    s = [build(f"return {RHO}f;", M.Light(light.position, (1, 1, 1), Shadow("dsm", h)))[3]
         for h in (0.1, 0.05)]
    assert 2.5 < s[1] / s[0] < 5.5, s


def test_store_is_finite_for_extreme_densities():
    # 1e30 (the marcher's clamp) with kappa = 0: no early stop, integrals of ~1e30 * length
    dens = "return x > 0.0f ? 1e30f : (y > 0.3f ? NAN : 1.0f);"
    s = M.RenderSettings(width=4, height=4, step=0.05, kappa=0.0)
    sc, p, store, _ = build(dens, M.Light((3.0, 0.5, 0.2), (1, 1, 1), Shadow("dsm", 0.2)), settings=s)
    data = store[p.dsm_data[0]:]
    assert np.all(np.isfinite(data)) and data.max() > 1e29


def test_c_and_opencl_build_the_same_store():
    dens = "float r2 = x*x + y*y + z*z; return r2 < 1.0f ? 3.0f * (1.0f - r2) : 0.0f;"
    light = M.Light((0.3, 1.7, -0.4), (10, 10, 10), Shadow("dsm", 0.1))   # light inside the box
    vol = M.AABB((-1.2, -1, -1), (1, 2, 1))
    c = M.compile_scene(prelude(dens, lights=1), backend="c")
    cl = M.compile_scene(prelude(dens, lights=1), backend="opencl")
    c.keep_dsm = cl.keep_dsm = True
    s = M.RenderSettings(width=12, height=10, step=0.02, kappa=2.0)
    a = c.render(CAM, [vol], [light], s)
    b = cl.render(CAM, [vol], [light], s)
    sa, sb = c.last_dsm, cl.last_dsm
    assert sa.shape == sb.shape and a.stats.dsm_bytes == b.stats.dsm_bytes == sa.nbytes
    p, _ = M.make_params(CAM, [vol], [light], s)
    M.dsm_store(p)
    i0 = int(p.dsm_data[0])
    assert np.array_equal(sa[:i0].view(np.int32), sb[:i0].view(np.int32))   # same index
    assert sa[i0:].max() > 1.0
    # float rounding only: face ownership (a discrete choice on diagonals) is computed without
    # fma contraction on both, so every vertex comes from the same rays
    assert np.abs(sa[i0:] - sb[i0:]).max() < 1e-5 * sa[i0:].max()
    assert np.abs(a.rgba - b.rgba).max() < 2e-4
    assert a.rgba[..., :3].max() > 0.05


def test_unallocated_blocks_read_zero_and_are_not_written():
    light = M.Light((3.0, 2.0, 1.5), (1, 1, 1), Shadow("dsm", 0.05))
    sc = scene(f"return {RHO}f;")
    p, _ = M.make_params(CAM, [BOX], [light], SETTINGS)
    nb = dsm_block_dims(p, 0)
    mask = np.zeros(nb, bool)
    mask[: nb[0] // 2] = True                     # the x < 0 half of the blocks only
    store, nblocks, _ = sc.build_dsm(p, None, {0: mask})
    assert nblocks == mask.sum() and store.nbytes == 4 * (mask.size + nblocks * 512)
    got = H.dsm_lookup(p, store, 0, PTS)
    ref = chord_integral(PTS, light.position)
    edge = -1 + 0.05 * (nb[0] // 2 * 8)           # x of the first vertex of block 3 (0.2)
    left = PTS[:, 0] < edge - 0.05 - 1e-4         # cells whose 8 vertices are allocated
    right = PTS[:, 0] > edge + 1e-4               # cells wholly in unallocated blocks
    assert np.abs(got[left] - ref[left]).max() < 0.1
    assert np.all(got[right] == 0.0)


def test_opencl_dsm_store_does_not_depend_on_the_launch_shape():
    """The OpenCL DSM kernels run at one work-group shape, their global sizes padded to it
    (PoCL builds a kernel per distinct shape): every launch of a build uses that shape, and the
    padding items change nothing: the store is bit for bit that of exact launches (1 x 1 groups)
    and of a shape that pads both axes. Light inside the box: six faces of different lattices."""
    dens = "float r2 = x*x + y*y + z*z; return r2 < 1.0f ? 3.0f * (1.0f - r2) : 0.0f;"
    light = M.Light((0.3, 1.7, -0.4), (10, 10, 10), Shadow("dsm", 0.1))
    vol = M.AABB((-1.2, -1, -1), (1, 2, 1))
    s = M.RenderSettings(width=6, height=5, step=0.02, kappa=2.0)
    cl = M.compile_scene(prelude(dens, lights=1), backend="opencl")
    assert cl.dsm_lights_compiled == 0               # shadow methods from the parameters
    cl.keep_dsm = True
    launches = []

    def record(kernel):
        def launch(queue, gsize, lsize, *args):
            launches.append((tuple(gsize), None if lsize is None else tuple(lsize)))
            return kernel(queue, gsize, lsize, *args)
        return launch

    cl._advance_k, cl._resample_k = record(cl._advance_k), record(cl._resample_k)
    cl.render(CAM, [vol], [light], s)
    ref = cl.last_dsm.copy()
    p, _ = M.make_params(CAM, [vol], [light], s)
    faces = M.dsm_faces(p, 0)
    assert len({(f.nu, f.nv) for f in faces}) == 6                 # six lattice shapes
    assert len(launches) == 2 * sum(f.nplanes for f in faces)
    assert {ls for _, ls in launches} == {tuple(cl.DSM_LOCAL)}
    assert all(g % m == 0 for gs, _ in launches for g, m in zip(gs, cl.DSM_LOCAL))
    assert ref[int(p.dsm_data[0]):].max() > 1.0
    for local in ((1, 1), (7, 3)):
        cl.DSM_LOCAL = local
        cl.render(CAM, [vol], [light], s)
        assert np.array_equal(cl.last_dsm.view(np.int32), ref.view(np.int32)), local


def test_opencl_scene_knows_its_compiled_dsm_lights():
    """A prelude that fixes the shadow methods (VDSL_LIGHT_SHADOW, as vdsl/scene/prelude.py
    does) tells the OpenCL scene how many DSM lights it has, so it builds the DSM kernels while
    it compiles (with the methods left to the parameters it cannot know: 0, checked above).
    Light 1 of 3 is the DSM one, the others march."""
    methods = f"(i) == 1 ? {SHADOW['dsm']} : {SHADOW['march']}"
    cl = M.compile_scene(prelude("return 1.0f;", lights=3, shadow=methods), backend="opencl")
    assert cl.dsm_lights_compiled == 1
