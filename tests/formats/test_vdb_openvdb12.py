"""A file written by OpenVDB 12 (the module inside Blender's bpy package; Blosc, as Houdini and
Blender write by default) read voxel for voxel against the closed forms it was written from
(benchmarks/interop/openvdb12_fixture.py made tests/formats/data/openvdb12.vdb)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import vdsl
from vdsl.formats import vdb as V

FILE = Path(__file__).parent / "data" / "openvdb12.vdb"
LO, SHAPE = (-5, 3, 7), (12, 10, 9)          # the fixture's fog region, index space


def closed_form(i, j, k):
    return (np.sin(0.3 * i) + np.cos(0.2 * j) * (k / 30.0) + 1.5).astype(np.float32)


@pytest.fixture(scope="module")
def grids():
    return {g.name: g for g in V.read_vdb(FILE)}


def _active(g):
    """(ijk of every active voxel, its value) of a grid's leaves."""
    leaf, n = np.nonzero(g.active)
    ijk = g.origins[leaf] + np.stack([n >> 6, (n >> 3) & 7, n & 7], -1)
    return ijk, g.values[leaf, n]


def test_the_header_is_openvdb_12_with_blosc():
    h = V.read_vdb_header(FILE)
    assert h["library"][0] == 12
    assert [g["name"] for g in h["grids"]] == ["density", "half", "vel", "surface"]
    assert all("blosc" in g["metadata"]["file_compression"] for g in h["grids"])


@pytest.mark.parametrize("name, tol", [("density", 0.0), ("half", 2.0 ** -11)])
def test_fog_values_are_the_closed_form(grids, name, tol):
    g = grids[name]
    ijk, got = _active(g)
    assert len(ijk) == np.prod(SHAPE)                              # every voxel, nothing else
    assert (ijk.min(0) == LO).all() and (ijk.max(0) == np.add(LO, SHAPE) - 1).all()
    want = closed_form(*ijk.T)
    np.testing.assert_allclose(got, want, rtol=tol, atol=0)       # half: one rounding to 11 bits
    assert g.half == (name == "half")
    assert g.voxel_size == ((0.05,) * 3 if name == "density" else (1.0,) * 3)


def test_vec3_grid_and_its_translation(grids):
    g = grids["vel"]
    ijk, got = _active(g)
    assert len(ijk) == 6 ** 3 - 1          # copyFromArray leaves the one zero vector, (0,0,0), inactive
    assert ((ijk >= 0) & (ijk < 6)).all() and not (ijk == 0).all(axis=1).any()
    want = np.stack([ijk[:, 0], 2 * ijk[:, 1], -ijk[:, 2]], -1).astype(np.float32) / 10
    np.testing.assert_array_equal(got, want)
    np.testing.assert_allclose(g.voxel_size, (0.1,) * 3)
    np.testing.assert_allclose(g.translation, (0.5, -0.25, 2.0))
    np.testing.assert_allclose(g.index_to_world([[1, 2, 3]]), [[0.6, -0.05, 2.3]], atol=1e-12)


def test_level_set_is_a_signed_distance_with_vdsl_sign():
    """OpenVDB's level-set sphere (negative inside) read by vdb(...) as an sdf: positive
    inside, r - |x - c| at the voxel centres of the narrow band."""
    g = {x.name: x for x in V.read_vdb(FILE)}["surface"]
    assert g.grid_class == "level set"
    ijk, raw = _active(g)
    world = np.asarray(g.index_to_world(ijk), float)
    exact = np.linalg.norm(world - (0.1, 0, 0), axis=1) - 0.5       # OpenVDB's sign
    np.testing.assert_allclose(raw, exact, atol=1e-6)
    prog = vdsl.loads(f'sdf s = vdb("{FILE}", grid = "surface")\n')
    inner = np.abs(exact) < 2 * 0.05                                  # well inside the band
    got = prog.field("s", "numpy")(world[inner])
    np.testing.assert_allclose(np.asarray(got).ravel(), -exact[inner], atol=1e-6)
