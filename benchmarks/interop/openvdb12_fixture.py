"""Writes tests/formats/data/openvdb12.vdb with OpenVDB 12 (not a test; run in bpy's Python).

    PYTHONPATH=<bpy venv>/lib/python3.11/site-packages/bpy/5.0/python/lib/python3.11/site-packages \
        <bpy venv>/bin/python benchmarks/interop/openvdb12_fixture.py tests/formats/data/openvdb12.vdb

The OpenVDB 12 module inside Blender's `bpy` package writes Blosc files by default (Houdini's
default too), the case Debian's OpenVDB 10 tests cover only through vdb_tool. The values are
closed forms that tests/formats/test_vdb_openvdb12.py recomputes:
  density  fog volume, voxel 0.05, value (i, j, k) = closed_form(i, j, k) on i in [-5, 7),
           j in [3, 13), k in [7, 16) (index space);
  half     the same values saved as half floats (`saveFloatAsHalf`), voxel 1;
  vel      a vec3 grid, (i, j, k) -> (i, 2j, -k) / 10 on [0, 6)^3, voxel 0.1, translated by
           (0.5, -0.25, 2);
  surface  OpenVDB's own level-set sphere, radius 0.5 about (0.1, 0, 0), voxel 0.05, half
           width 3 voxels (OpenVDB's sign: negative inside).
"""
import sys

import numpy as np
import openvdb as vdb

LO, SHAPE = (-5, 3, 7), (12, 10, 9)


def closed_form(i, j, k):
    return (np.sin(0.3 * i) + np.cos(0.2 * j) * (k / 30.0) + 1.5).astype(np.float32)


def main(path):
    i, j, k = np.meshgrid(*(np.arange(lo, lo + n) for lo, n in zip(LO, SHAPE)), indexing="ij")
    values = closed_form(i, j, k)
    fog = vdb.FloatGrid()
    fog.copyFromArray(values, ijk=LO, tolerance=0)
    fog.name, fog.gridClass = "density", vdb.GridClass.FOG_VOLUME
    fog.transform = vdb.createLinearTransform(voxelSize=0.05)
    half = vdb.FloatGrid()
    half.copyFromArray(values, ijk=LO, tolerance=0)
    half.name, half.saveFloatAsHalf = "half", True
    vi, vj, vk = np.meshgrid(*(np.arange(6),) * 3, indexing="ij")
    vel = vdb.Vec3SGrid()
    vel.copyFromArray(np.stack([vi, 2 * vj, -vk], -1).astype(np.float32) / 10, ijk=(0, 0, 0))
    vel.name = "vel"
    vel.transform = vdb.createLinearTransform(np.array(
        [[0.1, 0, 0, 0], [0, 0.1, 0, 0], [0, 0, 0.1, 0], [0.5, -0.25, 2.0, 1]]))
    surface = vdb.createLevelSetSphere(radius=0.5, center=(0.1, 0, 0), voxelSize=0.05, halfWidth=3.0)
    surface.name = "surface"
    vdb.write(path, grids=[fog, half, vel, surface])


if __name__ == "__main__":
    main(sys.argv[1])
