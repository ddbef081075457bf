"""vdb("file.vdb", grid = ...) in scripts: kinds from the file (float -> scalar, level set ->
sdf with vdsl's sign, vec3 -> vector), values at voxel centres equal to the file's, NumPy, C
and OpenCL in agreement, gradients, composition, the errors at the call, and a render that
equals the same field stamped on the same lattice."""
from __future__ import annotations

import numpy as np
import pytest

import vdsl
from vdsl.core.errors import VolError
from vdsl.formats import vdb as V

VOX = 0.05
N = 40            # 40^3 voxels over [-1, 1]^3: 5^3 leaves


def _centres(ijk):
    return -1 + (np.asarray(ijk, float) + 0.5) * VOX


def fog_value(p):
    return np.maximum(0.0, 1.0 - np.sum(p * p, axis=-1) / 0.64)


def _leaves():
    origins = np.stack(np.meshgrid(*[np.arange(0, N, 8)] * 3, indexing="ij"), -1).reshape(-1, 3)
    local = np.stack(np.meshgrid(*[np.arange(8)] * 3, indexing="ij"), -1).reshape(512, 3)
    ijk = origins[:, None, :] + local[None]
    return origins.astype(np.int32), ijk


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("vdbform")
    origins, ijk = _leaves()
    p = _centres(ijk)
    t = tuple([-1 + 0.5 * VOX] * 3)                  # VDB voxel 0's centre
    fog = fog_value(p).astype(np.float32)
    density = V.VdbGrid("density", origins, fog, fog != 0, voxel_size=(VOX,) * 3, translation=t)
    band = np.float32(3 * VOX)
    d_vdb = (np.linalg.norm(p - 0.1, axis=-1) - 0.5).astype(np.float32)   # VDB sign: < 0 inside
    act = np.abs(d_vdb) < band
    ls = V.VdbGrid("ball", origins, np.where(act, d_vdb, np.sign(d_vdb) * band).astype(np.float32),
                   act, background=float(band), grid_class=V.LEVEL_SET, voxel_size=(VOX,) * 3,
                   translation=t)
    vel = np.stack([p[..., 1], -p[..., 0], 0.5 * p[..., 2]], -1).astype(np.float32)
    v = V.VdbGrid("velocity", origins, vel, np.ones(fog.shape, bool), background=(0.0, 0.0, 0.0),
                  voxel_size=(VOX,) * 3, translation=t, grid_class="unknown")
    V.write_vdb(d / "cloud.vdb", [density, ls, v], compression="blosc")
    (d / "fields.vol").write_text(
        'scalar d = vdb("cloud.vdb", grid = "density")\n'
        'sdf ball = vdb("cloud.vdb", grid = "ball")\n'
        'vector vel = vdb("cloud.vdb", grid = "velocity")\n'
        'scalar cut = intersect(ball, sphere(radius = 0.45))\n'
        'scalar mix = d * (1 + vel.x) + ball\n'
        'vector n = grad(ball)\n')
    return d


def test_kinds_and_values_at_voxel_centres(folder):
    prog = vdsl.load(folder / "fields.vol")
    kinds = dict(vdsl.lang.check.describe(prog.checked))
    assert kinds["d"] == "scalar" and kinds["ball"] == "sdf" and kinds["vel"] == "vector"
    rng = np.random.default_rng(1)
    ijk = rng.integers(0, N, (500, 3))
    p = _centres(ijk)
    np.testing.assert_allclose(prog.field("d", backend="numpy")(p), fog_value(p), atol=1e-6)
    # vdsl's sign: positive inside, clamped to the band where VDB stores the background
    want = np.clip(0.5 - np.linalg.norm(p - 0.1, axis=-1), -3 * VOX, 3 * VOX)
    np.testing.assert_allclose(prog.field("ball", backend="numpy")(p), want, atol=1e-6)
    vel = np.asarray(prog.field("vel", backend="numpy")(p)).reshape(-1, 3)
    np.testing.assert_allclose(vel, np.stack([p[:, 1], -p[:, 0], 0.5 * p[:, 2]], 1), atol=1e-6)
    # trilinear between centres: a linear field is reproduced exactly
    q = rng.uniform(-0.9, 0.9, (300, 3))
    vq = np.asarray(prog.field("vel", backend="numpy")(q)).reshape(-1, 3)
    np.testing.assert_allclose(vq, np.stack([q[:, 1], -q[:, 0], 0.5 * q[:, 2]], 1), atol=1e-5)


def test_gradient_of_the_level_set(folder):
    prog = vdsl.load(folder / "fields.vol")
    rng = np.random.default_rng(2)
    u = rng.normal(size=(200, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = 0.1 + u * 0.5                                   # on the surface, inside the band
    g = np.asarray(prog.field("n", backend="numpy")(p)).reshape(-1, 3)
    np.testing.assert_allclose(g, -u, atol=0.05)        # positive inside: points inwards


@pytest.mark.parametrize("name", ["d", "ball", "vel", "cut", "mix", "n"])
def test_numpy_c_opencl_agree(folder, name):
    prog = vdsl.load(folder / "fields.vol")
    p = np.random.default_rng(3).uniform(-1.2, 1.2, (1000, 3))
    ref = np.asarray(prog.field(name, backend="numpy")(p))
    c = np.asarray(prog.field(name, backend="c")(p))
    np.testing.assert_allclose(c, ref, atol=1e-5)
    cl = np.asarray(prog.field(name, backend="opencl")(p))
    np.testing.assert_allclose(cl, ref, atol=1e-5)


def test_errors_at_the_call(folder):
    def err(text):
        with pytest.raises(VolError) as e:
            _load(folder, text)
        return str(e.value)
    m = err('scalar a = vdb("nope.vdb")\n')
    assert "s.vol:1:12: error: vdb(): no file 'nope.vdb'" in m
    m = err('scalar a = vdb("cloud.vdb", grid = "smoke")\n')
    assert "no grid named 'smoke' (the file's grids: 'density', 'ball', 'velocity')" in m
    m = err('sdf a = vdb("cloud.vdb", grid = "density")\n')
    assert "s.vol:1:9" in m and "declared sdf" in m
    m = err('scalar a = vdb(cloud)\n')
    assert "must be text in quotes" in m
    (folder / "junk.vdb").write_bytes(b"\x20BDV\0\0\0\0" + b"\xff" * 40)
    m = err('scalar a = vdb("junk.vdb")\n')
    assert "s.vol:1:12: error: vdb():" in m and "junk.vdb" in m


def _load(folder, text):
    p = folder / "s.vol"
    p.write_text(text)
    return vdsl.load(p)


def test_render_equals_the_stamped_field(folder):
    """The same density, once read from the file and once stamped on the same lattice:
    the two renders agree."""
    scene = ('volume c { density = DENSITY; color = rgb(1, 1, 1); bounds = aabb((-1, -1, -1), (1, 1, 1)) }\n'
             'light k { position = (3, 4, 2); color = rgb(1, 1, 1) * 8 }\n'
             'camera m { eye = (0, 0, 3.5); look_at = (0, 0, 0); up = (0, 1, 0); fov = 40 deg; near = 1; far = 8 }\n'
             'render { width = 24; height = 18; step = 0.04; kappa = 4 }\n')
    a = _load(folder, scene.replace("DENSITY", '3 * vdb("cloud.vdb", grid = "density")'))
    ia = vdsl.render(a, backend="c").rgba
    stamped = ("3 * stamp(max(0, 1 - dot(x, x) / 0.64), grid = sparse(voxel = 0.05), "
               "bounds = aabb((-1, -1, -1), (1, 1, 1)))")
    b = _load(folder, scene.replace("DENSITY", stamped))
    ib = vdsl.render(b, backend="c").rgba
    assert ia[..., 3].max() > 0.3                     # the cloud is there
    np.testing.assert_allclose(ia, ib, atol=2e-5)


def test_volume_bounds_come_from_the_file(folder):
    """A volume whose density is a vdb() fog grid needs no bounds: interval analysis proves
    the active voxels' box, padded by the interpolation and difference stencils."""
    from vdsl.scene.bounds import infer_bounds
    prog = vdsl.load(folder / "fields.vol")
    node = prog._lowerer.field("d").s
    lo, hi = infer_bounds(node)
    # active voxels: centres with |p|^2 < 0.64, inside a sphere of radius 0.8
    c = _centres(np.argwhere(np.ones((N, N, N))))
    act = c[fog_value(c) > 0]
    pad = 3 * VOX                                       # (interp 1 + fd_order 1 + 1) voxels
    want_lo, want_hi = act.min(axis=0) - pad, act.max(axis=0) + pad
    # sound (contains the box) and tight to the octree's cells (far from unbounded)
    assert np.all(np.asarray(lo) <= want_lo + 1e-9) and np.all(np.asarray(lo) >= want_lo - 0.1)
    assert np.all(np.asarray(hi) >= want_hi - 1e-9) and np.all(np.asarray(hi) <= want_hi + 0.1)
    # the box changes no value: inside and outside it the field is the grid's
    p = np.random.default_rng(4).uniform(-1.3, 1.3, (2000, 3))
    from vdsl.ir import gridref
    gs = node.args[1]
    np.testing.assert_array_equal(prog.field("d", backend="numpy")(p),
                                  gridref.grid(gs.attr[0]).sample(p).astype(np.float64))
