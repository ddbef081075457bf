"""EXR headers compositors read (issue 19 §2): OpenEXR's standard attributes (worldToCamera,
worldToNDC, software, comments, capDate) and vdsl's camera and settings as TYPED attributes,
read back with an independent reader (OpenImageIO); premultiplied RGBA unchanged bit for bit.
The camera matrices are checked against the marcher's own ray generation (a C test hook) and
against a camera basis built here from the definition (OpenEXR's camera space: left-handed,
+x right, +y up, +z the view direction; NDC: (0, 0) top-left, (1, 1) bottom-right)."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

import OpenImageIO as oiio  # the dev extra (pyproject)

from tests.runtime import _march_helpers as H  # noqa: E402
from vdsl.formats.image import Image, read_exr  # noqa: E402
from vdsl.model.scene import Camera, Light, RenderSettings  # noqa: E402
from vdsl.model.values import AABB, Shadow  # noqa: E402
from vdsl.runtime.march import compile_scene  # noqa: E402

W, HT = 24, 16
CAM = Camera(eye=(0.7, 1.1, 4.3), look_at=(0.1, -0.2, 0.3), up=(0.2, 1.0, 0.0),
             fov=math.radians(35.0), near=0.5, far=20.0)
LIGHT = Light((3.0, 4.0, 2.0), (2.0, 3.0, 4.0), shadow=Shadow("dsm", 0.1), name="key")
SETTINGS = RenderSettings(width=W, height=HT, step=0.05, kappa=2.0, seed=7, frame=3)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    pre = H.prelude("return (x*x + y*y + z*z < 1) ? 1 : 0;", lights=1)
    scene = compile_scene(pre, "c", threads=1)
    img = scene.render(CAM, [AABB((-1, -1, -1), (1, 1, 1))], [LIGHT], SETTINGS)
    path = img.write(tmp_path_factory.mktemp("exr") / "r.exr")
    spec = oiio.ImageInput.open(str(path)).spec()
    return img, path, spec


def _attr(spec, name):
    for a in spec.extra_attribs:
        if a.name == name:
            return str(a.type), a.value
    raise KeyError(name)


def _m44(spec, name):
    t, v = _attr(spec, name)
    assert t == "matrix"                     # OpenImageIO's name for M44f (float)
    return np.array(v, dtype=np.float64).reshape(4, 4)


def _apply(m, p):
    """Row vector times matrix, homogeneous divide."""
    q = np.append(np.asarray(p, float), 1.0) @ m
    return q[:3] / q[3]


def test_standard_attributes_have_their_types(rendered):
    _, _, spec = rendered
    assert _attr(spec, "software")[0] == "string"
    assert re.fullmatch(r"vdsl \S+", _attr(spec, "software")[1])
    # OpenImageIO names capDate DateTime and comments ImageDescription
    t, date = _attr(spec, "DateTime")
    assert t == "string" and re.fullmatch(r"\d{4}:\d\d:\d\d \d\d:\d\d:\d\d", date)
    assert _attr(spec, "ImageDescription")[0] == "string"
    assert "1 volume(s), 1 light(s), 24x16" in _attr(spec, "ImageDescription")[1]
    assert _attr(spec, "utcOffset")[0] == "float"
    for m in ("worldToCamera", "worldToNDC"):
        assert _attr(spec, m)[0] == "matrix"
    # no Python reprs left
    assert not any("Camera(" in str(a.value) or "RenderSettings(" in str(a.value)
                   for a in spec.extra_attribs)


def test_camera_and_settings_are_typed(rendered):
    _, _, spec = rendered
    expect = {
        "vdsl.camera.eye": ("vector", CAM.eye), "vdsl.camera.look_at": ("vector", CAM.look_at),
        "vdsl.camera.up": ("vector", CAM.up), "vdsl.camera.fov_degrees": ("float", 35.0),
        "vdsl.camera.aspect": ("float", W / HT), "vdsl.camera.near": ("float", 0.5),
        "vdsl.camera.far": ("float", 20.0), "vdsl.render.width": ("int", W),
        "vdsl.render.height": ("int", HT), "vdsl.render.step": ("float", 0.05),
        "vdsl.render.kappa": ("float", 2.0), "vdsl.render.seed": ("int", 7),
        "vdsl.render.frame": ("int", 3), "vdsl.render.phase": ("string", "isotropic"),
        "vdsl.light.0.position": ("vector", LIGHT.position),
        "vdsl.light.0.color": ("vector", LIGHT.color), "vdsl.light.0.shadow": ("string", "dsm"),
        "vdsl.light.0.shadow_voxel": ("float", 0.1), "vdsl.light.0.name": ("string", "key"),
        "vdsl.light.0.falloff": ("int", 0),
        "vdsl.volume.0.lo": ("vector", (-1, -1, -1)), "vdsl.volume.0.hi": ("vector", (1, 1, 1)),
        "vdsl.backend": ("string", "c"),       # string metadata
    }
    for name, (typ, val) in expect.items():
        t, v = _attr(spec, name)
        assert t == typ, name
        if typ == "string":
            assert v == val, name
        else:
            assert np.allclose(v, val, rtol=1e-6), name


def test_world_to_camera_is_openexr_camera_space(rendered):
    _, _, spec = rendered
    m = _m44(spec, "worldToCamera")
    eye, look = np.array(CAM.eye), np.array(CAM.look_at)
    n = (look - eye) / np.linalg.norm(look - eye)
    right = np.cross(n, CAM.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, n)
    assert np.allclose(_apply(m, eye), 0, atol=1e-5)
    # the look_at point straight ahead at its distance: +z is the viewing direction
    assert np.allclose(_apply(m, look), [0, 0, np.linalg.norm(look - eye)], atol=1e-5)
    assert np.allclose(_apply(m, eye + right), [1, 0, 0], atol=1e-5)     # +x right
    assert np.allclose(_apply(m, eye + up), [0, 1, 0], atol=1e-5)        # +y up
    assert m[:, 3].tolist() == [0, 0, 0, 1]
    assert np.linalg.det(m[:3, :3]) == pytest.approx(-1.0, abs=1e-5)     # left-handed


def test_world_to_ndc_matches_the_marchers_rays(rendered):
    _, _, spec = rendered
    m = _m44(spec, "worldToNDC")
    w2c = _m44(spec, "worldToCamera")
    eye = np.array(CAM.eye)
    look = np.array(CAM.look_at)
    assert np.allclose(_apply(m, look)[:2], [0.5, 0.5], atol=1e-6)      # image centre
    n = (look - eye) / np.linalg.norm(look - eye)
    assert _apply(m, eye + CAM.near * n)[2] == pytest.approx(0.0, abs=1e-5)
    assert _apply(m, eye + CAM.far * n)[2] == pytest.approx(1.0, abs=1e-5)
    # a world point on the ray the marcher shoots through pixel (px, py) projects onto that
    # pixel's centre; its camera z is its distance times cos(angle to the view axis)
    cam = Camera(eye=CAM.eye, look_at=CAM.look_at, up=CAM.up, fov=CAM.fov, near=CAM.near,
                 far=CAM.far)
    for px, py in [(0, 0), (W - 1, 0), (5, 11), (W - 1, HT - 1), (17, 3)]:
        d = H.camera_ray(cam, W, HT, px + 0.5, py + 0.5)
        x = eye + 3.7 * d
        ndc = _apply(m, x)
        assert ndc[0] * W == pytest.approx(px + 0.5, abs=2e-3)
        assert ndc[1] * HT == pytest.approx(py + 0.5, abs=2e-3)
        assert _apply(w2c, x)[2] == pytest.approx(3.7 * d.dot(n), rel=1e-5)
        assert int(math.floor(ndc[0] * W)) == px and int(math.floor(ndc[1] * HT)) == py


def test_premultiplied_rgba_reads_back_unchanged(rendered):
    img, path, spec = rendered
    assert spec.channelnames == ("R", "G", "B", "A")
    assert all(str(t) == "float" for t in (spec.channelformats or [spec.format]))
    assert img.alpha.max() > 0.5                         # a real image, not an empty one
    px = oiio.ImageInput.open(str(path)).read_image("float")
    assert np.array_equal(np.asarray(px, np.float32).view(np.uint32), img.rgba.view(np.uint32))
    back = read_exr(path)
    assert np.array_equal(back.rgba.view(np.uint32), img.rgba.view(np.uint32))
    assert back.attributes["worldToCamera"].shape == (4, 4)


def test_paths_are_written_relative_to_the_exr(tmp_path):
    script = tmp_path / "scripts" / "cloud.vol"
    script.parent.mkdir()
    script.write_text("")
    img = Image(np.zeros((2, 2, 4), np.float32), {"vdsl.source": str(script)},
                {"vdsl.source": Path(script), "n": 3, "x": 0.25, "v": (1, 2, 3)})
    out = img.write(tmp_path / "renders" / "f.exr")
    spec = oiio.ImageInput.open(str(out)).spec()
    assert _attr(spec, "vdsl.source") == ("string", "../scripts/cloud.vol")
    assert _attr(spec, "n") == ("int", 3)
    assert _attr(spec, "x") == ("float", 0.25)
    assert _attr(spec, "v")[0] == "vector"
