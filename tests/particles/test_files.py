"""Particle files: PLY from an independent writer (plyfile), CSV, npz round trips; malformed
files give FILE:LINE:COL errors at the script's read(...) call."""
from __future__ import annotations

import numpy as np
import pytest

import vdsl

plyfile = pytest.importorskip("plyfile")


def _table(n=50, seed=1):
    rng = np.random.default_rng(seed)
    return {"pos": rng.normal(size=(n, 3)).astype(np.float32), "pscale": rng.random(n).astype(np.float32),
            "rgb": rng.integers(0, 256, size=(n, 3)).astype(np.uint8),
            "v": rng.normal(size=(n, 3)).astype(np.float32), "age": rng.random(n),
            "id": rng.permutation(n).astype(np.int32) + 100, "heat": rng.random(n)}


def _write_ply(path, t, text=False, byte_order="<", faces=False):
    n = len(t["pscale"])
    dt = [("x", "f4"), ("y", "f4"), ("z", "f4"), ("pscale", "f4"), ("red", "u1"), ("green", "u1"),
          ("blue", "u1"), ("vx", "f4"), ("vy", "f4"), ("vz", "f4"), ("age", "f8"), ("id", "i4"),
          ("heat", "f8")]
    a = np.empty(n, dtype=dt)
    for j, c in enumerate("xyz"):
        a[c] = t["pos"][:, j]
        a["v" + c] = t["v"][:, j]
    for j, c in enumerate(("red", "green", "blue")):
        a[c] = t["rgb"][:, j]
    for c in ("pscale", "age", "id", "heat"):
        a[c] = t[c]
    els = [plyfile.PlyElement.describe(a, "vertex")]
    if faces:     # a face element before the vertices: readers must step over its lists
        f = np.empty(2, dtype=[("vertex_indices", "O")])
        f["vertex_indices"] = [np.array([0, 1, 2], dtype=np.int32), np.array([1, 2, 3, 4], dtype=np.int32)]
        els = [plyfile.PlyElement.describe(f, "face")] + els
    plyfile.PlyData(els, text=text, byte_order=byte_order).write(str(path))


def _load(tmp_path, fname, **kw):
    (tmp_path / "s.vol").write_text(f'particles guides = read("{fname}")\n')
    return vdsl.load(tmp_path / "s.vol", **kw)


@pytest.mark.parametrize("text,order,faces", [(True, "=", False), (False, "<", False),
                                              (False, ">", True), (True, "=", True)])
def test_ply_round_trip(tmp_path, text, order, faces):
    t = _table()
    _write_ply(tmp_path / "g.ply", t, text=text, byte_order=order, faces=faces)
    p = _load(tmp_path, "g.ply").particles("guides")
    assert np.array_equal(p["position"], t["pos"].astype(np.float64))
    assert np.array_equal(p["radius"], t["pscale"].astype(np.float64))
    assert np.allclose(p["color"], t["rgb"] / 255.0)
    assert np.array_equal(p["velocity"], t["v"].astype(np.float64))
    assert np.array_equal(p["id"], t["id"].astype(np.int64)) and p["id"].dtype == np.int64
    assert np.allclose(p["age"], t["age"], rtol=0, atol=1e-15 if not text else 1e-6)
    assert np.allclose(p["heat"], t["heat"], rtol=0, atol=1e-15 if not text else 1e-6)


def test_csv_and_npz_round_trip(tmp_path):
    t = _table()
    hdr = "P[x],P[y],P[z],radius,Cd[r],Cd[g],Cd[b],id,heat"
    rows = [",".join(repr(float(v)) for v in (*t["pos"][i], t["pscale"][i], *(t["rgb"][i] / 255),
                                              t["id"][i], t["heat"][i])) for i in range(50)]
    (tmp_path / "g.csv").write_text("# exported\n" + hdr + "\n" + "\n".join(rows) + "\n")
    p = _load(tmp_path, "g.csv").particles("guides")
    assert np.array_equal(p["position"], t["pos"].astype(np.float64))
    assert np.allclose(p["color"], t["rgb"] / 255.0) and np.array_equal(p["heat"], t["heat"])
    assert np.array_equal(p["velocity"], np.zeros((50, 3)))           # defaults
    np.savez(tmp_path / "g.npz", position=t["pos"], radius=t["pscale"], id=t["id"], normal=t["v"])
    q = _load(tmp_path, "g.npz").particles("guides")
    assert np.array_equal(q["position"], p["position"]) and np.array_equal(q["normal"], t["v"].astype(float))
    assert np.array_equal(q["id"], t["id"])


def test_python_arrays_and_old_keyword_use():
    pos = np.arange(12.0).reshape(4, 3)
    prog = vdsl.loads("particles g = external()", particles={"g": {"position": pos, "radius": [1, 2, 3, 4]}})
    out = prog.particles("g")
    assert np.array_equal(out["position"], pos) and np.array_equal(out["radius"], [1, 2, 3, 4])
    assert np.array_equal(out["id"], np.arange(4))
    out["position"][:] = 0                                # a copy: the program is not changed
    assert np.array_equal(prog.particles("g")["position"], pos)
    # a param named 'particles' still takes a number, as before the keyword existed
    prog = vdsl.loads("param particles = 1\nscalar f = particles * x.x", particles=3)
    assert prog.params["particles"] == 3.0
    with pytest.raises(vdsl.VolError, match="external\\(\\) needs its arrays"):
        vdsl.loads("particles g = external()")
    with pytest.raises(vdsl.VolError, match="'h' is not declared"):
        vdsl.loads("particles g = external()", particles={"g": {"position": pos}, "h": {"position": pos}})


BAD = {
    "missing_position.csv": ("a,b,c\n1,2,3\n", "no position: expected properties x, y, z"),
    "ragged.csv": ("x,y,z\n1,2,3\n4,5\n", "line 3 has 2 values; the header has 3 columns"),
    "nan.csv": ("x,y,z\n1,2,3\nnan,5,6\n", "the position of point 1 is (nan, 5.0, 6.0)"),
    "word.csv": ("x,y,z\n1,2,abc\n", "line 2, column 'z': 'abc' is not a number"),
    "ragged.ply": ("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                   "property float z\nend_header\n1 2 3\n4 5\n", "line 9 has 2 values; the header declares 3"),
    "type.ply": ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float128 y\n"
                 "property float z\nend_header\n1 2 3\n", "header line 5: property 'y' has unknown type 'float128'"),
    "nopos.ply": ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float a\nend_header\n1\n",
                  "no position"),
    "short.ply": ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                  "property float z\nend_header\n1 2 3\n", "the file ends after 1 of 3 'vertex' lines"),
}


@pytest.mark.parametrize("fname", sorted(BAD))
def test_malformed_files_are_located_errors(tmp_path, fname):
    text, why = BAD[fname]
    (tmp_path / fname).write_text(text)
    (tmp_path / "s.vol").write_text(f'sdf ball = sphere(radius = 1)\nparticles guides = read("{fname}")\n')
    with pytest.raises(vdsl.VolError) as ei:
        vdsl.load(tmp_path / "s.vol")
    msg = str(ei.value)
    assert msg.startswith(f"{tmp_path / 's.vol'}:2:20: error: ")     # the read(...) call
    assert why in msg and fname in msg


def test_truncated_binary_ply(tmp_path):
    t = _table(20)
    _write_ply(tmp_path / "g.ply", t)
    data = (tmp_path / "g.ply").read_bytes()
    (tmp_path / "g.ply").write_bytes(data[:-7])
    with pytest.raises(vdsl.VolError, match=r"s.vol:1:20: error: .*g.ply: the file is truncated"):
        _load(tmp_path, "g.ply")
    (tmp_path / "nan.ply").write_bytes(data.replace(t["pos"][3].tobytes()[:4], np.float32(np.nan).tobytes()))
    with pytest.raises(vdsl.VolError, match="the position of point 3 is"):
        _load(tmp_path, "nan.ply")


def test_missing_file_and_unknown_extension(tmp_path):
    with pytest.raises(vdsl.VolError, match=r"1:20: error: cannot read .*nothere.ply"):
        _load(tmp_path, "nothere.ply")
    (tmp_path / "g.txt").write_text("x")
    with pytest.raises(vdsl.VolError, match="unknown particle file type '.txt'"):
        _load(tmp_path, "g.txt")


def test_example_guides_file_reads():
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    prog = vdsl.loads('particles guides = read("examples/data/guides.ply")\n'
                      'particles kids = children(guides, count = 100, method = sphere_fill(), '
                      'radius = 0.3 * radius / pow(count, 1/3))', base_dir=root)
    g = prog.particles("guides")
    assert len(prog.particles("kids")["position"]) == 4000
    assert len(g["position"]) == 40 and np.all(np.isfinite(g["position"]))
