"""Empty-space skipping (vdsl/scene/skipping.py, runtime_c/skip.h, march.c vdsl_snap_segment).

The truth here is brute force: a cell the grid calls empty must hold no point where the NumPy
reference (float64) or the compiled float32 field gives density > 0 or NaN; images with
skipping must equal those without bit for bit (the skipped segments are widened to the march
lattice, so every piece integrated is a piece of the hook-free march and every piece left out
had density 0); the generated hook must keep march.h's contract on every ray.
"""
import ctypes

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vdsl
from vdsl.core.resources import runtime_dir
from vdsl.ir.evaluate import evaluate
from vdsl.scene import skipping as S
from vdsl.scene.frame import frame_volumes
from vdsl.scene.prelude import prelude_and_data
from vdsl.toolchain.cbuild import load_library

BOX = ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))

# density terms: each is zero over part of the box, non-zero elsewhere, and some are
# NaN-capable (sqrt/log of a possibly negative argument) or rounding-sensitive (a zero of the
# real function that float32 evaluation may miss)
TERMS = [
    "ramp(sphere(radius = {r}, center = ({a}, {b}, 0)), 0, 0.1)",
    "ramp(sphere(radius = {r}) + 0.3 * nz(x * {f}), 0, 0.05)",
    "max(0, {r} - abs(x.x - {a}) - abs(x.y * {f}))",
    "ramp(plane(normal = (0, 0, 1), point = (0, 0, {a})), 0, {r})",
    "max(0, sqrt(x.x - {a}) - {f})",
    "max(0, log(x.y + {b}) + {r})",
    "max(0, sin({f} * x.x) * x.z - {r})",
    "max(0, (x.x + 1000) - 1000 - x.x + {a} * 1e-9)",
    # default.vol's shape: noise octaves read at the closest point of a ball
    "ramp(sphere(radius = {r}) + 0.45 * abs(fz(cpt(sphere(radius = {r})) * {f}))^0.7, 0, 0.05)",
    "ramp(0.2 * fz(x * {f}) - {r} + 0.5, 0, 0.05)",
]

FRACTAL = "fractal(perlin(seed = 9), octaves = 4, roughness = 0.5, frequency = 2.0, fjump = 2.2)"


def _program(expr: str):
    return vdsl.loads(f"scalar nz = perlin(seed = 3)\nscalar fz = {FRACTAL}\nscalar d = {expr}\n")


def _brute_points(g: S.SkipGrid, cells, rng, per_cell=40):
    """Random points in each padded cell plus its corners and centre."""
    lo, hi = g.cell_boxes()
    out = []
    for c in cells:
        l, h = lo[c], hi[c]
        pts = [l + (h - l) * rng.random((per_cell, 3)), (l + h) / 2]
        for corner in np.ndindex(2, 2, 2):
            pts.append(np.where(np.array(corner, bool), h, l))
        out.append(np.vstack([np.atleast_2d(p) for p in pts]))
    return np.vstack(out).astype(np.float32)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(range(len(TERMS))),
                          st.floats(0.1, 0.9), st.floats(-0.6, 0.6), st.floats(-0.6, 0.6),
                          st.floats(0.5, 6.0)), min_size=1, max_size=3),
       st.sampled_from([4, 7]), st.sampled_from([0, 1]))
def test_empty_cells_hold_no_density(terms, cells, refine):
    expr = " + ".join(TERMS[i].format(r=round(r, 3), a=round(a, 3), b=round(b, 3), f=round(f, 3))
                      for i, r, a, b, f in terms)
    prog = _program(expr)
    root = prog.ir("d").value[0]
    g = S.build_grid(root, *BOX, cells=cells, refine=refine)
    if g is None:                              # no cell empty
        return
    empty = np.flatnonzero(~g.occupied.ravel())
    pts = _brute_points(g, empty, np.random.default_rng(len(expr)))
    ref, = evaluate([root], pts.astype(np.float64))
    f32 = prog.field("d", backend="c", precision="float32")(pts)
    for name, v in (("numpy", ref), ("float32 C", f32)):
        v = np.asarray(v, np.float64).ravel()
        bad = np.isnan(v) | (v > 0)
        assert not bad.any(), (f"{name}: density {v[bad][:3]} at {pts[bad][:3]} in a cell marked "
                               f"empty; field {expr}")


def test_nan_capable_cells_are_not_empty():
    # sqrt(x) - 10 <= 0 wherever it is defined, but NaN for x < 0: only x > 0 may be skipped
    root = _program("sqrt(x.x) - 10").ir("d").value[0]
    g = S.build_grid(root, *BOX, cells=8)
    occ = g.occupied                           # [k, j, i]
    assert occ[:, :, :4].all() and not occ[:, :, 5:].any()


def test_cancellation_is_not_taken_for_zero():
    # (x + 1000) - 1000 - x is 0 in real arithmetic and up to ulp(1000)/2 = 3e-5 either way in
    # float32: no cell may be called empty
    prog = _program("(x.x + 1000) - 1000 - x.x")
    root = prog.ir("d").value[0]
    g = S.build_grid(root, *BOX, cells=4)
    pts = np.random.default_rng(1).uniform(-1, 1, (20000, 3)).astype(np.float32)
    v = prog.field("d", backend="c", precision="float32")(pts).ravel()
    assert (v > 0).any()                       # the float32 field really is positive somewhere
    assert g is None                           # no empty cell: no grid


# ------------------------------------------------------------------------------------------
# the Perlin enclosure (centred form in the lattice cell, gradient-agnostic table bound)
# ------------------------------------------------------------------------------------------
_NOISE = vdsl.loads("scalar nz = perlin(seed = 3)\n")
_NOISE_ROOT = _NOISE.ir("nz").value[0]
_NOISE_F32 = None


def _noise_f32(pts):
    global _NOISE_F32
    if _NOISE_F32 is None:
        _NOISE_F32 = _NOISE.field("nz", backend="c", precision="float32")
    return np.asarray(_NOISE_F32(pts), np.float64).ravel()


def _interval(ql, qh):
    """The float32 bound of the noise node over q boxes, as the grid build uses it."""
    q, seed = S._perlin_args(_NOISE_ROOT)
    m = ql.shape[0]
    args = [((ql[:, j], qh[:, j]), np.zeros(m, bool)) for j in range(3)]
    return S._perlin_interval(_NOISE_ROOT, q, seed, args, _NOISE_ROOT.attr)[0]


def _violations(lo, hi, ql, qh, rng, per_box=30):
    """Samples (float32 points of each box, corners included) whose float64 or compiled float32
    noise lies outside [lo, hi]."""
    t = np.concatenate([rng.random((per_box, 3)), np.array(list(np.ndindex(2, 2, 2)), float)])
    pts = (ql[:, None] + (qh - ql)[:, None] * t[None]).astype(np.float32)
    pts = np.clip(pts, ql[:, None], qh[:, None]).astype(np.float32)   # rounding stays inside
    inside = np.all((pts >= ql[:, None]) & (pts <= qh[:, None]), axis=2)
    flat = pts.reshape(-1, 3)
    ref, = evaluate([_NOISE_ROOT], flat.astype(np.float64))
    f32 = _noise_f32(flat)
    bad = 0
    for v in (ref.reshape(pts.shape[:2]), f32.reshape(pts.shape[:2])):
        bad += int(np.sum(inside & ((v < lo[:, None]) | (v > hi[:, None]) | np.isnan(v))))
    return bad


@settings(max_examples=25, deadline=None)
@given(st.floats(-40, 40), st.floats(-40, 40), st.floats(-40, 40), st.floats(1e-4, 3.0),
       st.integers(0, 2 ** 31))
def test_perlin_enclosure_holds_the_noise(x, y, z, w, seed):
    rng = np.random.default_rng(seed)
    ql = np.array([x, y, z]) + rng.uniform(-0.5, 0.5, (64, 3))
    qh = ql + w * rng.random((64, 3))
    lo, hi = _interval(ql, qh)
    assert _violations(lo, hi, ql, qh, rng) == 0
    assert np.all(hi <= np.sqrt(6)) and np.all(lo >= -np.sqrt(6))


def test_perlin_enclosure_is_tight_where_it_matters():
    # the whole-range bound is M's maximum (about 1.14), not the assumed sqrt(6); small boxes
    # inside one lattice cell get widths near the noise's own variation there
    rng = np.random.default_rng(3)
    big = rng.uniform(-20, 20, (500, 3))
    lo, hi = _interval(big, big + 3.0)
    assert np.all(hi < 1.2) and np.all(lo > -1.2)
    ql = rng.uniform(-20, 20, (500, 3))
    lo, hi = _interval(ql, ql + 0.02)
    assert np.median(hi - lo) < 0.15


def test_broken_enclosures_are_caught():
    """The checks above have teeth: an enclosure without the gradient term (the centre value
    only), or without the float32 error margin, lets samples out."""
    rng = np.random.default_rng(5)
    ql = rng.uniform(-10, 10, (200, 3))
    qh = ql + 0.05
    orig = S._dfade_iv, S._perlin_poly_err
    try:
        # no gradient term: fade' = 0 and corner gradients' share dropped -> the centre value
        S._dfade_iv = lambda lo, hi: (np.zeros_like(lo), np.zeros_like(lo))
        lo, hi = _interval(ql, qh)
        assert _violations(lo, hi, ql, qh, rng) > 0
    finally:
        S._dfade_iv = orig[0]
    # point boxes at float32 points: without the float32 margin the bound is the float64 value,
    # which the compiled float32 noise misses by rounding
    pts = rng.uniform(-10, 10, (400, 3)).astype(np.float32).astype(np.float64)
    try:
        S._perlin_poly_err = lambda seed: 0.0
        lo, hi = _interval(pts, pts)
        f32 = _noise_f32(pts.astype(np.float32))
        assert np.sum((f32 < lo) | (f32 > hi)) > 0
    finally:
        S._perlin_poly_err = orig[1]
    lo, hi = _interval(pts, pts)
    f32 = _noise_f32(pts.astype(np.float32))
    assert not np.any((f32 < lo) | (f32 > hi))


def test_default_scene_bound_is_tight():
    # examples/default.vol's shape: the proof now reaches most of the truly empty shell (the
    # natural bound alone proved only the corners beyond r = 1.84)
    prog = _program("4 * ramp(sphere(radius = 1.0) + 0.45 * abs(fz(cpt(sphere(radius = 1.0))))^0.7, 0, 0.05)")
    root = prog.ir("d").value[0]
    box = ((-1.55,) * 3, (1.55,) * 3)
    new = S.build_grid(root, *box, cells=16, refine=0)
    old = S.build_grid(root, *box, cells=16, refine=0, centred=False)
    assert new.empty_fraction > 2 * old.empty_fraction
    assert not np.any(new.occupied & ~old.occupied)      # every old empty cell stays empty


# ------------------------------------------------------------------------------------------
# images: skipping on == off, bit for bit; C == OpenCL
# ------------------------------------------------------------------------------------------
SCENE = """
sdf ball = sphere(radius = 0.5, center = (-0.3, 0.1, 0))
scalar pn = perlin(seed = 5)
scalar n = pn(x * 3)
volume a {{ density = 3 * ramp(ball + 0.1 * n, 0, 0.05); color = rgb(1, 0.8, 0.6)
           bounds = aabb((-1.2, -0.8, -0.8), (0.6, 0.8, 0.8)) }}
volume b {{ density = 2 * ramp(sphere(radius = 0.25, center = (0.6, -0.3, 0.2)), 0, 0.1)
           color = rgb(0.5, 0.7, 1); emission = rgb(0.2, 0.1, 0)
           bounds = aabb((0.0, -1.0, -0.6), (1.2, 0.4, 0.8)) }}
light key {{ position = (2, 3, 4); color = rgb(1, 1, 1) * 8; shadow = {shadow} }}
camera c {{ eye = (0.2, 0.3, 3.2); look_at = (0, 0, 0); fov = 45 deg }}
render {{ width = 40; height = 30; step = 0.02; kappa = 4; phase = hg(0.3);
         transmittance = {tr}; jitter = {jitter} }}
"""


def _render(text, backend, on):
    prog = S.with_skipping(vdsl.loads(text), on, 16)
    return vdsl.render(prog, backend=backend)


@pytest.mark.parametrize("tr, jitter, shadow", [("constant", "false", "march"),
                                                ("linear", "false", "dsm(voxel = 0.08)"),
                                                ("sampled(4)", "true", "march")])
def test_skipping_leaves_the_image_bit_identical(tr, jitter, shadow):
    text = SCENE.format(tr=tr, jitter=jitter, shadow=shadow)
    off, on = _render(text, "c", False), _render(text, "c", True)
    assert np.array_equal(on.rgba, off.rgba)
    assert on.stats.samples < 0.9 * off.stats.samples       # it did skip
    assert on.stats.nan_count == off.stats.nan_count == 0


def test_skipping_c_equals_opencl():
    pytest.importorskip("pyopencl")
    text = SCENE.format(tr="linear", jitter="false", shadow="dsm(voxel = 0.08)")
    c, cl_on = _render(text, "c", True), _render(text, "opencl", True)
    cl_off = _render(text, "opencl", False)
    assert np.array_equal(cl_on.rgba, cl_off.rgba)
    assert np.abs(c.rgba - cl_on.rgba).max() < 2e-4    # tests/runtime/test_march.py's C-vs-CL


def test_skipping_llvm_equals_off():
    text = SCENE.format(tr="constant", jitter="false", shadow="march")
    assert np.array_equal(_render(text, "llvm", True).rgba, _render(text, "llvm", False).rgba)


# ------------------------------------------------------------------------------------------
# the hook's contract, ray by ray, through a test entry compiled with the scene
# ------------------------------------------------------------------------------------------
_ENTRY = """
int32_t vdsl_test_next_interval(const float *scene, int32_t v, const float *o, const float *d,
                                float box0, float box1, float t, float *ab) {
    vdsl_real oo[3] = {o[0], o[1], o[2]}, dd[3] = {d[0], d[1], d[2]}, a = 0, b = 0;
    int r = vdsl_scene_next_interval((VDSL_SCENE_DATA_T)scene, v, oo, dd, box0, box1, t, &a, &b);
    ab[0] = a; ab[1] = b;
    return r;
}
"""


def _slab(o, d, lo, hi):
    with np.errstate(divide="ignore", invalid="ignore"):
        ta, tb = (lo - o) / d, (hi - o) / d
    return np.max(np.minimum(ta, tb)), np.min(np.maximum(ta, tb))


def test_hook_contract_and_gaps_are_empty():
    text = SCENE.format(tr="constant", jitter="false", shadow="march")
    prog = vdsl.loads(text)
    src, _, data = prelude_and_data(prog, "c")
    assert "VDSL_HAS_INTERVAL_HOOK 1" in src
    lib = load_library({"skip_hook.c": src + '\n#include "march.c"\n' + _ENTRY},
                       name="vdsl_skip_hook", include_dirs=[runtime_dir()])
    fn = lib.vdsl_test_next_interval
    fp = ctypes.POINTER(ctypes.c_float)
    fn.argtypes = [fp, ctypes.c_int32, fp, fp, ctypes.c_float, ctypes.c_float, ctypes.c_float, fp]
    fn.restype = ctypes.c_int32
    vols, origin = frame_volumes(prog)
    boxes = S.frame_boxes(prog, origin)
    F3 = ctypes.c_float * 3
    ab = (ctypes.c_float * 2)()
    buf = np.ascontiguousarray(data, np.float32)
    rng = np.random.default_rng(7)
    skipped = 0.0
    for v, ((lo, hi), (dens, _, _)) in enumerate(zip(boxes, vols)):
        lo, hi = lo.astype(np.float64), hi.astype(np.float64)
        for _ in range(150):
            o = rng.uniform(-2.5, 2.5, 3)
            target = rng.uniform(lo, hi)
            d = target - o
            if rng.random() < 0.2:
                d[rng.integers(3)] = 0.0          # axis-parallel components
            d = (d / np.linalg.norm(d)).astype(np.float32)
            o = o.astype(np.float32)
            box0, box1 = _slab(o.astype(np.float64), d.astype(np.float64), lo, hi)
            if not box0 < box1:
                continue
            box0, box1 = np.float32(max(box0, 0.0)), np.float32(box1)
            t, gaps = box0, []
            for _ in range(1000):
                r = fn(buf.ctypes.data_as(fp), v, F3(*o), F3(*d), box0, box1, t, ab)
                if not r:
                    gaps.append((t, box1))
                    break
                a, b = np.float32(ab[0]), np.float32(ab[1])
                assert b > t and box0 <= a <= b <= box1, (v, o, d, box0, box1, t, a, b)
                gaps.append((t, a))
                t = b
            else:
                pytest.fail("the hook did not reach the end of the box in 1000 calls")
            # brute force: the skipped gaps hold no density (float32 ray points, as the march)
            for g0, g1 in gaps:
                if g1 > g0:
                    skipped += float(g1 - g0)
                    ts = np.linspace(g0, g1, 64, dtype=np.float32)
                    pts = o[None, :] + ts[:, None] * d[None, :]
                    rho, = evaluate([dens.s], pts.astype(np.float64))
                    assert not np.any(rho > 0), (v, g0, g1)
    assert skipped > 1.0          # the hook did skip something on these rays
