"""OpenCL DSM build and march against C's (not a test): issue 16, the OpenCL path.

    .venv/bin/python benchmarks/opencl_dsm.py [--example default] [--repeats 5] [--size WxH]

One process, the variants compiled first and then rendered round by round, interleaved:
  c               the C marcher (vdslc render --backend c)
  opencl          the OpenCL marcher as it is: inline math (kernels/march.cl, cstyle _CL_OWN)
                  and the batched DSM build (CLScene dsm_batched)
  opencl-before   the same prelude built with -DVDSL_CL_LIBRARY_MATH (PoCL's out-of-line floor,
                  pow, ...) and the scalar advance kernel (dsm_batched=False): the build before
Printed: medians of the DSM and march seconds (wall) and of the process CPU seconds of a whole
render, C's density samples, and the images' max abs differences. CPU seconds move less than
wall seconds when the machine is shared; the load average is printed beside.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from benchmarks._machine import load_line, machine_line  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--example", default="default")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--size", default=None, help="WxH (default: the script's)")
    a = ap.parse_args(argv)
    from vdsl.api.program import load
    from vdsl.rendering import frame as F
    from vdsl.runtime import march as M
    from vdsl.scene.prelude import prelude_and_data

    prog = load(ROOT / "examples" / f"{a.example}.vol")
    w, h = (int(v) for v in a.size.split("x")) if a.size else (None, None)
    camera, vols, lights, settings = F.scene_objects(prog, w, h)
    print(machine_line())
    print(f"{a.example}.vol at {settings.width}x{settings.height}, {a.repeats} rounds")
    scenes = {"c": F.compile_scene(prog, "c")[0]}
    text, _, data = prelude_and_data(prog, "opencl", "float32")
    for name, kw in (("opencl", {}), ("opencl-before", dict(options=["-DVDSL_CL_LIBRARY_MATH"],
                                                              dsm_batched=False))):
        sc = M.compile_scene(text, "opencl", origin=F.scene_origin(prog), **kw)
        if data is not None:
            data.flags.writeable = False
            sc.scene_data = data
        scenes[name] = sc
    res = {k: {"dsm": [], "march": [], "cpu": []} for k in scenes}
    images, samples = {}, {}
    for r in range(a.repeats):
        for k in (scenes if r % 2 == 0 else reversed(list(scenes))):
            sc = scenes[k]
            c0 = time.process_time()
            img = sc.render(camera, vols, lights, settings,
                            scene_data=getattr(sc, "scene_data", None), report=False,
                            dsm_needed=lambda p: F.dsm_blocks_needed(prog, vols, p))
            res[k]["cpu"].append(time.process_time() - c0)
            res[k]["dsm"].append(img.stats.dsm_seconds)
            res[k]["march"].append(img.stats.render_seconds)
            images[k] = img.rgba
            samples[k] = (img.stats.samples, img.stats.dsm_samples)
    print(f"{'variant':<15} {'dsm s':>8} {'march s':>8} {'cpu s':>8}   (medians)")
    for k, v in res.items():
        print(f"{k:<15} {statistics.median(v['dsm']):8.3f} {statistics.median(v['march']):8.3f} "
              f"{statistics.median(v['cpu']):8.3f}")
    print(f"C density samples: {samples['c'][0]:,} in all, {samples['c'][1]:,} in the DSM build "
          f"(a batch's unused tail counted; the OpenCL marcher does not count them)")
    for x, y in (("opencl", "c"), ("opencl", "opencl-before"), ("opencl-before", "c")):
        print(f"max |{x} - {y}| = {float(np.abs(images[x] - images[y]).max()):.3g}")
    print(load_line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
