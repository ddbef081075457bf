"""DSMs allocate only the blocks a lookup can reach (the sparse store), and the image is the same
as with every block allocated."""
import numpy as np

import vdsl
from vdsl.rendering import frame as renderer
from vdsl.runtime import march as M
from vdsl.runtime.abi import DSM_BLOCK
from vdsl.runtime.dsm import dsm_block_dims

SCENE = """
sdf ball = sphere(radius = 0.4, center = (0.3, 0, 0))
volume v { density = 3 * ramp(ball, 0, 0.1); bounds = aabb((-2, -2, -2), (2, 2, 2)) }
light key { position = (3, 4, 2); color = rgb(1, 1, 1) * 8; shadow = dsm(voxel = 0.05) }
camera c { eye = (0, 0, 5); look_at = (0, 0, 0); fov = 40 deg }
render { width = 48; height = 36; step = 0.02; kappa = 4 }
"""


def test_only_blocks_near_positive_density_are_allocated():
    prog = vdsl.loads(SCENE)
    camera, vols, lights, settings = renderer.scene_objects(prog)
    params, ndsm = M.make_params(camera, vols, lights, settings)
    mask = renderer.dsm_blocks_needed(prog, vols, params)[0]
    assert mask.shape == dsm_block_dims(params, 0)
    assert 0 < mask.sum() < 0.2 * mask.size            # a small ball in a big box
    store, nblocks = M.dsm_store(params, {0: mask})
    assert nblocks == mask.sum() and store.nbytes < 0.2 * 4 * ndsm               # sparse store vs dense vertex array
    # the invariant that makes unallocated = 0 safe: every vertex of every cell that holds
    # positive density lies in an allocated block
    dims = np.array(params.dsm_dims[0][:3])
    lo, h = np.array(params.dsm_lo[0][:3]), params.dsm_voxel[0]
    f = prog.field("ball", backend="numpy")
    pts = np.random.default_rng(0).uniform(-0.2, 0.8, size=(4000, 3))
    pts = pts[f(pts) > 0]                              # vdsl sdfs: > 0 inside; density > 0 there
    assert len(pts) > 200
    cell = np.floor((pts - lo) / h).astype(int)
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                v = np.minimum(cell + [dx, dy, dz], dims - 1)
                b = v // DSM_BLOCK
                assert mask[b[:, 0], b[:, 1], b[:, 2]].all()


def test_sparse_store_gives_the_full_store_image(monkeypatch):
    a = vdsl.render(vdsl.loads(SCENE))
    # a region of the frame (distributed tiles) reports the same sparse store
    r = renderer.render_region(vdsl.loads(SCENE), 0, 4)
    assert r.stats.dsm_bytes == a.stats.dsm_bytes and r.stats.dsm_blocks == a.stats.dsm_blocks
    monkeypatch.setattr(renderer, "dsm_blocks_needed", lambda *args: {})
    renderer._scenes.clear()
    b = vdsl.render(vdsl.loads(SCENE))
    assert np.array_equal(a.rgba, b.rgba)
    assert a.rgba[..., 3].max() > 0.1
    assert a.stats.dsm_bytes < 0.2 * b.stats.dsm_bytes        # reported by the render
    assert b.stats.dsm_bytes >= b.stats.dsm_dense_bytes       # all blocks: >= dense


def test_lookups_half_a_step_from_positive_density_find_allocated_blocks():
    """Linear and sampled transmittance light a step's midpoint where the step's mean density
    is positive: up to half a step from any positive density. With a step of 0.9 against a 0.02
    DSM voxel (22 voxels, beyond the one-block dilation) those lookups must still find their
    cell's vertices allocated (a review counterexample: 2,765 of 20,000 such lookups read an
    unallocated block at step 1.2 before the interval box was widened by half a step)."""
    src = SCENE.replace("step = 0.02", "step = 0.9").replace("voxel = 0.05", "voxel = 0.02")
    prog = vdsl.loads(src)
    camera, vols, lights, settings = renderer.scene_objects(prog)
    params, _ = M.make_params(camera, vols, lights, settings)
    mask = renderer.dsm_blocks_needed(prog, vols, params)[0]
    assert mask.sum() < 0.5 * mask.size
    dims = np.array(params.dsm_dims[0][:3])
    lo, h = np.array(params.dsm_lo[0][:3]), params.dsm_voxel[0]
    rng = np.random.default_rng(1)
    f = prog.field("ball", backend="numpy")
    pts = rng.uniform(-0.1, 0.7, size=(20000, 3))
    pts = pts[f(pts) > 0]
    u = rng.normal(size=pts.shape)
    u *= (0.45 * rng.uniform(0, 1, size=(len(pts), 1))) / np.linalg.norm(u, axis=1, keepdims=True)
    q = pts + u
    q = q[np.all((q > -2) & (q < 2), axis=1)]
    cell = np.clip(np.floor((q - lo) / h).astype(int), 0, dims - 2)
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                b = (cell + [dx, dy, dz]) // DSM_BLOCK
                assert mask[b[:, 0], b[:, 1], b[:, 2]].all()

