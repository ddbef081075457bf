"""VdbGrid <-> vdsl Grid (vdsl/runtime/vdbgrid.py): every grid kind and block size holds the
VDB grid's voxels at vdsl index n - lo, sampling at VDB voxel centres gives the stored values,
and the way back gives the same leaves, masks and values."""
from __future__ import annotations

import numpy as np
import pytest

from vdsl.formats import vdb as V
from vdsl.runtime.grid import Grid
from vdsl.runtime.vdbgrid import grids_from_vdb, vdb_from_grids

LOCAL = np.stack(np.meshgrid(*[np.arange(8)] * 3, indexing="ij"), -1).reshape(512, 3)


def _fog():
    rng = np.random.default_rng(5)
    origins = np.unique(rng.integers(-4, 4, (20, 3)) * 8, axis=0).astype(np.int32)
    active = rng.random((len(origins), 512)) < 0.3
    values = np.where(active, rng.random((len(origins), 512)) + 0.5, 0).astype(np.float32)
    return V.VdbGrid("d", origins, values, active, voxel_size=(0.1, 0.2, 0.1),
                     translation=(0.5, -1.0, 2.0))


def _voxels(vg):
    li, vi = np.nonzero(vg.active)
    ijk = vg.origins[li].astype(np.int64) + LOCAL[vi]
    return ijk, vg.values[li, vi]


@pytest.mark.parametrize("kind,block", [("sparse1", 8), ("sparse2", 8), ("dense", 8),
                                        ("sparse1", 4), ("sparse1", 16)])
def test_grids_hold_the_voxels(kind, block):
    vg = _fog()
    g, = grids_from_vdb(vg, kind, block=block)
    ijk, val = _voxels(vg)
    lo = vg.origins.min(axis=0)
    np.testing.assert_array_equal(g.get(ijk - lo), val)
    # sampled at the VDB voxel centres (world): the same values
    np.testing.assert_allclose(g.sample(vg.index_to_world(ijk)), val, atol=1e-5)   # float32 positions
    back = vdb_from_grids([g], "d")
    assert back.translation == pytest.approx(vg.index_to_world(lo))   # VDB index n - lo
    bijk, bval = _voxels(back)
    o1, o2 = np.lexsort((ijk - lo).T[::-1]), np.lexsort(bijk.T[::-1])
    np.testing.assert_array_equal(bijk[o2], (ijk - lo)[o1])
    np.testing.assert_array_equal(bval[o2], val[o1])


def test_level_set_round_trip_keeps_the_sign_and_the_interior():
    n, vs = 48, 0.05
    g = Grid((n, n, n), "sparse1", voxel_size=vs, origin=(-1.2, -1.2, -1.2))
    ijk = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    p = -1.2 + (ijk + 0.5) * vs
    d = 0.8 - np.linalg.norm(p, axis=1)                # vdsl sign: positive inside
    g.set(ijk, d)
    vg = vdb_from_grids([g], "ball", level_set=True, half_width=2.5)
    band = 2.5 * vs
    assert vg.grid_class == V.LEVEL_SET and vg.background == pytest.approx(band)
    assert vg.tiles and all(t[1] == 3 and t[2] == pytest.approx(-band) for t in vg.tiles)
    gi, = grids_from_vdb(vg)
    lo = vg.origins.min(axis=0)                        # the leaves' box starts there
    back = gi.get(ijk - lo)
    want = np.clip(d, -band, band)
    inside = np.all((ijk - lo >= 0) & (ijk - lo < np.asarray(gi.shape)), axis=1)
    assert inside.sum() > 0.5 * len(ijk)
    np.testing.assert_allclose(back[inside], want[inside], atol=1e-6)
    assert (back[inside] == band).sum() > 1000           # the interior tiles: inside
