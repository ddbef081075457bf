"""vdsl's VDB reader and writer against OpenVDB 10 (Debian's pyopenvdb, vdb_tool, vdb_print):
files OpenVDB writes — fog and level set, uncompressed, active-mask, zip, Blosc, half floats,
several grids, a vec3 grid, a translated transform — read by vdsl voxel for voxel, and files
vdsl writes read back by OpenVDB voxel for voxel."""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

from vdsl.formats import vdb as V
from vdsl.runtime.vdbgrid import grids_from_vdb, vdb_from_grids

from ._openvdb import (VDB_PRINT, VDB_TOOL, WRITE, dump, needs_openvdb, ours_active, run,
                       sorted_ref, vdb_tool)

pytestmark = needs_openvdb


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("openvdb")
    run(WRITE, d)
    if VDB_TOOL:   # the same grids at every compression OpenVDB's tool offers
        for codec in ("none", "active", "zip"):
            vdb_tool(d / "multi.vdb", d / f"multi_{codec}.vdb", codec)
    return d


@pytest.fixture(scope="module")
def truth(files):
    """OpenVDB's own view of multi.vdb (every grid)."""
    return dump(files / "multi.vdb", files / "multi.npz")


def _check_grid(vg, info, ref, exact=True):
    n = vg.name
    ijk, val = ours_active(vg)
    rijk, rval = sorted_ref(ref[n + "/ijk"], ref[n + "/val"])
    assert np.array_equal(ijk, rijk), f"{n}: active voxels differ"
    if exact:
        assert np.array_equal(val.reshape(rval.shape), rval), f"{n}: values differ"
    else:
        np.testing.assert_allclose(val.reshape(rval.shape), rval, rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(vg.background, info[n]["background"], rtol=1e-6)
    np.testing.assert_allclose(vg.voxel_size, info[n]["voxel"], rtol=1e-12)
    np.testing.assert_allclose(vg.index_to_world((0, 0, 0)), info[n]["world0"], atol=1e-12)


def test_multi_grid_file_voxel_for_voxel(files, truth):
    info, ref = truth
    grids = V.read_vdb(files / "multi.vdb")
    assert [g.name for g in grids] == ["density", "sphere", "velocity", "plain"]
    assert [g.value_type for g in grids] == ["float", "float", "vec3s", "float"]
    assert [g.grid_class for g in grids] == ["fog volume", "level set", "unknown", "unknown"]
    for g in grids:
        assert g.compression == V.COMPRESS_BLOSC | V.COMPRESS_ACTIVE_MASK   # OpenVDB's default
        _check_grid(g, info, ref)
    assert grids[2].translation == (1.0, -2.0, 3.5)
    hdr = V.read_vdb_header(files / "multi.vdb")
    assert hdr["version"] == 224 and hdr["library"] == (10, 0)
    assert hdr["metadata"]["author"] == "test" and hdr["metadata"]["frame"] == 12


@pytest.mark.skipif(VDB_TOOL is None, reason="OpenVDB's vdb_tool is absent (libopenvdb-tools)")
@pytest.mark.parametrize("codec,flags", [("none", {0}), ("active", {2}), ("zip", {2, 3})])
def test_every_compression_openvdb_writes(files, truth, codec, flags):
    info, ref = truth
    grids = V.read_vdb(files / f"multi_{codec}.vdb")
    assert {g.compression for g in grids} == flags   # zip: OpenVDB skips it on fog/level sets
    for g in grids:
        _check_grid(g, info, ref)


def test_half_floats(files):
    info, ref = dump(files / "half.vdb", files / "half.npz")
    g = V.read_vdb(files / "half.vdb", grid="half")
    assert g.half and info["half"]["half"]
    _check_grid(g, info, ref)           # OpenVDB widens the same halves: equal exactly
    full = V.read_vdb(files / "fog.vdb", grid="density")
    _, a = ours_active(full)
    _, b = ours_active(g)
    assert np.array_equal(a.astype(np.float16).astype(np.float32), b)


def test_level_set_inactive_values_and_tiles(files, truth):
    """Every voxel of a box around the sphere (inactive ones and interior tiles included)
    equals OpenVDB's dense copy, with vdsl's sign (positive inside)."""
    info, ref = truth
    vg = V.read_vdb(files / "multi.vdb", grid="sphere")
    assert vg.tiles and all(t[2] == -vg.background and not t[3] for t in vg.tiles)
    g, = grids_from_vdb(vg)
    lo = ref["sphere/dense_lo"]
    dense = ref["sphere/dense"]
    idx = np.stack(np.meshgrid(*[np.arange(s) for s in dense.shape], indexing="ij"), -1).reshape(-1, 3)
    centres = vg.index_to_world(idx + lo)
    got = g.sample(centres, interp=1)
    np.testing.assert_allclose(got, -dense.reshape(-1), atol=2e-6)
    assert got.max() > 0.2 and got.min() < -0.2 + 1e-6


def test_vec3_grid_dense_box(files, truth):
    info, ref = truth
    vg = V.read_vdb(files / "multi.vdb", grid="velocity")
    gs = grids_from_vdb(vg)
    lo, dense = ref["velocity/dense_lo"], ref["velocity/dense"]
    idx = np.stack(np.meshgrid(*[np.arange(s) for s in dense.shape[:3]], indexing="ij"), -1).reshape(-1, 3)
    for c, g in enumerate(gs):
        np.testing.assert_array_equal(g.get(idx + lo - (vg.origins.min(axis=0))),
                                      dense[..., c].reshape(-1))


@pytest.mark.parametrize("compression", ["raw", "none", "zip", "blosc"])
def test_openvdb_reads_what_vdsl_writes(files, truth, tmp_path, compression):
    info, ref = truth
    grids = V.read_vdb(files / "multi.vdb")
    out = tmp_path / f"ours_{compression}.vdb"
    V.write_vdb(out, grids, compression=compression, metadata={"vdsl_test": 1})
    info2, ref2 = dump(out, tmp_path / "ours.npz")
    for g in grids:
        n = g.name
        for key in ("/ijk", "/val", "/dense", "/dense_lo"):
            a, b = ref[n + key], ref2[n + key]
            if key == "/ijk":
                o1, o2 = np.lexsort(a.T[::-1]), np.lexsort(b.T[::-1])
                a, b = a[o1], b[o2]
                v1, v2 = ref[n + "/val"][o1], ref2[n + "/val"][o2]
                assert np.array_equal(v1, v2), f"{n}: values"
            if key != "/val":
                assert np.array_equal(a, b), f"{n}{key}"
        assert info2[n]["cls"] == info[n]["cls"] and info2[n]["type"] == info[n]["type"]
        assert info2[n]["voxel"] == info[n]["voxel"] and info2[n]["world0"] == info[n]["world0"]
    assert info2["file"]["vdsl_test"] == 1 and info2["file"]["creator"] == "vdsl"


@pytest.mark.skipif(VDB_PRINT is None, reason="OpenVDB's vdb_print is absent (libopenvdb-tools)")
def test_vdb_print_shows_vdsl_grids(tmp_path):
    from vdsl.runtime.grid import Grid
    g = Grid((20, 20, 20), "sparse1", voxel_size=0.1, origin=(-1, -1, -1))
    g.set([[1, 2, 3], [10, 11, 12]], [0.5, 2.0])
    vg = vdb_from_grids([g], "density", metadata={"vdsl_script": "x.vol"})
    V.write_vdb(tmp_path / "d.vdb", [vg])
    out = subprocess.run([VDB_PRINT, "-l", "-m", str(tmp_path / "d.vdb")], capture_output=True,
                         text=True).stdout
    assert "Name: density" in out and "Tree_float_5_4_3" in out
    assert "Number of active voxels:       2" in out
    assert "class: fog volume" in out and "vdsl_script: x.vol" in out
    assert "[1, 2, 3] -> [10, 11, 12]" in out
    assert "voxel size: 0.1" in out


def test_level_set_written_by_vdsl_is_a_level_set_to_openvdb(tmp_path):
    """A vdsl sdf grid (positive inside) becomes a narrow-band level set OpenVDB agrees with:
    negative inside (tiles included), |d| < band active, background = the band."""
    from vdsl.runtime.grid import Grid
    n, vs = 40, 0.05
    g = Grid((n, n, n), "sparse1", voxel_size=vs, origin=(-1, -1, -1))
    ijk = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    p = -1 + (ijk + 0.5) * vs
    sdf = 0.6 - np.linalg.norm(p, axis=1)        # vdsl sign: positive inside
    g.set(ijk, sdf)
    vg = vdb_from_grids([g], "ball", level_set=True, half_width=3)
    V.write_vdb(tmp_path / "ls.vdb", [vg])
    info, ref = dump(tmp_path / "ls.vdb", tmp_path / "ls.npz")
    assert info["ball"]["cls"] == "level set"
    assert info["ball"]["background"] == pytest.approx(3 * vs)
    rijk = ref["ball/ijk"]
    d = 0.6 - np.linalg.norm(-1 + (rijk + 0.5) * vs, axis=1)
    assert np.all(np.abs(d) < 3 * vs + 1e-6)
    np.testing.assert_allclose(ref["ball/val"], -d, atol=1e-6)
    # every voxel OpenVDB sees in the box: the band-clamped VDB-sign distance
    lo, dense = ref["ball/dense_lo"], ref["ball/dense"]
    idx = np.stack(np.meshgrid(*[np.arange(s) for s in dense.shape], indexing="ij"), -1).reshape(-1, 3) + lo
    inbox = np.all((idx >= 0) & (idx < n), axis=1)
    dd = 0.6 - np.linalg.norm(-1 + (idx + 0.5) * vs, axis=1)
    want = np.clip(-dd, -3 * vs, 3 * vs)
    np.testing.assert_allclose(dense.reshape(-1)[inbox], want[inbox], atol=1e-6)
    assert (dense.reshape(-1)[inbox] < 0).sum() > 1000     # interior read as inside


@pytest.mark.skipif(VDB_TOOL is None, reason="OpenVDB's vdb_tool is absent (libopenvdb-tools)")
def test_stream_without_grid_offsets(files, truth, tmp_path):
    """OpenVDB's io::Stream (what `vdb_tool ... -write stdout.vdb` writes) has no grid offsets:
    grids are read in sequence."""
    out = tmp_path / "stream.vdb"
    with open(out, "wb") as f:
        subprocess.run([VDB_TOOL, "-read", str(files / "multi.vdb"), "-write", "stdout.vdb"],
                       stdout=f, stderr=subprocess.DEVNULL, check=True)
    info, ref = truth
    assert sorted(V.grid_names(out)) == ["density", "plain", "sphere", "velocity"]
    for g in V.read_vdb(out):
        _check_grid(g, info, ref)
    assert V.read_vdb(out, grid="sphere").grid_class == "level set"
