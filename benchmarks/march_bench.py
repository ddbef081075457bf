"""Marcher benchmark: the same density grid rendered by vdsl (C and OpenCL) and by OpenVDB's
vdb_render, at the same resolution, camera, step and lighting model.

    .venv/bin/python benchmarks/march_bench.py [--res 320x240] [--repeats 5] [-o out/bench_march]

Needs /usr/bin/vdb_render and /usr/bin/python3 with pyopenvdb (Debian: libopenvdb-tools
python3-openvdb).  The volume is a noisy sphere on a 128^3 voxel grid, voxel h = 1/64,
written as a fog volume (zero voxels inactive).  vdsl renders it through a scene prelude that
does the same trilinear lookup (OpenVDB's BoxSampler) in a dense array passed as scene data.

Matched model (OpenVDB tools/RayTracer.h VolumeRender, with -gain 0):
  * primary step 1 voxel (vdsl step = h), shadow step 3 voxels (vdsl shadow_step = 3h);
  * extinction per voxel sigma = absorb + scatter = 0.1 (vdsl kappa = sigma / h per unit length);
  * albedo = scatter / (absorb + scatter) as the scattering colour c^S;
  * a directional light -> a vdsl point light 1e5 away in that direction, colour 4 pi
    (isotropic phase 1/(4 pi) cancels it);
  * termination: vdb stops when |T|^2 = 3 T^2 < cutoff (0.005), i.e. T < sqrt(cutoff/3): the
    same value is vdsl's threshold (primary and shadow rays).
Remaining differences: vdb samples at lattice points t_k, vdsl at cell midpoints; vdb skips
samples with density < cutoff; vdb skips empty space per 8^3 leaf, vdsl per AABB (one box).
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._machine import load_line, machine_line  # noqa: E402
from vdsl.formats.image import read_exr  # noqa: E402
from vdsl.model.values import Phase, Shadow
from vdsl.runtime import march as M  # noqa: E402

N = 128
H = 1.0 / 64.0
ORIGIN = -64            # index of array element 0
ABSORB, SCATTER, CUTOFF = 0.02, 0.08, 0.005
LIGHT_DIR = np.array([0.3, 0.6, 0.4])
EYE, LOOK, FOV = (0.0, 0.0, 3.5), (0.0, 0.0, 0.0), 40.0

PRELUDE = r"""
#define VDSL_NUM_VOLUMES 1
#define VDSL_NUM_LIGHTS 1
#define VDSL_HAS_EMISSION 0
#define VDSL_HAS_SCATTER 1
#define VDSL_PHASE 0
#define VDSL_TRANSMITTANCE 0
#define VDSL_JITTER 0
#define VDSL_LIGHT_SHADOW(i) VDSL_SHADOW_MARCH
#include "march.h"
#define GN 128
#define GINV 64.0f
#define GOFF 64.0f
VDSL_INLINE float vdsl_g(VDSL_SCENE_DATA_T s, int i, int j, int k) {
    if ((unsigned)i >= GN || (unsigned)j >= GN || (unsigned)k >= GN) return 0.0f;
    return s[((long)i * GN + j) * GN + k];
}
VDSL_INLINE VDSL_REAL vdsl_scene_density(VDSL_SCENE_DATA_T s, int v, VDSL_REAL x, VDSL_REAL y,
                                         VDSL_REAL z) {
    (void)v;
    float gx = x * GINV + GOFF, gy = y * GINV + GOFF, gz = z * GINV + GOFF;
    float fx = floor(gx), fy = floor(gy), fz = floor(gz);
    int i = (int)fx, j = (int)fy, k = (int)fz;
    float u = gx - fx, w = gy - fy, q = gz - fz;
    float c00 = vdsl_g(s,i,j,k)   + u * (vdsl_g(s,i+1,j,k)   - vdsl_g(s,i,j,k));
    float c10 = vdsl_g(s,i,j+1,k) + u * (vdsl_g(s,i+1,j+1,k) - vdsl_g(s,i,j+1,k));
    float c01 = vdsl_g(s,i,j,k+1) + u * (vdsl_g(s,i+1,j,k+1) - vdsl_g(s,i,j,k+1));
    float c11 = vdsl_g(s,i,j+1,k+1) + u * (vdsl_g(s,i+1,j+1,k+1) - vdsl_g(s,i,j+1,k+1));
    float c0 = c00 + w * (c10 - c00), c1 = c01 + w * (c11 - c01);
    return c0 + q * (c1 - c0);
}
VDSL_INLINE void vdsl_scene_color(VDSL_SCENE_DATA_T s, int v, VDSL_REAL x, VDSL_REAL y,
                                  VDSL_REAL z, VDSL_REAL out[3]) {
    (void)s; (void)v; (void)x; (void)y; (void)z;
    out[0] = out[1] = out[2] = ALBEDO;
}
""".replace("ALBEDO", f"{SCATTER / (ABSORB + SCATTER):.8f}f")

MAKE_VDB = r"""
import sys, numpy as np, pyopenvdb as vdb
a = np.load(sys.argv[1])
g = vdb.FloatGrid(0.0)
g.copyFromArray(a, ijk=(%d, %d, %d), tolerance=0.0)
g.transform = vdb.createLinearTransform(voxelSize=%r)
g.gridClass = vdb.GridClass.FOG_VOLUME
g.name = "density"
vdb.write(sys.argv[2], grids=[g])
print(g.activeVoxelCount())
""" % (ORIGIN, ORIGIN, ORIGIN, H)


def make_density() -> np.ndarray:
    idx = (np.arange(N) + ORIGIN) * H
    x, y, z = np.meshgrid(idx, idx, idx, indexing="ij")
    r = np.sqrt(x * x + y * y + z * z)
    n = (np.sin(9 * x + 1.3) * np.sin(11 * y + 0.2) * np.sin(7 * z + 2.1)
         + 0.5 * np.sin(23 * x - 3 * z) * np.sin(19 * y + 5 * x))
    d = np.clip((0.75 - r) * 6 + 0.6 * n, 0, 1) * 0.8
    d[d < 1e-3] = 0.0
    return d.astype(np.float32)


def bbox(d):
    nz = np.argwhere(d > 0)
    lo = (nz.min(axis=0) + ORIGIN - 1) * H
    hi = (nz.max(axis=0) + ORIGIN + 1) * H
    return tuple(lo.tolist()), tuple(hi.tolist())


def run_vdb(vdb_path, out_exr, w, h, step_vox, repeats, cpus):
    ld = LIGHT_DIR / np.linalg.norm(LIGHT_DIR)
    cmd = ["vdb_render", str(vdb_path), str(out_exr), "-res", f"{w}x{h}",
           "-translate", ",".join(map(str, EYE)), "-lookat", ",".join(map(str, LOOK)),
           "-up", "0,1,0", "-fov", str(FOV), "-step", str(step_vox),
           "-shadowstep", str(3 * step_vox), "-absorb", f"{ABSORB},{ABSORB},{ABSORB}",
           "-scatter", f"{SCATTER},{SCATTER},{SCATTER}", "-gain", "0",
           "-cutoff", str(CUTOFF), "-light", f"{ld[0]},{ld[1]},{ld[2]},1,1,1",
           "-cpus", str(cpus), "-v"]
    times, render_times = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True)
        times.append(time.perf_counter() - t0)
        if p.returncode != 0:
            raise SystemExit(f"vdb_render failed: {p.stderr}")
        lines = (p.stdout + p.stderr).splitlines()
        for i, line in enumerate(lines):       # "ray-tracing ..." then "...completed in X sec"
            if "ray-tracing" in line and i + 1 < len(lines):
                toks = [t for t in lines[i + 1].split() if _isfloat(t)]
                if toks:
                    render_times.append(float(toks[-1]))
    return times, render_times, p.stdout + p.stderr


def _isfloat(s):
    try:
        float(s)
        return True
    except ValueError:
        return False


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--res", default="320x240")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--step-vox", type=float, default=1.0)
    ap.add_argument("-o", "--out", default=str(ROOT / "out" / "bench_march"))
    args = ap.parse_args()
    w, h = map(int, args.res.split("x"))
    print(machine_line(), flush=True)      # figures from another machine are never compared bare
    load0 = load_line()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    dens = make_density()
    np.save(out / "density.npy", dens)
    vdb_path = out / "density.vdb"
    p = subprocess.run(["/usr/bin/python3", "-c", MAKE_VDB, str(out / "density.npy"), str(vdb_path)],
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(p.stderr)
    active = int(p.stdout.strip())

    vdb_times, vdb_rt, log = run_vdb(vdb_path, out / "vdb.exr", w, h, args.step_vox,
                                     args.repeats, cpus=2)
    vdb_img = read_exr(out / "vdb.exr").rgba

    lo, hi = bbox(dens)
    ld = LIGHT_DIR / np.linalg.norm(LIGHT_DIR)
    light = M.Light(tuple((ld * 1e5).tolist()), (4 * math.pi,) * 3, shadow=Shadow("march"))
    cam = M.Camera(eye=EYE, look_at=LOOK, up=(0, 1, 0), fov=math.radians(FOV), near=0.001)
    st = M.RenderSettings(width=w, height=h, step=args.step_vox * H, shadow_step=3 * args.step_vox * H,
                          kappa=(ABSORB + SCATTER) / H, threshold=math.sqrt(CUTOFF / 3))
    results = {"machine": machine_line(), "load_start": load0,
               "res": f"{w}x{h}", "grid": f"{N}^3", "active_voxels": active,
               "step_voxels": args.step_vox, "vdb_wall_s": vdb_times, "vdb_render_s": vdb_rt}
    imgs = {}
    for backend in ("c", "opencl"):
        sc = M.compile_scene(PRELUDE, backend=backend)
        sc.render(cam, [M.AABB(lo, hi)], [light], st, scene_data=dens)   # warm-up
        ts = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            img = sc.render(cam, [M.AABB(lo, hi)], [light], st, scene_data=dens)
            ts.append(time.perf_counter() - t0)
        imgs[backend] = img.rgba
        img.write(out / f"vdsl_{backend}.exr")
        img.write_png(out / f"vdsl_{backend}.png")
        results[f"vdsl_{backend}_s"] = ts
    # not part of the matched comparison: the same render with a deep shadow map (voxel 2h)
    sc = M.compile_scene(PRELUDE.replace("VDSL_LIGHT_SHADOW(i) VDSL_SHADOW_MARCH",
                                         "VDSL_LIGHT_SHADOW(i) VDSL_SHADOW_DSM"), backend="c")
    dlight = M.Light(light.position, light.color, shadow=Shadow("dsm", 2 * H))
    ts, dsm_build = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        img = sc.render(cam, [M.AABB(lo, hi)], [dlight], st, scene_data=dens)
        ts.append(time.perf_counter() - t0)
        dsm_build.append(img.stats.dsm_seconds)
    results["vdsl_c_dsm_s"] = ts
    results["vdsl_c_dsm_build_s"] = dsm_build
    results["vdsl_c_dsm_bytes"] = {"sparse": img.stats.dsm_bytes, "dense": img.stats.dsm_dense_bytes,
                                   "blocks": img.stats.dsm_blocks}
    imgs["c_dsm"] = img.rgba
    from vdsl.formats.image import Image
    Image(vdb_img).write_png(out / "vdb.png")

    def diff(a, b):
        d = np.abs(a - b)
        return {"max_abs": float(d.max()), "mean_abs": float(d.mean()),
                "rms_rgb_rel_to_max": float(np.sqrt((d[..., :3] ** 2).mean()) / max(b[..., :3].max(), 1e-9)),
                "mean_alpha_a": float(a[..., 3].mean()), "mean_alpha_b": float(b[..., 3].mean()),
                "mean_rgb_a": float(a[..., :3].mean()), "mean_rgb_b": float(b[..., :3].mean())}
    results["diff_c_vs_vdb"] = diff(imgs["c"], vdb_img)
    results["diff_c_vs_opencl"] = diff(imgs["c"], imgs["opencl"])
    results["diff_c_dsm_vs_c_march"] = diff(imgs["c_dsm"], imgs["c"])
    med = {k: statistics.median(v) for k, v in results.items() if k.endswith("_s") and v}
    results["median_s"] = med
    results["load_end"] = load_line()
    (out / "results.json").write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))
    print(log[-1500:])


if __name__ == "__main__":
    main()
