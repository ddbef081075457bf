"""Point-light fall-off (issue 19 §1, `light { falloff = none | linear | inverse_square | cubic }`): radiance c^L / D^p, p = 0 the
seed's eq. 3.4 (default), 2 inverse square. Closed form: a thin homogeneous slab of density rho
and thickness s on the view axis, lit from the side by a point light at distance d with no
shadow, isotropic phase and white scattering colour; the axis pixel is

    L = c^L / d^p * 1/(4 pi) * (1 - exp(-kappa rho s))

(the march's sum of T (1 - Delta T) telescopes to 1 - exp(-tau)), up to the distance varying
over the slab, D(u)^2 = d^2 + (s/2 - u)^2: that part is integrated exactly (the integral of
kappa rho exp(-kappa rho u) / D(u)^p over the slab, by a fine midpoint rule), on the C and
OpenCL marchers."""
from __future__ import annotations

import math

import numpy as np
import pytest

import vdsl
from tests.runtime import _march_helpers as H
from vdsl.model.scene import Camera, Light, RenderSettings
from vdsl.model.values import AABB, Shadow
from vdsl.runtime.march import compile_scene

RHO, S, KAPPA = 2.0, 0.01, 6.0
SLAB = AABB((-0.05, -0.05, -S / 2), (0.05, 0.05, S / 2))
CAM = Camera(eye=(0.0, 0.0, 3.0), look_at=(0.0, 0.0, 0.0), fov=math.radians(10.0))
SETTINGS = RenderSettings(width=3, height=3, step=0.002, kappa=KAPPA)   # pixel (1, 1): the axis
COLOR = (2.0, 3.0, 5.0)


@pytest.fixture(scope="module", params=["c", "opencl"])
def scene(request):
    return compile_scene(H.prelude(f"return {RHO};", lights=1), request.param, **(
        {"threads": 1} if request.param == "c" else {}))


def _axis_pixel(scene, d, p, shadow="none"):
    light = Light((d, 0.0, 0.0), COLOR, shadow=Shadow(shadow), falloff=p)
    img = scene.render(CAM, [SLAB], [light], SETTINGS)
    return img.rgba[1, 1].astype(np.float64)


@pytest.mark.parametrize("p", [0, 1, 2, 3])
def test_single_scatter_follows_the_closed_form(scene, p):
    for d in (0.5, 1.0, 2.0, 4.0):
        got = _axis_pixel(scene, d, p)
        alpha = 1 - math.exp(-KAPPA * RHO * S)
        u = (np.arange(200_000) + 0.5) * (S / 200_000)
        k = KAPPA * RHO
        w = np.sum(k * np.exp(-k * u) * (d * d + (S / 2 - u) ** 2) ** (-p / 2)) * (S / 200_000)
        assert w == pytest.approx(alpha / d ** p, rel=2e-4)      # the thin-slab form
        want = np.array(COLOR) / (4 * math.pi) * w
        np.testing.assert_allclose(got[:3], want, rtol=3e-5)
        assert got[3] == pytest.approx(alpha, rel=1e-5)


def test_inverse_square_ratio_with_shadows(scene):
    """With a secondary march the light's transmittance is the same at every distance along
    one direction (the path through the slab is the same): the ratio is (d2/d1)^2 exactly."""
    a = _axis_pixel(scene, 1.0, 2, shadow="march")
    b = _axis_pixel(scene, 3.0, 2, shadow="march")
    np.testing.assert_allclose(a[:3] / b[:3], 9.0, rtol=3e-5)
    none = _axis_pixel(scene, 1.0, 0, shadow="march")
    far = _axis_pixel(scene, 3.0, 0, shadow="march")
    np.testing.assert_allclose(none[:3], far[:3], rtol=3e-5)   # the seed: no fall-off


def test_falloff_is_a_checked_light_setting():
    base = ("sdf ball = sphere(radius = 1.0)\nvolume v { density = ramp(ball, 0, 0.1) }\n"
            "camera c { eye = (0, 0, 4) }\n")
    for word, p in (("none", 0), ("linear", 1), ("inverse_square", 2), ("cubic", 3)):
        prog = vdsl.loads(base + f"light l {{ position = (2, 2, 2); falloff = {word} }}\n")
        assert prog.checked.lights[0].falloff == p
    assert vdsl.loads(base + "light l { position = (2, 2, 2) }\n").checked.lights[0].falloff == 0
    for bad in ("2", "inverse_sqare"):
        with pytest.raises(vdsl.VolError) as e:
            vdsl.loads(base + f"light l {{ position = (2, 2, 2); falloff = {bad} }}\n")
        assert e.value.span.line == 4 and "falloff" in str(e.value) and "inverse_square" in str(e.value)
    with pytest.raises(vdsl.VolError, match="light { falloff"):     # the word elsewhere
        vdsl.loads(base + "light l { position = (2, 2, 2) }\nscalar s = inverse_square\n")
    from vdsl.runtime.abi import make_params
    with pytest.raises(ValueError, match="falloff"):
        make_params(CAM, [SLAB], [Light((1, 0, 0), falloff=5)], SETTINGS)
