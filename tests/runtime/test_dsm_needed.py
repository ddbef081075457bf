"""DSMs build only the vertices a lookup can reach, and the image is the same as a full build."""
import numpy as np

import vdsl
from vdsl import renderer
from vdsl.runtime import march as M

SCENE = """
sdf ball = sphere(radius = 0.4, center = (0.3, 0, 0))
volume v { density = 3 * ramp(ball, 0, 0.1); bounds = aabb((-2, -2, -2), (2, 2, 2)) }
light key { position = (3, 4, 2); color = rgb(1, 1, 1) * 8; shadow = dsm(voxel = 0.05) }
camera c { eye = (0, 0, 5); look_at = (0, 0, 0); fov = 40 deg }
render { width = 48; height = 36; step = 0.02; kappa = 4 }
"""


def test_only_blocks_near_positive_density_are_built():
    prog = vdsl.loads(SCENE)
    camera, vols, lights, settings = renderer.scene_objects(prog)
    params, ndsm = M.make_params(camera, vols, lights, settings)
    need = renderer.dsm_vertices_needed(prog, vols, params)
    assert 0 < len(need[0]) < 0.2 * ndsm      # a small ball in a big box
    # every vertex of every cell that holds positive density is built
    dims = np.array(params.dsm_dims[0][:3])
    lo, h = np.array(params.dsm_lo[0][:3]), params.dsm_voxel[0]
    f = prog.field("ball", backend="numpy")
    pts = np.random.default_rng(0).uniform(-0.2, 0.8, size=(4000, 3))
    pts = pts[f(pts) > 0]
    cell = np.floor((pts - lo) / h).astype(int)
    built = set(need[0].tolist())
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                c = cell + [dx, dy, dz]
                idx = (c[:, 2] * dims[1] + c[:, 1]) * dims[0] + c[:, 0]
                assert built.issuperset(idx.tolist())


def test_sparse_build_gives_the_full_build_image(monkeypatch):
    a = vdsl.render(vdsl.loads(SCENE)).rgba
    monkeypatch.setattr(renderer, "dsm_vertices_needed", lambda *args: {})
    renderer._scenes.clear()
    b = vdsl.render(vdsl.loads(SCENE)).rgba
    assert np.array_equal(a, b)
    assert a[..., 3].max() > 0.1
