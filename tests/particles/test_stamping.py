"""Particle-driven stamping (seed 4.6) and frustum grids (4.3): runtime_c/particles.c through
Grid.stamp_particles, and stamp(f, particles = P, ...) / frustum(...) in the language.

References are NumPy in float64: the definition of a particle stamp written out per particle
(y = R^T (x - p) / s inside the support box, v = w s^k T(y), g = blend(g, v) in particle
order) and eqs. 4.3-4.6 written from the seed's text."""
from __future__ import annotations

import math

import numpy as np
import pytest

import vdsl
from vdsl.core.errors import VolError
from vdsl.runtime.grid import Frustum, Grid
from vdsl.scene.stamping import rotations


def bump(y):
    """A template with no symmetry (so rotations and scales show), support [-1, 1]^3."""
    y = np.asarray(y, np.float64)
    r2 = (y ** 2).sum(axis=1)
    return np.where(r2 < 1, (1 - r2) * (1.2 + 0.5 * y[:, 0] - 0.3 * y[:, 1] * y[:, 2]), 0.0)


def sphere_sdf(y):
    return 1.0 - np.linalg.norm(np.asarray(y, np.float64), axis=1)


BLEND = {"add": lambda g, v: g + v, "replace": lambda g, v: v, "max": np.maximum,
         "min": np.minimum, "alpha": lambda g, v: 0.3 * g + v * 0.7}


def reference(shape, voxel, origin, tmpl, P, s, R, w, blend, bg=0.0, sdf=False, band=0.0,
              support=((-1,) * 3, (1,) * 3), pad=0.0):
    """Dense float64 reference of a particle stamp."""
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3)
    X = np.asarray(origin) + (idx + 0.5) * voxel
    g = np.full(len(X), bg, np.float64)
    lo, hi = np.asarray(support[0], float), np.asarray(support[1], float)
    for i in range(len(P)):
        d = X - P[i]
        y = (d @ R[i]) / s[i] if R is not None else d / s[i]     # R^T d
        inside = np.all((y >= lo - pad / s[i]) & (y <= hi + pad / s[i]), axis=1)
        v = w[i] * (s[i] if sdf else 1.0) * tmpl(y[inside])
        sel = np.flatnonzero(inside)
        if band:
            keep = np.abs(v) < band
            sel, v = sel[keep], v[keep]
        g[sel] = BLEND[blend](g[sel], v)
    return g.reshape(shape)


def random_particles(n, seed=0, lo=0.1, hi=0.9):
    rng = np.random.default_rng(seed)
    P = rng.uniform(lo, hi, (n, 3))
    s = rng.uniform(0.06, 0.15, n)
    R = rotations(rng.normal(size=(n, 3)))
    w = rng.uniform(0.5, 1.5, n)
    return P, s, R, w


SHAPE, VOXEL = (40, 36, 44), 1 / 40


@pytest.mark.parametrize("blend", ["add", "replace", "max", "min", "alpha"])
@pytest.mark.parametrize("kind", ["dense", "sparse1", "sparse2"])
def test_n_particles_each_blend_equal_a_dense_reference(blend, kind):
    P, s, R, w = random_particles(25, seed=3)
    bg = 2.0 if blend == "min" else 0.0           # min over the values needs a background above them
    g = Grid(SHAPE, kind, block=4 if kind == "sparse2" else 8, voxel_size=VOXEL, background=bg)
    g.stamp_particles(bump, P, scale=s, rotation=R, weight=w, blend=blend, alpha=0.3, threads=2)
    ref = reference(SHAPE, VOXEL, (0, 0, 0), bump, P, s, R, w, blend, bg=bg)
    assert np.abs(ref - bg).max() > 0.5
    np.testing.assert_allclose(g.to_dense(), ref, atol=2e-5, rtol=1e-5)


def test_one_particle_equals_stamp_of_the_transformed_template():
    P, s, R, w = random_particles(1, seed=5)
    g1 = Grid(SHAPE, "sparse1", voxel_size=VOXEL)
    g1.stamp_particles(bump, P, scale=s, rotation=R, weight=w, blend="add")

    def moved(x):            # w T(R^T (x - p) / s): translate, rotate, scale, weight (table 1.1)
        return w[0] * bump(((x - P[0]) @ R[0]) / s[0])
    lo, hi = P[0] - 2 * s[0], P[0] + 2 * s[0]
    g2 = Grid(SHAPE, "sparse1", voxel_size=VOXEL)
    g2.stamp(moved, (lo, hi), blend="add")
    a, b = g1.to_dense(), g2.to_dense()
    assert np.count_nonzero(a) > 100
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_sdf_templates_scale_their_values_and_write_only_the_band():
    rng = np.random.default_rng(2)
    P = rng.uniform(0.2, 0.8, (30, 3))
    s = np.full(30, 3 * VOXEL)
    band = 3 * VOXEL
    g = Grid(SHAPE, "sparse2", block=4, voxel_size=VOXEL, background=-band)
    g.stamp_particles(sphere_sdf, P, scale=s, sdf=True, band=band, pad=band, blend="max")
    ref = reference(SHAPE, VOXEL, (0, 0, 0), sphere_sdf, P, s, None, np.ones(30), "max",
                    bg=-band, sdf=True, band=band, pad=band)
    np.testing.assert_allclose(g.to_dense(), ref, atol=1e-6)
    # the union of the spheres' distances r - |x - p| wherever that is within the band
    idx = np.argwhere(np.abs(ref) < band)
    X = (idx + 0.5) * VOXEL
    true = np.max(s[0] - np.linalg.norm(X[:, None] - P[None], axis=2), axis=1)
    np.testing.assert_allclose(ref[tuple(idx.T)], true, atol=1e-12)


@pytest.mark.parametrize("blend", ["add", "max", "min"])
def test_particle_order_does_not_change_max_min_add(blend):
    P, s, R, w = random_particles(60, seed=7)
    perm = np.random.default_rng(1).permutation(60)
    out = []
    for order in (np.arange(60), perm):
        g = Grid(SHAPE, "sparse2", block=8, voxel_size=VOXEL, background=2.0 if blend == "min" else 0.0)
        g.stamp_particles(bump, P[order], scale=s[order], rotation=R[order], weight=w[order],
                          blend=blend)
        out.append(g.to_dense())
    if blend == "add":
        np.testing.assert_allclose(out[0], out[1], rtol=1e-6, atol=1e-6)
    else:
        assert np.array_equal(out[0], out[1])      # max and min are exact


def test_a_particle_outside_the_grid_touches_nothing():
    g = Grid(SHAPE, "sparse2", block=4, voxel_size=VOXEL)
    before = g.header_bytes()
    st = g.stamp_particles(bump, [[2.0, 0.5, 0.5], [0.5, -0.3, 0.5]], scale=[0.1, 0.1], blend="add")
    assert st["particles"] == 0 and st["evaluated"] == 0
    assert g.blocks_allocated == 0 and g.header_bytes() == before
    d = Grid(SHAPE, "dense", voxel_size=VOXEL)
    d.stamp_particles(bump, [[0.5, 0.5, 1.5]], scale=[0.2], blend="replace")
    assert not d.data.any()


def _fingerprint(g):
    return (g.header_bytes(), g.index.tobytes(), g.data.tobytes(), g.block_coords.tobytes())


@pytest.mark.parametrize("kind", ["sparse2", "dense", "frustum"])
def test_one_and_two_threads_give_the_same_grid_bit_for_bit(kind):
    P, s, R, w = random_particles(400, seed=11, lo=0.0, hi=1.0)
    grids = []
    for threads in (1, 2):
        if kind == "frustum":
            fr = Frustum((0.5, 0.5, 3.0), (0, 0, -1), (0, 1, 0), 30.0, 1.0, 1.5, 3.5, (48, 48, 40))
            g = Grid(fr.res, "sparse2", block=4, frustum=fr)
        else:
            g = Grid((70, 70, 70), kind, block=4, voxel_size=1 / 64)
        g.stamp_particles(bump, P, scale=s * 0.5, rotation=R, weight=w, blend="add", threads=threads)
        grids.append(g)
    assert grids[0].data.any()
    assert _fingerprint(grids[0]) == _fingerprint(grids[1])


# ---- splatting ------------------------------------------------------------------------------


def test_trilinear_splat_matches_a_reference_and_keeps_the_total():
    rng = np.random.default_rng(4)
    P = rng.uniform(0.1, 0.8, (500, 3))
    w = rng.uniform(0, 1, 500)
    g = Grid(SHAPE, "sparse1", block=8, voxel_size=VOXEL)
    g.stamp_particles(None, P, weight=w, splat=True, amount=2.0, blend="add")
    ref = np.zeros(SHAPE)
    c = P / VOXEL - 0.5
    b = np.floor(c).astype(int)
    f = c - b
    for di in (0, 1):
        for dj in (0, 1):
            for dk in (0, 1):
                wt = (np.where(di, f[:, 0], 1 - f[:, 0]) * np.where(dj, f[:, 1], 1 - f[:, 1])
                      * np.where(dk, f[:, 2], 1 - f[:, 2]))
                np.add.at(ref, (b[:, 0] + di, b[:, 1] + dj, b[:, 2] + dk), 2.0 * w * wt)
    np.testing.assert_allclose(g.to_dense(), ref, atol=1e-5)
    assert g.to_dense().sum() == pytest.approx(2.0 * w.sum(), rel=1e-5)


# ---- frustum grids: eqs. 4.3-4.6 written independently -----------------------------------------


CAM = dict(eye=np.array([0.3, -0.2, 4.0]), look=np.array([0.0, 0.1, 0.0]), up=np.array([0.1, 1.0, 0.0]),
           fov=math.radians(35.0), res=(30, 20, 24), near=2.5, far=5.5)


def _camera_basis():
    n = CAM["look"] - CAM["eye"]
    n = n / np.linalg.norm(n)
    v = CAM["up"] - (CAM["up"] @ n) * n
    v = v / np.linalg.norm(v)
    u = np.cross(v, n)              # section 3.4: u_C = v_C x n_C
    return n, u, v


def eq_world_to_index(x, aspect):
    """Eqs. 3.31, 3.32, 4.3, 4.4, 4.5: world point -> (i, j, k) = (x N_x, y N_y, z N_z)."""
    n, u, v = _camera_basis()
    d = x - CAM["eye"]
    q = d / (d @ n)[:, None] - n                                  # 3.31
    uu, vv = q @ u, q @ v                                         # 3.32
    t = math.tan(CAM["fov"] / 2)
    X = 0.5 * (uu / t + 1)                                        # 4.3
    Y = 0.5 * (vv * aspect / t + 1)
    Z = (np.linalg.norm(d, axis=1) - CAM["near"]) / (CAM["far"] - CAM["near"])   # 4.4
    return np.stack([X * CAM["res"][0], Y * CAM["res"][1], Z * CAM["res"][2]], 1)   # 4.5


def eq_index_to_world(ijk, aspect):
    """Eq. 4.6."""
    n, u, v = _camera_basis()
    t = math.tan(CAM["fov"] / 2)
    uu = (2 * ijk[:, 0] / CAM["res"][0] - 1) * t
    vv = (2 * ijk[:, 1] / CAM["res"][1] - 1) * t / aspect
    Z = CAM["near"] + ijk[:, 2] / CAM["res"][2] * (CAM["far"] - CAM["near"])
    q = uu[:, None] * u + vv[:, None] * v
    return CAM["eye"] + (q + n) / np.linalg.norm(q + n, axis=1)[:, None] * Z[:, None]


FRUSTUM_SRC = """
param a = 0.4
scalar f = (1 + 0.5 * x.x - 0.25 * x.y * x.z) * ramp(sphere(radius = 1.1), 0, 0.4)
camera cam {{ eye = (0.3, -0.2, 4); look_at = (0, 0.1, 0); up = (0.1, 1, 0); fov = 35 deg }}
scalar g = stamp(f, grid = frustum(res = (30, 20, 24), near = 2.5, far = 5.5{extra}),
                 bounds = aabb((-1.2, -1.2, -1.2), (1.2, 1.2, 1.2)), blend = add)
"""


def test_frustum_grid_cells_follow_eqs_4_3_to_4_6():
    aspect = CAM["res"][0] / CAM["res"][1]
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (400, 3))
    fr = Frustum(CAM["eye"], CAM["look"] - CAM["eye"], CAM["up"], 35.0, aspect, CAM["near"],
                 CAM["far"], CAM["res"], dtype=np.float64)
    np.testing.assert_allclose(fr.world_to_cell(X), eq_world_to_index(X, aspect), atol=1e-9)
    cells = rng.uniform(0, 1, (400, 3)) * CAM["res"]
    np.testing.assert_allclose(fr.cell_to_world(cells), eq_index_to_world(cells, aspect), atol=1e-9)

    # the language's frustum grid: the camera's frustum, each voxel f at eq. 4.6's sample point
    prog = vdsl.loads(FRUSTUM_SRC.format(extra=""))
    import vdsl.scene.stamping as S
    f = prog.field("f", "numpy")
    g = prog.field("g", "numpy")
    grids = [v for k, v in S._cache.items() if k[0] == "frustum" and v.shape == CAM["res"]]
    dense = grids[-1].to_dense().astype(np.float64)
    idx = np.stack(np.meshgrid(*[np.arange(r) for r in CAM["res"]], indexing="ij"), -1).reshape(-1, 3)
    centres = eq_index_to_world(idx + 0.5, aspect)
    want = np.where(np.all(np.abs(centres) <= 1.2, axis=1), f(centres).ravel(), 0.0)
    np.testing.assert_allclose(dense.ravel(), want, atol=2e-5)
    assert np.abs(want).max() > 0.5
    # the gridded field at world points: trilinear in eq. 4.5's cells of x
    c = eq_world_to_index(X, aspect) - 0.5
    b = np.floor(c).astype(int)
    t = c - b
    ref = np.zeros(len(X))
    pad = np.pad(dense, 1)                      # background 0 outside
    for di in (0, 1):
        for dj in (0, 1):
            for dk in (0, 1):
                wt = (np.where(di, t[:, 0], 1 - t[:, 0]) * np.where(dj, t[:, 1], 1 - t[:, 1])
                      * np.where(dk, t[:, 2], 1 - t[:, 2]))
                ii = np.clip(b + [di, dj, dk] + 1, 0, np.array(pad.shape) - 1)
                ref += wt * pad[ii[:, 0], ii[:, 1], ii[:, 2]]
    for backend in ("numpy", "c"):
        np.testing.assert_allclose(prog.field("g", backend)(X).ravel(), ref, atol=1e-4)
    # behind the camera: the background
    assert prog.field("g", "c")(np.array([[0.3, -0.2, 6.0]])).ravel()[0] == 0


def test_frustum_needs_a_camera_or_eye():
    src = FRUSTUM_SRC.format(extra="").replace(
        "camera cam { eye = (0.3, -0.2, 4); look_at = (0, 0.1, 0); up = (0.1, 1, 0); fov = 35 deg }", "")
    prog = vdsl.loads(src)
    with pytest.raises(VolError) as e:
        prog.field("g", "numpy")
    assert "camera" in str(e.value) and ":5:" in str(e.value)


# ---- the language form -------------------------------------------------------------------------

PSRC = """
particles pts = external()
scalar t = ramp(sphere(radius = 1), 0, 0.5) * (1 + 0.5 * x.x)
sdf ball = sphere(radius = 1)
scalar puffs = stamp(t, particles = pts, grid = sparse(voxel = 0.02, block = 4, levels = 2),
                     blend = {blend}, scale = radius, orient = spin, weight = w)
scalar merged = stamp(ball, particles = pts, grid = sparse(voxel = 0.01, block = 4, levels = 2),
                     blend = max, band = 3)
scalar wisps = stamp(0.5, particles = pts, grid = frustum(res = (40, 40, 30), near = 2, far = 5,
                     eye = (0.5, 0.5, 4), look_at = (0.5, 0.5, 0.5)), splat = true, weight = w)
"""


def _pts(n=40, seed=0):
    rng = np.random.default_rng(seed)
    return {"position": rng.uniform(0.2, 0.8, (n, 3)), "radius": rng.uniform(0.04, 0.08, n),
            "spin": rng.normal(size=(n, 3)), "w": rng.uniform(0.5, 1, n)}


@pytest.mark.parametrize("blend", ["add", "max"])
def test_language_stamp_particles_matches_the_definition(blend):
    pts = _pts()
    prog = vdsl.loads(PSRC.format(blend=blend), particles={"pts": pts})
    g = prog.field("puffs", "c")
    tmpl = prog.field("t", "numpy")
    R = rotations(pts["spin"])
    rng = np.random.default_rng(9)
    # at voxel centres the trilinear field is the voxel's value: compare there
    import vdsl.scene.stamping as S
    grid = [v for k, v in S._cache.items() if k[0] == "particles" and k[3] == "pts"
            and k[8].mode == blend and k[2].voxel == 0.02][-1]
    org = np.array(grid.header.origin[:], np.float64)
    idx = rng.integers(0, grid.shape, (3000, 1)).reshape(-1, 3) if False else \
        np.argwhere(grid.to_dense() != 0)[::7]
    X = org + (idx + 0.5) * 0.02
    ref = np.zeros(len(X))
    for i in range(len(pts["w"])):
        y = ((X - pts["position"][i]) @ R[i]) / pts["radius"][i]
        inside = np.all(np.abs(y) <= 1, axis=1)
        v = np.zeros(len(X))
        v[inside] = pts["w"][i] * tmpl(y[inside]).ravel()
        ref = ref + v if blend == "add" else np.where(inside, np.maximum(ref, v), ref)
    assert len(X) > 100
    np.testing.assert_allclose(g(X.astype(np.float32).astype(np.float64)).ravel(), ref, atol=3e-4)


def test_language_union_band_and_splat():
    pts = _pts(30, seed=2)
    prog = vdsl.loads(PSRC.format(blend="add"), particles={"pts": pts})
    u = prog.field("merged", "c")
    import vdsl.scene.stamping as S
    grid = [v for k, v in S._cache.items() if k[0] == "particles" and k[2].voxel == 0.01][-1]
    org = np.array(grid.header.origin[:], np.float64)
    rng = np.random.default_rng(3)
    idx = np.floor((pts["position"][rng.integers(0, 30, 3000)] + rng.normal(0, 0.05, (3000, 3))
                    - org) / 0.01).astype(int)
    X = org + (idx + 0.5) * 0.01                  # voxel centres: the field is the voxel there
    v = pts["radius"][None] - np.linalg.norm(X[:, None] - pts["position"][None], axis=2)
    want = np.max(np.where(np.abs(v) < 0.03, v, -np.inf), axis=1)   # spheres whose band holds x
    want = np.where(np.isfinite(want), want, -0.03)                   # the background -3 voxels
    np.testing.assert_allclose(u(X).ravel(), want, atol=2e-6)
    assert (want > 0).sum() > 100 and (want == -0.03).sum() > 100
    # splat: the frustum grid holds 0.5 * sum(w) (every point inside the frustum)
    import vdsl.scene.stamping as S
    prog.field("wisps", "numpy")
    grid = [v for k, v in S._cache.items() if k[0] == "particles" and k[10]][-1]
    assert grid.to_dense().sum() == pytest.approx(0.5 * pts["w"].sum(), rel=1e-5)


def test_language_errors_point_at_the_script():
    bad = PSRC.format(blend="add").replace("orient = spin", "orient = spun")
    prog = vdsl.loads(bad, particles={"pts": _pts()})
    with pytest.raises(VolError) as e:
        prog.field("puffs", "numpy")
    msg = str(e.value)
    assert "no attribute 'spun'" in msg and "did you mean 'spin'" in msg and ":6:" in msg
    with pytest.raises(VolError) as e:
        vdsl.loads(PSRC.format(blend="add").replace("particles = pts, grid = sparse(voxel = 0.02",
                                                    "particles = t, grid = sparse(voxel = 0.02"),
                   particles={"pts": _pts()})
    assert "must name a particles declaration" in str(e.value)
    with pytest.raises(VolError) as e:
        vdsl.loads(PSRC.format(blend="add").replace("band = 3)", ")"), particles={"pts": _pts()}).field("merged", "numpy")
    assert "band" in str(e.value)


# ---- the template mask (runtime_c/particles.h: cells where v provably changes nothing) ------


def _ir_templates():
    from vdsl.ir import build as B
    from vdsl.ir.node import VARS
    x, y, z = VARS
    r2 = B.add(B.add(B.mul(x, x), B.mul(y, y)), B.mul(z, z))
    sdf = B.sub(1.0, B.sqrt(r2))
    fog = B.mul(B.max_(B.sub(1.0, r2), 0.0), B.add(B.add(1.2, B.mul(0.5, x)), B.mul(-0.3, B.mul(y, z))))
    return {"sdf": sdf, "fog": fog}


def _compiled(node):
    from vdsl.backends.c import compile_c
    from vdsl.codegen.emit import FieldIR
    return compile_c([FieldIR("stamp", "scalar", (node,), None)], "float32")


def test_template_mask_bounds_hold_at_random_points_of_every_cell():
    from vdsl.scene.stamping import template_mask
    for name, node in _ir_templates().items():
        exe = _compiled(node)
        blo, bhi, L, H = template_mask(node, (-1,) * 3, (1,) * 3, 0.7, cells=12)
        n = L.shape[0]
        rng = np.random.default_rng(4)
        idx = rng.integers(0, n, (20000, 3))                      # (x, y, z) cell indices
        cw = (np.asarray(bhi) - np.asarray(blo)) / n
        pts = (np.asarray(blo) + (idx + rng.uniform(-0.12, 1.12, idx.shape)) * cw).astype(np.float32)
        v = np.asarray(exe.run("vdsl_stamp", pts.astype(np.float64))).reshape(-1)
        lo, hi = L[idx[:, 2], idx[:, 1], idx[:, 0]], H[idx[:, 2], idx[:, 1], idx[:, 0]]
        assert np.all((v >= lo) & (v <= hi)), name
        # and it proves something: |T| >= 0.5 (sdf) or T == 0 (fog) over a good part of the box
        prov = (np.minimum(np.abs(L), np.abs(H)) >= 0.5) & (L * H > 0) if name == "sdf" else (L == 0) & (H == 0)
        assert prov.mean() > 0.2, name


@pytest.mark.parametrize("case", ["sdf-band-max", "sdf-band-rotated", "fog-add", "fog-max",
                                  "fog-min", "fog-add-dense", "fog-max-frustum"])
def test_masked_and_unmasked_stamps_give_the_same_grid(case):
    """The mask never drops a sample that would change the grid: same bytes, fewer evaluations."""
    from vdsl.scene.stamping import template_mask
    rng = np.random.default_rng(12)
    n = 300
    P = rng.uniform(0.0, 1.0, (n, 3))
    s = rng.uniform(2.5, 6.0, n) / 64
    R = rotations(rng.normal(size=(n, 3))) if case != "sdf-band-max" else None
    w = rng.uniform(0.5, 1.5, n) * np.where(rng.random(n) < 0.3, -1, 1) if "fog" in case else None
    node = _ir_templates()["sdf" if "sdf" in case else "fog"]
    exe = _compiled(node)
    blend = "max" if "sdf" in case else case.split("-")[1]
    band = 3 / 64 if "sdf" in case else 0.0
    pad = band
    bg = -band if band else 0.0
    mask = template_mask(node, (-1,) * 3, (1,) * 3, pad / s.min())
    out = []
    for m in (None, mask):
        if case.endswith("frustum"):
            fr = Frustum((0.5, 0.5, 3.0), (0, 0, -1), (0, 1, 0), 30.0, 1.0, 1.5, 3.5, (60, 60, 48))
            g = Grid(fr.res, "sparse2", block=4, frustum=fr, background=bg)
        else:
            g = Grid((70, 70, 70), "dense" if "dense" in case else "sparse2", block=4,
                     voxel_size=1 / 64, background=bg)
        if blend == "max" and "sdf" not in case:   # content before: the floor is min(bg, grid)
            g.stamp_particles(exe.address("vdsl_stamp"), P[:20], scale=s[:20], blend="add", threads=1)
        st = g.stamp_particles(exe.address("vdsl_stamp"), P, scale=s, rotation=R, weight=w,
                               sdf=bool(band), band=band, pad=pad, blend=blend, threads=2, mask=m)
        out.append((_fingerprint(g), st))
    assert out[0][1]["changed"] > 1000
    assert out[0][0] == out[1][0]
    assert out[1][1]["changed"] == out[0][1]["changed"]
    assert out[1][1]["evaluated"] < 0.8 * out[0][1]["evaluated"]
