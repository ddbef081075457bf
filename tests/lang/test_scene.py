"""Scene blocks: settings, defaults, ranges, cross-checks."""
import math

import pytest

from vdsl.core.errors import VolNameError, VolValueError
from vdsl.model import values as V
from vdsl.lang.scene import RenderSettings

from .conftest import checked, errors, one_error

CAM = "camera c { eye = (0, 0, 4) }\n"


def test_full_scene():
    c = checked("sdf b = sphere()\n"
                "volume v { density = ramp(b, 0, 0.1); color = rgb(1, 0.5, 0); "
                "emission = rgb(0.1, 0, 0); bounds = aabb((-1,-1,-1), (1,1,1)) }\n"
                "volume w { density = 0.5 * mask(b) }\n"
                "light k { position = (4, 6, 3); color = rgb(1, 1, 1) * 10; shadow = dsm(voxel = 0.02) }\n"
                "light f { position = (0, 6, 0); shadow = none }\n"
                "camera main { eye = (0, 0.5, 4.5); fov = 40 deg; aspect = 16/9; near = 0.1; far = 20 }\n"
                "render { width = 320; height = 180; step = 0.02; kappa = 8; phase = ff(3.5, 1.1);"
                " transmittance = sampled(8); jitter = true; threshold = 0.001; precision = float64 }")
    v, w = c.volumes
    assert v.name == "v" and c.kind(v.density) == "scalar" and c.kind(v.color) == "color"
    assert v.bounds == V.AABB((-1.0,) * 3, (1.0,) * 3) and v.emission is not None
    assert w.emission is None and w.bounds is None and c.kind(w.color) == "color"
    assert c.bound(w.color).form == "rgb"          # the default rgb(1, 1, 1) is a checked node
    k, f = c.lights
    assert k.color == (10.0, 10.0, 10.0) and k.shadow == V.Shadow("dsm", 0.02)
    assert f.color == (1.0, 1.0, 1.0) and f.shadow == V.Shadow("none")
    cam = c.camera
    assert cam.fov == pytest.approx(math.radians(40)) and cam.aspect == pytest.approx(16 / 9)
    assert cam.look_at == (0.0, 0.0, 0.0) and cam.up == (0.0, 1.0, 0.0)
    r = c.render
    assert (r.width, r.height, r.step, r.kappa) == (320, 180, 0.02, 8.0)
    assert r.phase == V.Phase("ff", None, 3.5, 1.1) and r.transmittance == V.Transmittance("sampled", 8)
    assert r.jitter is True and r.threshold == 0.001 and r.precision == "float64"
    assert r.spans["kappa"].line == 7 and v.spans["density"].line == 2


def test_defaults_without_blocks():
    c = checked("sdf b = sphere()")
    assert c.camera is None and c.volumes == [] and c.lights == []
    assert c.render == RenderSettings()


def test_default_aspect_from_render():
    c = checked(CAM + "render { width = 200; height = 100 }")
    assert c.camera.aspect == 2.0


@pytest.mark.parametrize("text, expect", [
    ("camera c { eye = (0,0,4); fov = 180 deg }", "(0 deg, 180 deg)"),
    ("camera c { eye = (0,0,4); fov = 40 }", "without 'deg' is in radians"),
    ("camera c { eye = (0,0,4); aspect = 0 }", "> 0"),
    ("camera c { eye = (0,0,4); near = -1 }", ">= 0"),
    ("camera c { eye = (0,0,4); near = 2; far = 1 }", "greater than near"),
    ("camera c { eye = (0,0,0) }", "must differ from 'eye'"),
    ("camera c { eye = (0,4,0); up = (0,1,0) }", "parallel"),
    ("render { width = 0 }", "in [1, 16384]"),
    ("render { height = 10.5 }", "integer"),
    ("render { step = 0 }", "> 0"),
    ("render { kappa = -1 }", ">= 0"),
    ("render { phase = hg(1) }", "(-1, 1)"),
    ("render { phase = ff(3.5, 1) }", "> 1"),
    ("render { transmittance = sampled(0) }", "[1, 1024]"),
    ("render { threshold = 1 }", "[0, 1)"),
    ("render { jitter = 1 }", "true | false"),
    ("render { phase = isotropic(); transmittance = cubic }", "constant | linear | sampled"),
    ("light l { position = (1,1,1); color = rgb(-1, 1, 1) }", ">= 0"),
    ("light l { position = x }", "constant vector"),
    ("light l { position = (1,1,1); color = (1, 1, 1) }", "constant color"),
    ("light l { position = (1,1,1); shadow = dsm(voxel = 0) }", "> 0"),
    ("volume v { density = -2 }", ">= 0"),
    ("volume v { density = x }", "must be a scalar, got a vector"),
    ("volume v { density = 1; color = 0.5 }", "rgb(r, g, b)"),
    ("volume v { density = 1; bounds = (1, 1, 1) }", "aabb"),
])
def test_setting_errors(text, expect):
    e = one_error(text)
    assert expect in e.message, e.message


@pytest.mark.parametrize("text, expect", [
    ("render { widht = 3 }", "did you mean 'width'?"),
    ("camera c { eye = (0,0,4); lookat = (0,0,0) }", "did you mean 'look_at'?"),
    ("volume v { densty = 1 }", "did you mean 'density'?"),
    ("light l { position = (1,1,1); shadow = marhc }", "did you mean 'march'?"),
    ("render { phase = hgg(0.3) }", "did you mean 'hg'?"),
])
def test_unknown_settings_suggest(text, expect):
    errs = errors(text)
    assert any(isinstance(e, VolNameError) and expect in e.message for e in errs), \
        [e.message for e in errs]


def test_structure_errors():
    assert "needs a 'density'" in one_error("volume v { color = rgb(1,1,1) }").message
    assert "needs a 'eye'" in one_error("camera c { fov = 40 deg }").message
    assert "only one camera" in one_error(CAM + "camera d { eye = (0, 0, 5) }").message
    assert "only one render" in one_error("render { }\nrender { }").message
    assert "already defined" in one_error("volume v { density = 1 }\nvolume v { density = 2 }").message
    assert "set twice" in one_error("render { width = 1; width = 2 }").message


def test_bool_and_words():
    c = checked("render { jitter = false; transmittance = linear; phase = hg }")
    assert c.render.jitter is False and c.render.phase == V.Phase("hg", 0.0)
    c = checked("light l { position = (1,2,3); shadow = dsm }")
    assert c.lights[0].shadow == V.Shadow("dsm", 0.05)
    assert "needs arguments" in one_error("render { phase = ff }").message


def test_settings_are_per_block_errors():
    errs = errors("render { width = 0; height = 0; kappa = -1 }\ncamera c { eye = (0,0,0); fov = 0 }")
    # three render settings and the camera's fov; camera cross-checks wait for valid settings
    assert len(errs) == 4
