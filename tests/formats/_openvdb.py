"""OpenVDB as the peer of vdsl's VDB reader and writer: Debian's OpenVDB 10 (the SYSTEM
python's `pyopenvdb`, `vdb_print`, `vdb_tool`), run in subprocesses. Tests skip with the reason
when it is absent (the Makefile installs python3-openvdb and libopenvdb-tools)."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SYSTEM_PYTHON = "/usr/bin/python3"


def _probe() -> str | None:
    if not Path(SYSTEM_PYTHON).exists():
        return f"{SYSTEM_PYTHON} is absent"
    r = subprocess.run([SYSTEM_PYTHON, "-c", "import pyopenvdb, numpy"], capture_output=True)
    if r.returncode:
        return ("OpenVDB's Python module is absent (apt-get install python3-openvdb; "
                "`import pyopenvdb` in /usr/bin/python3 failed)")
    return None


_REASON = _probe()
needs_openvdb = pytest.mark.skipif(_REASON is not None, reason=_REASON or "")
VDB_TOOL = shutil.which("vdb_tool")
VDB_PRINT = shutil.which("vdb_print")


def run(script: str, *args, env=None) -> str:
    """Run `script` with the system python (pyopenvdb), returning stdout; fail on error."""
    r = subprocess.run([SYSTEM_PYTHON, "-c", script, *map(str, args)], capture_output=True,
                       text=True, env=env)
    if r.returncode:
        raise AssertionError(f"OpenVDB script failed:\n{r.stderr[-3000:]}")
    return r.stdout


# Writes the test files with OpenVDB: argv[1] = folder.
WRITE = r'''
import sys, numpy as np, pyopenvdb as vdb
d = sys.argv[1]
rng = np.random.default_rng(7)
def fog(name, n, cls=vdb.GridClass.FOG_VOLUME):
    g = vdb.FloatGrid(); g.name = name; g.gridClass = cls
    a = g.getAccessor()
    for _ in range(n):
        i, j, k = (int(v) for v in rng.integers(-70, 60, 3))
        a.setValueOn((i, j, k), float(rng.random()) + 0.01)
    return g
f = fog("density", 1500)
f.transform = vdb.createLinearTransform(voxelSize=0.05)
ls = vdb.createLevelSetSphere(radius=2.0, center=(0.3, -0.2, 0.1), voxelSize=0.1, halfWidth=3.0)
ls.name = "sphere"
v = vdb.Vec3SGrid(); v.name = "velocity"
a = v.getAccessor()
for _ in range(400):
    i, j, k = (int(x) for x in rng.integers(-20, 20, 3))
    a.setValueOn((i, j, k), tuple(float(x) - 0.5 for x in rng.random(3)))
t = vdb.createLinearTransform(voxelSize=0.25); t.translate((1.0, -2.0, 3.5)); v.transform = t
u = fog("plain", 600, vdb.GridClass.UNKNOWN)       # zip is used on grids of no class only
u.transform = vdb.createLinearTransform(voxelSize=0.5)
vdb.write(d + "/fog.vdb", grids=[f])
vdb.write(d + "/sphere.vdb", grids=[ls])
vdb.write(d + "/multi.vdb", grids=[f, ls, v, u], metadata={"author": "test", "frame": 12})
h = f.deepCopy(); h.name = "half"; h.saveFloatAsHalf = True
vdb.write(d + "/half.vdb", grids=[h])
b = vdb.BoolGrid(); b.name = "mask"; b.getAccessor().setValueOn((1, 2, 3), True)
vdb.write(d + "/bool.vdb", grids=[b])
fr = f.deepCopy(); fr.transform = vdb.createFrustumTransform((0,0,0), (10,10,10), 0.5, 2.0)
vdb.write(d + "/frustum.vdb", grids=[fr])
s = vdb.FloatGrid(); s.name = "scaled"; s.getAccessor().setValueOn((1, 2, 3), 2.0)
s.transform = vdb.createLinearTransform([[0.5, 0, 0, 0], [0, 0.25, 0, 0], [0, 0, 2, 0], [1, 2, 3, 1]])
r = s.deepCopy(); r.name = "rotated"
r.transform = vdb.createLinearTransform([[0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
vdb.write(d + "/scaled.vdb", grids=[s])
vdb.write(d + "/rotated.vdb", grids=[r])
'''

# Dumps every grid of argv[1] into argv[2] (.npz): active voxels and values, background,
# class, transform, and a dense box of values (inactive and tile values included).
DUMP = r'''
import sys, json, numpy as np, pyopenvdb as vdb
grids, fmeta = vdb.readAll(sys.argv[1])
out, info = {}, {"file": {k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in fmeta.items()}}
for g in grids:
    ijk, val = [], []
    for it in g.citerOnValues():
        assert it.count == 1, "active tile"
        ijk.append(it.min); val.append(it.value)
    n = g.name
    out[n + "/ijk"] = np.array(ijk, np.int64).reshape(-1, 3)
    out[n + "/val"] = np.array(val, np.float32)
    lo, hi = g.evalActiveVoxelBoundingBox()
    lo = tuple(x - 9 for x in lo); hi = tuple(x + 9 for x in hi)
    shape = tuple(b - a + 1 for a, b in zip(lo, hi))
    dense = np.zeros(shape + ((3,) if g.valueTypeName == "vec3s" else ()), np.float32)
    g.copyToArray(dense, ijk=lo)
    out[n + "/dense"] = dense
    out[n + "/dense_lo"] = np.array(lo, np.int64)
    info[n] = dict(background=g.background if not isinstance(g.background, tuple) else list(g.background),
                   cls=str(g.gridClass), half=bool(g.saveFloatAsHalf),
                   voxel=list(g.transform.voxelSize()),
                   world0=list(g.transform.indexToWorld((0, 0, 0))),
                   type=g.valueTypeName)
np.savez(sys.argv[2], **out)
print(json.dumps(info))
'''


def dump(path, out_npz):
    info = json.loads(run(DUMP, path, out_npz))
    return info, np.load(out_npz)


def ours_active(vg):
    """(ijk sorted, values) of a VdbGrid's active voxels."""
    li, vi = np.nonzero(vg.active)
    ijk = vg.origins[li].astype(np.int64) + np.stack([vi >> 6, (vi >> 3) & 7, vi & 7], 1)
    val = vg.values[li, vi]
    o = np.lexsort(ijk.T[::-1])
    return ijk[o], val[o]


def sorted_ref(ijk, val):
    o = np.lexsort(ijk.T[::-1])
    return ijk[o], val[o]


def vdb_tool(src, dst, codec: str, bits: int = 32):
    """Rewrite `src` with OpenVDB's vdb_tool at a compression codec (none|zip|blosc|active)."""
    r = subprocess.run([VDB_TOOL, "-read", str(src), "-write", f"codec={codec}", f"bits={bits}",
                        str(dst)], capture_output=True, text=True)
    if r.returncode:
        raise AssertionError(f"vdb_tool failed: {r.stderr[-2000:]}")


del sys
