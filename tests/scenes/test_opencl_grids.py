"""Scenes whose volumes read stamped grids, rendered by the OpenCL marcher.

The marcher's kernels take one scene-data buffer; the scene prelude packs every grid it reads
into it (vdsl/ir/gridref.cl_layout) and its field functions point into it at offsets fixed when
the prelude is generated. Checked against the C marcher (whose fields reach the same grids
through the grid runtime) within the C-vs-OpenCL tolerance of tests/runtime/test_march.py, and
against a closed form."""
import math
from pathlib import Path

import numpy as np
import pytest

import vdsl
from vdsl.ir import gridref
from vdsl.rendering.frame import compile_scene

ROOT = Path(__file__).resolve().parents[2]
CL_TOL = 2e-4   # absolute, as tests/runtime/test_march.py (float32, different compilers / FMA)
BOX = "bounds = aabb((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5))"

# Two different grids (dense and sparse, of different sizes): the left volume reads one, the
# right one reads both in its density and the sparse one's values and FD gradient (gridgrad)
# in its colour, so a wrong offset into the scene buffer reads the wrong grid's bytes; a DSM
# light runs the build kernels with the scene buffer too.
TWO_GRIDS = f"""
scalar a = stamp(ramp(sphere(radius = 0.4), 0, 0.1), grid = dense(voxel = 0.05), {BOX})
scalar b = stamp(0.3 + 0.25 * sin(4 * x.x) * cos(3 * x.y), grid = sparse(voxel = 0.04, block = 4),
                 {BOX}, interp = 3)
scalar bt = translate(b, (0.6, 0, 0))
volume left {{ density = translate(a, (-0.6, 0, 0)); color = rgb(1, 0.5, 0.3)
               bounds = aabb((-1.1, -0.5, -0.5), (-0.1, 0.5, 0.5)) }}
volume right {{ density = translate(2 * a * b + b, (0.6, 0, 0))
                color = rgb(0.4, 0.7, 0.9) * (0.5 + bt) + rgb(0.3, 0.2, 0.1) * abs(grad(bt).x)
                bounds = aabb((0.1, -0.5, -0.5), (1.1, 0.5, 0.5)) }}
light key {{ position = (2, 3, 4); color = rgb(1, 1, 1) * 8; shadow = dsm(voxel = 0.1) }}
light fill {{ position = (-3, 1, 2); color = rgb(1, 1, 1) * 3; shadow = march }}
camera c {{ eye = (0, 0.3, 3); look_at = (0, 0, 0); fov = 45 deg }}
render {{ width = 20; height = 12; step = 0.02; kappa = 4; phase = hg(0.3); transmittance = linear }}
"""

# A constant density rho stamped into a dense grid over the unit cube, seen along z through
# its centre. Samples sit at cell centres and the boundary reads the background 0, so along
# the ray the trilinear density is rho except over the outer half cell at each face, where it
# falls linearly from rho to rho / 2: the optical depth is kappa * rho * (1 - h / 4).
RHO, H, KAPPA = 0.5, 0.05, 2.0
SLAB = f"""
scalar g = stamp({RHO} + 0 * x.x, grid = dense(voxel = {H}), {BOX})
volume v {{ density = g; emission = rgb(1, 1, 1); {BOX} }}
camera c {{ eye = (0, 0, 3); look_at = (0, 0, 0); fov = 10 deg }}
render {{ width = 9; height = 9; step = 0.005; kappa = {KAPPA}; transmittance = linear }}
"""


def _both(prog, **kw):
    c = vdsl.render(prog, backend="c", **kw).rgba
    cl = vdsl.render(prog, backend="opencl", **kw).rgba
    assert np.all(np.isfinite(cl))
    return c, cl


def test_the_stamped_example_renders_on_opencl_as_on_c():
    c, cl = _both(vdsl.load(ROOT / "examples" / "stamped.vol"), width=32, height=18)
    assert c[..., 3].max() > 0.5 and c[..., :3].max() > 0.05     # the terrain is seen, and lit
    assert np.abs(c - cl).max() < CL_TOL


def test_two_grids_reach_their_own_volumes():
    prog = vdsl.loads(TWO_GRIDS)
    c, cl = _both(prog)
    W = c.shape[1]
    for half in (c[:, : W // 2], c[:, W // 2:]):                  # both volumes are seen
        assert half[..., 3].max() > 0.3
    assert np.abs(c - cl).max() < CL_TOL
    # the scene buffer holds both grids, each once, each array 16-byte aligned
    scene, _ = compile_scene(prog, "opencl")
    offsets, total = gridref.cl_layout(list(_scene_grids(scene.source)))
    # (the empty-space grids of scene/skipping.py follow them: past `total`)
    assert len(offsets) == 2 and scene.scene_data.nbytes >= total
    assert all(o % gridref.SCENE_ALIGN == 0 for offs in offsets.values() for o in offs)
    # uploaded once: the read-only buffer's device copy is kept for the next render
    assert not scene.scene_data.flags.writeable and scene._scene_kept[0] is scene.scene_data


def _scene_grids(source: str):
    """The grid ids whose pointers the prelude declares."""
    import re
    return sorted({int(g) for g in re.findall(r"vdsl_g(\d+)_h =", source)})


def test_packed_buffer_holds_each_grids_arrays_at_their_offsets():
    prog = vdsl.loads(TWO_GRIDS)
    scene, _ = compile_scene(prog, "opencl")
    raw = scene.scene_data.view(np.uint8)
    gids = list(_scene_grids(scene.source))
    offsets, _ = gridref.cl_layout(gids)
    for g in gids:
        for at, a in zip(offsets[g], gridref.cl_arrays(g)):
            assert np.array_equal(raw[at:at + a.nbytes], a.view(np.uint8).ravel())
        # and the prelude spells the same offsets
        for decl in gridref.cl_scene_pointers(g, offsets[g]):
            assert decl in scene.source


def test_a_stamped_slab_has_the_closed_form_optical_depth():
    c, cl = _both(vdsl.loads(SLAB))
    want = 1 - math.exp(-KAPPA * RHO * (1 - H / 4))
    assert abs(cl[4, 4, 3] - want) < 2e-4          # the h/4 term alone is 4.6e-3 here
    assert np.abs(c - cl).max() < CL_TOL


def test_float64_scene_reads_the_float32_grid():
    prog = vdsl.loads(TWO_GRIDS)
    c, cl = _both(prog, width=10, height=6, precision="float64")
    assert c[..., 3].max() > 0.3
    assert np.abs(c - cl).max() < CL_TOL


def test_a_scene_without_grids_has_no_scene_data():
    from vdsl.scene.skipping import with_skipping   # skipping's grids would be scene data
    prog = with_skipping(vdsl.load(ROOT / "examples" / "sphere.vol"), False)
    scene, _ = compile_scene(prog, "opencl")
    assert getattr(scene, "scene_data", None) is None
