"""Gridded fields whose grid ids are past any small fixed table: the C library's grid table
holds every grid the process has registered (gridref.C_HELPER's vdsl_bind_grids). A worker
that had stamped 64 grids before once read past a 64-entry table and crashed."""
import numpy as np

import vdsl
from vdsl.ir import gridref
from vdsl.runtime.grid import Grid

SCRIPT = """
scalar ball = 1 - length(x)
scalar g    = stamp(ball, grid = dense(voxel = 0.1), bounds = aabb((-1, -1, -1), (1, 1, 1)))
"""


def test_a_grid_id_past_64_reads_its_own_grid():
    while len(gridref._grids) < 100:       # other grids of this process first
        gridref.register(Grid((8, 8, 8), "dense", voxel_size=0.1))
    prog = vdsl.loads(SCRIPT)
    pts = np.random.default_rng(3).uniform(-0.8, 0.8, (200, 3))
    ref = np.asarray(prog.field("g", "numpy")(pts)).ravel()
    got = np.asarray(prog.field("g", "c")(pts)).ravel()
    (gid,) = {n.attr[0] for n in _gridsamples(prog)}
    assert gid >= 100
    np.testing.assert_allclose(got, ref, atol=1e-5)
    np.testing.assert_allclose(ref, 1 - np.linalg.norm(pts, axis=1), atol=0.02)   # trilinear


def _gridsamples(prog):
    from vdsl.ir.node import topo_order
    return [n for n in topo_order(list(prog.ir("g").value)) if n.op == "gridsample"]
