"""Every example in examples/ renders, small, with the C backend: finite, alpha in [0, 1], not
empty. Scenes with a deep shadow map are rendered from the same compiled kernel with the DSM
coarsened (its build cost does not shrink with the image: pyro.vol's own DSM, voxel 0.02
over a 5^3 box, is 250^2 rays x 250 planes, about 30 s here); the others go through
vdsl.render itself with width/height overrides."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import vdsl
from vdsl.rendering.frame import compile_scene, scene_objects

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples").glob("*.vol"))
W, H = 24, 16
DSM_VOXEL = 0.25          # the coarsest DSM voxel used here


def _render_small(prog):
    if not any(l.shadow.kind == "dsm" for l in prog.checked.lights):
        return vdsl.render(prog, backend="c", width=W, height=H).rgba
    camera, vols, lights, settings = scene_objects(prog, W, H)
    lights = [replace(l, shadow=replace(l.shadow, voxel=max(l.shadow.voxel or 0.0, DSM_VOXEL)))
              if l.shadow.kind == "dsm" else l for l in lights]
    scene, _ = compile_scene(prog, "c")
    img = scene.render(camera, vols, lights, settings,
                       scene_data=getattr(scene, "scene_data", None), report=False)
    return img.rgba


def test_there_are_examples():
    names = {p.stem for p in EXAMPLES}
    assert {"sphere", "pyro", "csg", "stamped", "fig_2_1_sphere", "fig_11_7_ppt_torus"} <= names


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_renders(path):
    prog = vdsl.load(path)
    rgba = _render_small(prog)
    assert rgba.shape == (H, W, 4) and rgba.dtype == np.float32
    assert np.all(np.isfinite(rgba)), "non-finite pixel values"
    a = rgba[..., 3]
    assert a.min() >= 0.0 and a.max() <= 1.0, (a.min(), a.max())
    assert a.max() > 1e-3, "empty image: nothing of the volume is seen"
    # premultiplied output with colours <= 1 and point lights: no negative colour
    assert rgba[..., :3].min() >= 0.0
