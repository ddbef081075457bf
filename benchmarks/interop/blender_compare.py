"""vdsl beside Blender's Cycles on the exported default example (not a test; `make interop`).

    .venv/bin/python benchmarks/interop/blender_compare.py --blender-python out/interop/venv/bin/python
                     [--example examples/default.vol] [--samples 256] [--docs docs/interop.md]

1. `vdslc export` writes the example's `density` field (the volume's density) as a VDB fog
   volume on the grid of --voxel;
2. vdsl renders the example with its lights switched to `falloff = inverse_square` and their
   intensity scaled by the squared distance to the camera's look-at point, so the image keeps
   the example's brightness at the centre of the volume while following the fall-off the other
   renderer has;
3. Blender (bpy, in its own venv: the package is ~1 GB, so `make test` never needs it) imports
   the VDB and renders it with Cycles, single scattering (benchmarks/interop/blender_scene.py);
4. both images go side by side into docs/images/interop/, with both render times and the
   difference, into the "## Blender" section of --docs.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks._machine import load_line, machine_line, write_section  # noqa: E402

LIGHT = re.compile(r"light\s+(\w+)\s*\{([^}]*)\}", re.S)


def inverse_square_variant(text: str, prog, shadow: str | None = None) -> str:
    """The script with each light given `falloff = inverse_square` and its colour multiplied by
    its squared distance to the camera's look-at point (equal irradiance there); `shadow`: the
    lights' shadow method instead of the script's."""
    target = np.asarray(prog.checked.camera.look_at, dtype=float)
    lights = {L.name: L for L in prog.checked.lights}

    def fix(m):
        name, body = m.group(1), m.group(2)
        d2 = float(np.sum((np.asarray(lights[name].position, dtype=float) - target) ** 2))
        body = re.sub(r"color\s*=\s*([^;]+)", lambda c: f"color = ({c.group(1).strip()}) * {d2!r}",
                      body, count=1)
        if shadow is not None:
            body = re.sub(r"shadow\s*=\s*(dsm\([^)]*\)|\w+)", f"shadow = {shadow}", body, count=1)
        return f"light {name} {{{body.rstrip().rstrip(';')}; falloff = inverse_square }}"

    return LIGHT.sub(fix, text)


def volume_albedo(prog) -> list[float]:
    """The (one) volume's scattering colour c^S, which must be constant: Blender's Principled
    Volume takes one colour here."""
    from vdsl.ir.evaluate import evaluate
    from vdsl.scene.volumes import lower_volumes
    (_density, color, _emission), = lower_volumes(prog)
    pts = np.random.default_rng(0).uniform(-1, 1, (64, 3))
    comps = [np.broadcast_to(c, (64,)) for c in evaluate(list(color.comps), pts)]
    if any(np.ptp(c) > 0 for c in comps):
        raise SystemExit("the volume's colour varies in space; Blender's material here takes one colour")
    return [float(c[0]) for c in comps]


def scene_json(prog, vdb: Path, out: Path, samples: int) -> dict:
    c = prog.checked
    cam, r = c.camera, c.render
    return {
        "vdb": str(vdb), "grid": "density",
        "camera": {"eye": list(cam.eye), "look_at": list(cam.look_at), "up": list(cam.up), "fov": cam.fov},
        "width": r.width, "height": r.height,
        "lights": [{"position": list(L.position), "color": list(L.color)} for L in c.lights],
        "kappa": r.kappa, "albedo": volume_albedo(prog),
        "hg_g": r.phase.g if r.phase.kind == "hg" else 0.0,
        "samples": samples, "out": str(out),
    }


def _side_by_side(a: np.ndarray, b: np.ndarray, path: Path) -> None:
    from PIL import Image as PILImage
    from vdsl.formats.image import Image
    both = np.concatenate([a, np.zeros((a.shape[0], 4, 4), np.float32), b], axis=1)
    PILImage.fromarray(Image(both).tonemapped()).save(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blender-python", required=True)
    ap.add_argument("--example", default=str(ROOT / "examples" / "default.vol"))
    ap.add_argument("--field", default="density", help="the declared field the volume's density is")
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--voxel", type=float, default=0.01)
    ap.add_argument("--docs", default=str(ROOT / "docs" / "interop.md"))
    a = ap.parse_args(argv)
    import vdsl
    from vdsl.formats.image import read_exr
    from vdsl.rendering.frame import Timings

    example = Path(a.example)
    base = vdsl.load(example)
    text = inverse_square_variant(example.read_text(), base, shadow="march")
    text_own = inverse_square_variant(example.read_text(), base)
    images = ROOT / "docs" / "images" / "interop"
    images.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        variant = example.parent / f".{example.stem}_inverse_square.vol"   # beside it: relative paths hold
        variant.write_text(text)
        try:
            vdb = tmp / f"{example.stem}.vdb"
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "vdsl.cli", "export", str(variant), "-o", str(vdb),
                            "--field", a.field, "--voxel", repr(a.voxel)], check=True)
            export_s = time.perf_counter() - t0
            prog = vdsl.load(variant)
            timings = Timings()
            t0 = time.perf_counter()
            img = vdsl.render(prog, backend="c", timings=timings)
            vdsl_s = time.perf_counter() - t0
            cfg = scene_json(prog, vdb, tmp / "cycles.exr", a.samples)
            t0 = time.perf_counter()
            own = vdsl.render(vdsl.loads(text_own, name=str(variant)), backend="c").rgba
            own_s = time.perf_counter() - t0
        finally:
            variant.unlink(missing_ok=True)
        (tmp / "scene.json").write_text(json.dumps(cfg))
        t0 = time.perf_counter()
        run = subprocess.run([a.blender_python, str(Path(__file__).with_name("blender_scene.py")),
                              str(tmp / "scene.json")], check=True, capture_output=True, text=True)
        blender_wall = time.perf_counter() - t0
        cycles_s = json.loads([ln for ln in run.stdout.splitlines() if ln.startswith("{")][-1])["render_s"]
        cyc = read_exr(tmp / "cycles.exr").rgba
    ours = img.rgba
    _side_by_side(ours, cyc, images / f"{example.stem}_vdsl_cycles.png")
    img.write_png(images / f"{example.stem}_vdsl.png")
    diff = np.abs(ours[..., :3] - cyc[..., :3])
    covered = (ours[..., 3] > 0.05) | (cyc[..., 3] > 0.05)
    rel = float(diff[covered].mean() / max(1e-9, ours[..., :3][covered].mean()))
    mean_ratio = float(cyc[..., :3][covered].mean() / max(1e-9, ours[..., :3][covered].mean()))
    alpha_diff = float(np.abs(ours[..., 3] - cyc[..., 3]).mean())
    own_ratio = float(cyc[..., :3][covered].mean() / max(1e-9, own[..., :3][covered].mean()))
    cal = subprocess.run([a.blender_python, str(Path(__file__).with_name("cycles_point_light.py"))],
                         check=True, capture_output=True, text=True)
    calib = json.loads([ln for ln in cal.stdout.splitlines() if ln.startswith("{")][-1])
    bpy_version = subprocess.run([a.blender_python, "-c", "import bpy; print(bpy.app.version_string)"],
                                 capture_output=True, text=True).stdout.strip()
    r = prog.checked.render
    section = f"""## Blender

Generated by `make interop` (`benchmarks/interop/blender_compare.py`); not a test.

{machine_line()}. {load_line()}. Blender {bpy_version} (the `bpy` package from PyPI), Cycles on the CPU.

`{example.relative_to(ROOT)}` at its own settings ({r.width}x{r.height}, step {r.step}), its
lights switched to `falloff = inverse_square` with their colour scaled by the squared distance
to the look-at point, and to `shadow = march` (a secondary march to the light, what Cycles'
shadow rays compute). vdsl renders it with the C backend; `vdslc export` writes the field
`{a.field}` as a VDB fog volume of voxel {a.voxel}, which Blender imports (`volume_import`) and
Cycles renders with a Principled Volume (density x kappa {r.kappa}, colour = the volume's
c^S, absorption colour black, anisotropy = the HG g), point lights of power 4 pi I (Cycles'
point light has radiant intensity power / 4 pi: `cycles_point_light.py`'s thin slab measures
{calib["times_4pi"]:.3f} x power / 4 pi, against exp(-sigma t) = {calib["thin_slab_attenuation"]:.3f}
expected from the slab's own attenuation), no volume bounces (single scattering), {a.samples}
samples per pixel, no denoising.

![vdsl (left) and Cycles (right)](images/interop/{example.stem}_vdsl_cycles.png)

| | vdsl (C backend) | Cycles |
|---|---:|---:|
| render, s (vdsl: compile + stamp + DSM + march; Cycles: `render.render`) | {vdsl_s:.2f} | {cycles_s:.2f} |
| wall, s (vdsl: `vdslc export` {export_s:.2f} s; Cycles: the bpy process) | {vdsl_s + export_s:.2f} | {blender_wall:.2f} |
| vdsl with the example's own shadow (its DSM), s | {own_s:.2f} | |

Where either image has alpha > 0.05: mean |RGB difference| / mean vdsl RGB = {rel:.3f}; mean
Cycles RGB / mean vdsl RGB = {mean_ratio:.3f}; mean |alpha difference| over the image =
{alpha_diff:.4f}. What remains different: Cycles' Monte Carlo noise at {a.samples} samples and
its own sampling of the voxel grid (vdsl samples the procedural field). With the example's own
deep shadow map instead of the secondary march, Cycles / vdsl is {own_ratio:.3f}: the DSM's
coarse voxels (trilinear transmittance between a lit voxel and one deep inside the cloud) darken
the self-shadowed surface, the cost of its speed that docs/accuracy.md measures.
"""
    write_section(Path(a.docs), section)
    print(section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
