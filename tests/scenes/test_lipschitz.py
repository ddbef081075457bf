"""Lipschitz skipping (vdsl/scene/lipschitz.py, runtime_c/skip.h vdsl_lip_next, march.c).

Truth: closed forms (a sphere's distance is 1-Lipschitz and its ramp is zero exactly beyond the
radius; a scaled sphere, a union, a rotated torus stay 1-Lipschitz; x*x on [-c, c] is
2c-Lipschitz), brute force (no point of a proved ball has a NumPy float64 or compiled float32
density > 0 or NaN, and the check finds the points a too small L lets in) and the hook-free
march (images with the skip equal those without, bit for bit, with fewer samples).
"""
import ctypes

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vdsl
from vdsl.backends import compile_fields
from vdsl.codegen.emit import FieldIR
from vdsl.core.resources import runtime_dir
from vdsl.ir.evaluate import evaluate
from vdsl.ir.node import topo_order
from vdsl.ir.primitives import PRIMITIVES
from vdsl.scene import lipschitz as LP
from vdsl.scene import skipping as S
from vdsl.scene.frame import frame_volumes
from vdsl.scene.prelude import prelude_and_data
from vdsl.toolchain.cbuild import load_library

BOX = (np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0]))


def _root(text, name="d"):
    return vdsl.loads("scalar nz = perlin(seed = 3)\n" + text).ir(name).value[0]


def _node(root, pred):
    hits = [n for n in topo_order([root]) if pred(n)]
    assert hits, "pattern not in the IR"
    return hits[-1]


def _threshold(root, node, sign):
    plo, phi = LP._padded(*BOX)
    plan = S._plan(root)
    base = S._tight_pass(plan, plo[None], phi[None])
    iv = {id(node): (float(base[id(node)][0][0][0]), float(base[id(node)][0][1][0]))}
    return LP.thresholds(plan, [(node, sign)], plo, phi, iv)[0]


def test_every_primitive_has_an_entry():
    assert set(LP.LIPSCHITZ) == set(PRIMITIVES)
    assert set(LP.FORWARD_ERROR) == set(PRIMITIVES)


def test_sphere_ramp_closed_form():
    # ramp(r - |x|, 0, 0.1): |x| is 1-Lipschitz and the density is 0 exactly where |x| >= r
    root = _root("scalar d = ramp(sphere(radius = 0.7), 0, 0.1)")
    norm = _node(root, lambda n: n.op == "sqrt")
    nb = LP.node_bounds(root, *LP._padded(*BOX))
    L, A, E = nb[id(norm)]
    assert abs(L - 1.0) < 1e-8 and A is None
    assert 0 < E < 1e-5                                   # a few float32 ulps of |x| <= 1.8
    t = _threshold(root, norm, 1.0)
    assert abs(t - 0.7) < 1e-6                            # exact up to 0.7's float32 rounding
    assert _threshold(root, norm, -1.0) is None           # the inside is not zero
    # the distance r - |x| itself: zero where it is <= 0
    d = norm_user = _node(root, lambda n: n.op == "sub" and n.args[1] is norm)
    assert abs(nb[id(norm_user)][0] - 1.0) < 1e-8
    assert abs(_threshold(root, d, -1.0)) < 1e-6


def test_scaled_union_and_rotated_torus_stay_one_lipschitz():
    text = ("sdf a = scale(sphere(radius = 0.3), 2.5)\n"
            "sdf b = sphere(radius = 0.2, center = (0.5, 0, 0))\n"
            "scalar u = union(a, b)\n"
            # a torus's distance, rotated: the norm of (|x_xz| - R, y) has gradients in
            # orthogonal subspaces, so it is max(1, 1)-Lipschitz, not sqrt(2)
            "scalar q = sqrt(x.x * x.x + x.z * x.z) - 0.5\n"
            "scalar tor = sqrt(q * q + x.y * x.y) - 0.2\n"
            "scalar t = rotate(tor, axis = (1, 1, 0), angle = 30 deg)\n"
            "scalar rs = rotate(sphere(radius = 0.3, center = (0.4, 0, 0)), axis = (1, 2, 0), angle = 50 deg)\n"
            "scalar d = ramp(u, 0, 0.05)\n")
    prog = vdsl.loads(text)
    plo, phi = LP._padded(*BOX)
    for name in ("a", "u", "t", "rs"):
        root = prog.ir(name).value[0]
        L = LP.node_bounds(root, plo, phi)[id(root)][0]
        assert abs(L - 1.0) < 1e-8, (name, L)
    d = prog.ir("d").value[0]
    u = prog.ir("u").value[0]
    assert abs(_threshold(d, u, -1.0)) < 1e-6            # ramp(u, 0, w) = 0 where u <= 0


def test_square_and_unknowns():
    root = _root("scalar d = x.x * x.x + nz(x)")
    nb = LP.node_bounds(root, *BOX)
    sq = _node(root, lambda n: n.op == "mul" and n.args[0] is n.args[1] and n.args[0].op == "var")
    assert abs(nb[id(sq)][0] - 2.0) < 1e-8               # |d x^2/dx| <= 2 max |x|
    assert nb[id(root)][0] == np.inf                       # noise: no rule (floor, hashgrad)


def test_noise_displaced_sdf_gets_a_sound_threshold():
    # ramp(r - |x| + a noise, 0, w): the sum has no constant; |x| keeps L = 1 with the noise's
    # bound moved into the threshold: t >= r + a max|noise| (the noise's largest sample)
    root = _root("scalar d = ramp(sphere(radius = 0.5) + 0.2 * nz(x * 3), 0, 0.05)")
    nb = LP.node_bounds(root, *LP._padded(*BOX))
    assert nb[id(root)][0] == np.inf
    norm = _node(root, lambda n: n.op == "sqrt")
    t = _threshold(root, norm, 1.0)
    pts = np.random.default_rng(0).uniform(-1, 1, (20000, 3))
    nz = evaluate([_root("scalar d = nz(x * 3)")], pts)[0]
    assert t >= 0.5 + 0.2 * nz.max()
    assert t <= 0.5 + 0.2 * 1.2                            # and not the noise's assumed range


def test_default_scene_has_no_lipschitz_skip():
    prog = vdsl.loads(open("examples/default.vol").read(), name="examples/default.vol")
    src, _, _ = prelude_and_data(prog, "c")
    assert "VDSL_HAS_LIPSCHITZ" not in src
    assert "VDSL_HAS_INTERVAL_HOOK 1" in src                # the grid stays


# ------------------------------------------------------------------------------------------
# property: no proved ball holds a point with density > 0 (NumPy float64, compiled float32)
# ------------------------------------------------------------------------------------------
TERMS = [
    "ramp(sphere(radius = {r}, center = ({a}, {b}, 0)), 0, {w})",
    "{k} * ramp(union(sphere(radius = {r}), sphere(radius = {w}, center = ({a}, {b}, 0.2))), 0, 0.05)",
    "ramp(sphere(radius = {r}) + 0.15 * nz(x * 3), 0, {w})",
    "ramp(cutout(sphere(radius = {r}), sphere(radius = {w}, center = ({a}, 0, 0))), 0, 0.03)",
    # smoothstep's cubic of a ramp of a distance (not written as an sdf: a norm with a constant)
    "(3 - 2 * ramp({D}, 0, {w})) * ramp({D}, 0, {w}) * ramp({D}, 0, {w}) * {k}",
    "max(0, {r} - abs(x.x - {a}) - abs(x.y))",
    "ramp(rotate(cutout(sphere(radius = {r}), sphere(radius = {w}, center = (0, {b}, 0.1))), axis = (1, 0, 0), angle = {ang} deg), 0, 0.04)",
]


def _balls(sk, s32, pts, rng, per=24):
    """Random float32 points in the proved balls around pts, with the hook's allowances."""
    r = sk.gap(s32) * (1 - 2.0 ** -16) - LP.PERR * (1 + sk.cmax) * 2
    keep = r > 0
    c, r = pts[keep], r[keep]
    u = rng.normal(size=(c.shape[0], per, 3))
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    rad = r[:, None] * rng.random((c.shape[0], per)) ** (1 / 3)
    q = c[:, None] + u * rad[..., None]
    q = np.concatenate([q, (c + u[:, 0] * r[:, None])[:, None]], axis=1)     # the sphere itself
    q = q.reshape(-1, 3)
    inside = np.all((q >= LP._padded(*BOX)[0]) & (q <= LP._padded(*BOX)[1]), axis=1)
    return q[inside].astype(np.float32), int(keep.sum())


def _violations(root, sk, rng, scale_l=1.0):
    exe = compile_fields([FieldIR("d", "scalar", (root,), None),
                          FieldIR("s", "scalar", (sk.node,), None)], "c", "float32")
    pts = rng.uniform(-1, 1, (400, 3)).astype(np.float32)
    s32 = np.asarray(exe.run("vdsl_s", pts), np.float64).ravel()
    sk = LP.LipschitzSkip(sk.node, sk.sign, sk.t, sk.L * scale_l, sk.E, sk.cmax, sk.step)
    q, nballs = _balls(sk, s32, pts.astype(np.float64), rng)
    ref, = evaluate([root], q.astype(np.float64))
    f32 = np.asarray(exe.run("vdsl_d", q), np.float64).ravel()
    bad = (ref > 0) | np.isnan(ref) | (f32 > 0) | np.isnan(f32)
    return int(bad.sum()), nballs


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(range(len(TERMS))), st.floats(0.15, 0.6), st.floats(-0.4, 0.4),
       st.floats(-0.4, 0.4), st.floats(0.05, 0.3), st.floats(0.5, 4.0), st.integers(0, 2 ** 31))
def test_no_proved_ball_holds_density(i, r, a, b, w, k, seed):
    D = f"{round(r, 3)} - sqrt((x.x - {round(a, 3)}) * (x.x - {round(a, 3)}) + x.y * x.y + x.z * x.z + 0.01)"
    expr = TERMS[i].format(r=round(r, 3), a=round(a, 3), b=round(b, 3), w=round(w, 3), k=round(k, 3), D=D,
                           ang=round(40 * k, 1))
    root = _root(f"scalar d = {expr}")
    sk = LP.find_skip(root, *BOX, step=0.02, force=True)
    if sk is None:
        return
    bad, nballs = _violations(root, sk, np.random.default_rng(seed))
    assert bad == 0, f"{bad} points with density > 0 in proved balls of {expr}"


def test_a_too_small_lipschitz_constant_is_caught():
    # the same check with L / 4: the balls reach into the density
    root = _root("scalar d = ramp(sphere(radius = 0.4, center = (0.1, 0, 0)), 0, 0.1)")
    sk = LP.find_skip(root, *BOX, step=0.02, force=True)
    assert sk is not None and abs(sk.L - 1.0) < 1e-8
    assert _violations(root, sk, np.random.default_rng(1))[0] == 0
    bad, nballs = _violations(root, sk, np.random.default_rng(1), scale_l=0.25)
    assert nballs > 100 and bad > 0


# ------------------------------------------------------------------------------------------
# the march: bit-identical images, fewer samples; the hook's contract ray by ray
# ------------------------------------------------------------------------------------------
SCENE = """
sdf a = sphere(radius = 0.3, center = (-0.5, 0.2, 0))
sdf b = sphere(radius = 0.25, center = (0.45, -0.3, 0.3))
volume v {{ density = 4 * ramp(union(a, b), 0, 0.05); color = rgb(1, 0.8, 0.6)
           bounds = aabb((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5)) }}
light key {{ position = (3, 4, 5); color = rgb(1, 1, 1) * 8; shadow = {shadow} }}
camera c {{ eye = (0.3, 0.5, 3.5); look_at = (0, 0, 0); fov = 45 deg }}
render {{ width = 32; height = 24; step = 0.01; kappa = 4; transmittance = {tr}; jitter = {jitter} }}
"""


def _render(text, backend, lip, cells=16):
    return vdsl.render(S.with_skipping(vdsl.loads(text), True, cells, lip), backend=backend)


@pytest.mark.parametrize("tr, jitter, shadow", [("constant", "false", "march"),
                                                ("linear", "false", "dsm(voxel = 0.08)"),
                                                ("sampled(4)", "true", "march")])
def test_lipschitz_leaves_the_image_bit_identical(tr, jitter, shadow):
    text = SCENE.format(tr=tr, jitter=jitter, shadow=shadow)
    src, _, _ = prelude_and_data(S.with_skipping(vdsl.loads(text), True, 16, True), "c")
    assert "VDSL_HAS_LIPSCHITZ 1" in src                   # the cost model keeps it here
    off, on = _render(text, "c", False), _render(text, "c", True)
    assert np.array_equal(on.rgba, off.rgba)
    assert on.stats.samples < 0.95 * off.stats.samples
    assert on.stats.nan_count == off.stats.nan_count == 0
    assert on.rgba[..., 3].max() > 0.5                     # the spheres are in the picture


def test_lipschitz_opencl_equals_off():
    text = SCENE.format(tr="linear", jitter="false", shadow="march")
    assert np.array_equal(_render(text, "opencl", True).rgba, _render(text, "opencl", False).rgba)


_ENTRY = """
int32_t vdsl_test_next_interval(const float *scene, int32_t v, const float *o, const float *d,
                                float box0, float box1, float t, float *ab) {
    vdsl_real oo[3] = {o[0], o[1], o[2]}, dd[3] = {d[0], d[1], d[2]}, a = 0, b = 0;
    int r = vdsl_scene_next_interval((VDSL_SCENE_DATA_T)scene, v, oo, dd, box0, box1, t, &a, &b);
    ab[0] = a; ab[1] = b;
    return r;
}
"""


def test_hook_contract_and_gaps_are_empty():
    prog = S.with_skipping(vdsl.loads(SCENE.format(tr="constant", jitter="false", shadow="march")),
                           True, 8, True)
    src, _, data = prelude_and_data(prog, "c")
    assert "VDSL_HAS_LIPSCHITZ 1" in src
    lib = load_library({"lip_hook.c": src + '\n#include "march.c"\n' + _ENTRY},
                       name="vdsl_lip_hook", include_dirs=[runtime_dir()])
    fn = lib.vdsl_test_next_interval
    fp = ctypes.POINTER(ctypes.c_float)
    fn.argtypes = [fp, ctypes.c_int32, fp, fp, ctypes.c_float, ctypes.c_float, ctypes.c_float, fp]
    fn.restype = ctypes.c_int32
    vols, origin = frame_volumes(prog)
    lo, hi = (b.astype(np.float64) for b in S.frame_boxes(prog, origin)[0])
    dens = vols[0][0].s
    exe = compile_fields([FieldIR("d", "scalar", (dens,), None)], "c", "float32")
    F3 = ctypes.c_float * 3
    ab = (ctypes.c_float * 2)()
    buf = np.ascontiguousarray(data, np.float32)
    rng = np.random.default_rng(11)
    skipped, provisional = 0.0, 0
    for _ in range(120):
        o = rng.uniform(-3, 3, 3)
        d = rng.uniform(lo * 0.5, hi * 0.5) - o
        d = (d / np.linalg.norm(d)).astype(np.float32)
        o = o.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo - o) / d, (hi - o) / d
        box0, box1 = np.max(np.minimum(ta, tb)), np.min(np.maximum(ta, tb))
        if not box0 < box1:
            continue
        box0, box1 = np.float32(max(box0, 0.0)), np.float32(box1)
        t, gaps = box0, []
        for _ in range(5000):
            r = fn(buf.ctypes.data_as(fp), 0, F3(*o), F3(*d), box0, box1, t, ab)
            if not r:
                gaps.append((t, box1))
                break
            a, b = np.float32(ab[0]), np.float32(ab[1])
            assert r in (1, 2) and b > t and box0 <= a <= b <= box1, (o, d, t, a, b, r)
            provisional += r == 2
            gaps.append((t, a))
            t = b
        else:
            pytest.fail("the hook did not reach the end of the box")
        for g0, g1 in gaps:
            if g1 > g0:
                skipped += float(g1 - g0)
                ts = np.linspace(g0, g1, 48, dtype=np.float32)
                pts = o[None, :] + ts[:, None] * d[None, :]
                rho, = evaluate([dens], pts.astype(np.float64))
                f32 = np.asarray(exe.run("vdsl_d", pts.astype(np.float32)), np.float64).ravel()
                assert not np.any((rho > 0) | (f32 > 0)), (o, d, g0, g1)
    assert skipped > 1.0 and provisional > 0
