"""`vdslc export` and Program.export_vdb: stamped fields written as their grids, other fields
stamped for export, sdfs as narrow-band level sets (VDB sign), vectors as Vec3S grids; what
OpenVDB reads back equals the closed forms at its own voxel positions."""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

import vdsl
from vdsl.cli.main import main
from vdsl.core.errors import VolError
from vdsl.formats import vdb as V

from ._openvdb import VDB_PRINT, dump, needs_openvdb

SCRIPT = """
scalar d = max(0, 1 - dot(x, x) / 0.5)
scalar st = stamp(d, grid = sparse(voxel = 0.1), bounds = aabb((-1, -1, -1), (1, 1, 1)))
sdf ball = sphere(radius = 0.6, center = (0.1, 0, 0))
vector w = x
scalar wild = x.x
matrix m = outer(x, x)
volume v { density = d; bounds = aabb((-0.8, -0.8, -0.8), (0.8, 0.8, 0.8)) }
"""


@pytest.fixture(scope="module")
def script(tmp_path_factory):
    p = tmp_path_factory.mktemp("export") / "s.vol"
    p.write_text(SCRIPT)
    return p


def _world(info, ijk):
    return np.asarray(info["world0"]) + np.asarray(ijk, float) * np.asarray(info["voxel"])


def test_default_fields_and_python_call(script, tmp_path):
    prog = vdsl.load(script)
    out = tmp_path / "a.vdb"
    assert prog.export_vdb(out) == ["st", "d"]      # the stamped field, the volume's density
    st, d = V.read_vdb(out)
    assert st.name == "st" and st.grid_class == V.FOG and st.voxel_size == (0.1,) * 3
    assert d.voxel_size == (0.05,) * 3              # stamped for export: stamp()'s voxel
    # d was stamped over the volume's bounds: its voxels lie in them
    lo, hi = d.active_bbox()
    assert np.all(d.index_to_world(lo) > -0.8) and np.all(d.index_to_world(hi) < 0.8)
    assert st.metadata["vdsl_field"] == "st" and st.metadata["vdsl_script"] == "s.vol"


@needs_openvdb
def test_openvdb_reads_the_closed_forms(script, tmp_path):
    out = tmp_path / "b.vdb"
    rc = main(["export", str(script), "-o", str(out), "--field", "st", "--field", "ball",
               "--compression", "zip"])
    assert rc == 0
    info, ref = dump(out, tmp_path / "b.npz")
    # the stamped grid: every active voxel holds d at its centre, d > 0 there
    p = _world(info["st"], ref["st/ijk"])
    np.testing.assert_allclose(ref["st/val"], np.maximum(0, 1 - np.sum(p * p, 1) / 0.5), atol=1e-6)
    assert len(p) == np.sum(1 - np.sum(_grid_centres(0.1) ** 2, 1) / 0.5 > 0)
    # the level set: VDB sign (negative inside), band = 3 voxels, every active |d| < band
    b = info["ball"]
    assert b["cls"] == "level set" and b["background"] == pytest.approx(0.15)
    p = _world(b, ref["ball/ijk"])
    dist = np.linalg.norm(p - [0.1, 0, 0], axis=1) - 0.6
    np.testing.assert_allclose(ref["ball/val"], dist, atol=2e-6)
    assert np.all(np.abs(dist) < 0.15 + 1e-6) and len(dist) > 1000
    # the vector field x, stamped over the given box: each voxel holds its own centre
    out = tmp_path / "w.vdb"
    assert main(["export", str(script), "-o", str(out), "--field", "w", "--voxel", "0.1",
                 "--bounds", "(-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)"]) == 0
    info, ref = dump(out, tmp_path / "w.npz")
    w = info["w"]
    assert w["type"] == "vec3s"
    np.testing.assert_allclose(ref["w/val"], _world(w, ref["w/ijk"]), atol=1e-6)
    assert len(ref["w/ijk"]) == 10 ** 3              # every voxel: no centre is (0, 0, 0)


def _grid_centres(vox):
    n = int(round(2 / vox))
    i = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return -1 + (i + 0.5) * vox


@pytest.mark.skipif(VDB_PRINT is None, reason="OpenVDB's vdb_print is absent")
def test_vdb_print_lists_the_exported_grids(script, tmp_path):
    out = tmp_path / "c.vdb"
    assert main(["export", str(script), "-o", str(out), "--field", "ball", "--voxel", "0.1",
                 "--bounds=-1,-1,-1,1,1,1"]) == 0
    text = subprocess.run([VDB_PRINT, "-l", "-m", str(out)], capture_output=True,
                          text=True).stdout
    assert "Name: ball" in text and "class: level set" in text and "Background value: 0.3" in text
    assert "creator: vdsl" in text and "vdsl_kind: sdf" in text


def test_export_errors(script, tmp_path, capsys):
    out = tmp_path / "e.vdb"
    assert main(["export", str(script), "-o", str(out), "--field", "bal"]) == 1
    assert "no field named 'bal'; did you mean 'ball'?" in capsys.readouterr().err
    assert main(["export", str(script), "-o", str(out), "--field", "wild"]) == 1
    assert "give --bounds" in capsys.readouterr().err
    assert main(["export", str(script), "-o", str(out), "--field", "m"]) == 1
    assert "is a matrix" in capsys.readouterr().err
    assert not out.exists()
    prog = vdsl.load(script)
    with pytest.raises(VolError, match="voxel size must be > 0"):
        prog.export_vdb(out, ["d"], voxel=-1)
