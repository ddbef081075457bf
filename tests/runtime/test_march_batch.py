"""Batched density evaluation (runtime_c/march.c, VDSL_BATCH): the marcher that evaluates
several samples of a ray per call gives the image of the one-sample marcher bit for bit, in
every transmittance mode, with jitter, overlapping volumes, shadow marches and deep shadow
maps, at batch sizes that do and do not divide the pieces of a ray; it takes every sample the
one-sample marcher takes (plus at most a batch's look-ahead per ray that terminates)."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from vdsl.model.values import Shadow
from vdsl.runtime import march as M

from ._march_helpers import prelude

CAM = M.Camera(eye=(0.3, 0.2, 4.0), look_at=(0.0, 0.0, 0.0), up=(0, 1, 0), fov=math.radians(45))
VOLS = [M.AABB((-1, -1, -1), (1, 1, 1)), M.AABB((-0.2, -1.3, -0.5), (1.4, 0.6, 0.9))]
# zero in places (so pieces without density and rays that terminate both occur), two volumes
# with different densities, a NaN pocket (NaN accounting)
DENSITY = ("VDSL_REAL s = sin(VDSL_REAL(7) * x) * cos(VDSL_REAL(5) * y) + VDSL_REAL(0.3) * z;"
           " if (x > 0.5f && x < 0.53f && y > 0.0f) return NAN;"
           " return v ? VDSL_REAL(3) * s : VDSL_REAL(8) * s * s * (s > VDSL_REAL(0.2));")
DENSITY = DENSITY.replace("VDSL_REAL(", "(VDSL_REAL)(")
EMIT = "out[0] = 0.6f + 0.2f * x; out[1] = 0.3f; out[2] = 0.5f - 0.1f * y;"

CASES = [
    # (transmittance, jitter, volumes, light shadow or None, real, batch)
    (0, 0, 1, None, "float", 8),
    (0, 1, 2, "march", "float", 5),
    (1, 0, 2, None, "float", 8),
    (1, 1, 1, "dsm", "float", 16),
    (2, 1, 2, None, "float", 8),
    (2, 0, 1, "march", "double", 4),
]


def _render(mode, jitter, volumes, shadow, real, batch):
    kw = dict(volumes=volumes, transmittance=mode, samples=3, jitter=jitter, real=real,
              emission=None if shadow else EMIT, lights=1 if shadow else 0,
              extra=f"#define VDSL_BATCH {batch}" if batch > 1 else "")
    scene = M.compile_scene(prelude(DENSITY, **kw), backend="c")
    assert scene.config["batch"] == batch
    lights = [M.Light((3.0, 4.0, 2.0), (6.0, 6.0, 6.0), Shadow(shadow, 0.1))] if shadow else []
    s = M.RenderSettings(width=24, height=18, step=0.03, kappa=2.0, threshold=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", M.MarchWarning)   # the NaN pocket is reported
        return scene.render(CAM, VOLS[:volumes], lights, s)


@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(map(str, c)))
def test_batched_march_is_the_one_sample_march(case):
    mode, jitter, volumes, shadow, real, batch = case
    one = _render(mode, jitter, volumes, shadow, real, 1)
    many = _render(mode, jitter, volumes, shadow, real, batch)
    assert np.array_equal(one.rgba, many.rgba, equal_nan=True)
    assert one.rgba[..., 3].max() > 0.5 and (one.rgba[..., 3] == 0).any()   # terminating and empty rays
    assert one.stats.nan_count > 0 and many.stats.nan_count >= one.stats.nan_count
    # the look-ahead evaluates at most (batch - 1) x samples-per-piece extra per pixel
    pixels = one.rgba.shape[0] * one.rgba.shape[1]
    assert one.stats.samples <= many.stats.samples <= one.stats.samples + pixels * 4 * (batch - 1) * (1 + 3)


def test_llvm_scenes_batch_their_density_calls(monkeypatch):
    """The LLVM scene's vdsl_scene_density_n (the JIT batch entry over gathered points) gives
    the image of one call per sample, bit for bit (examples/default.vol: linear transmittance,
    a deep shadow map)."""
    from pathlib import Path

    import vdsl
    from vdsl.rendering.frame import scene_objects
    from vdsl.scene import llvm_scene as LS
    prog = vdsl.load(Path(__file__).resolve().parents[2] / "examples" / "default.vol")
    cam, vols, lights, st = scene_objects(prog, 40, 30)
    images = []
    for batch in (1, LS.BATCH):
        monkeypatch.setattr(LS, "BATCH", batch)
        scene, _ = LS.compile_llvm_scene(prog, "float32", 2)
        assert scene.config["batch"] == batch
        images.append(scene.render(cam, vols, lights, st, scene_data=scene.scene_data, report=False))
    assert LS.BATCH > 1 and np.array_equal(images[0].rgba, images[1].rgba)
    assert images[0].rgba[..., 3].max() > 0.5


@pytest.mark.parametrize("example", ["default", "csg"])
def test_c_scenes_batch_their_density_through_the_vector_point_function(example):
    """The C scene's vdsl_scene_density_n (the density's W-lane _veval) gives the image of the
    scalar scene (the same prelude built with VDSL_LANES=1: one scalar call per sample), bit for
    bit."""
    from pathlib import Path

    import vdsl
    from vdsl.rendering.frame import scene_objects
    from vdsl.scene.prelude import prelude_and_data
    prog = vdsl.load(Path(__file__).resolve().parents[2] / "examples" / f"{example}.vol")
    cam, vols, lights, st = scene_objects(prog, 40, 30)
    text, _, data = prelude_and_data(prog, "c", "float32")
    assert "vdsl_vol0_density_veval(vx, vy, vz, r)" in text
    images = []
    for lanes in ("", "#define VDSL_LANES 1\n"):
        scene = M.compile_scene(lanes + text, backend="c")
        assert (scene.config["batch"] > 1) == (lanes == "")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", M.MarchWarning)
            images.append(scene.render(cam, vols, lights, st, scene_data=data, report=False).rgba)
    assert np.array_equal(images[0], images[1])
    assert images[0][..., 3].max() > 0.1
