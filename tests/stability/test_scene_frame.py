"""Scenes far from the origin: the scene frame (vdsl/scene/frame.py, docs/stability.md §7).

The truth for a far scene is the same scene at the origin: a translation changes nothing in
the mathematics, so a float32 render at (D, D, D) must equal the float32 render at 0 to far
better than the ulp(D) of float32 world coordinates (0.0625 at 1e6)."""
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import vdsl
from vdsl.ir.evaluate import evaluate
from vdsl.ir.node import topo_order
from vdsl.rendering.frame import render
from vdsl.scene.frame import frame_volumes
from vdsl.scene.volumes import lower_volumes
from vdsl.scene.frame import frame_origin, scene_origin

from ._util import FAST


def script(D: float, light: bool = True, extra: str = "", shadow: str = "march") -> str:
    c = f"({D!r}, {D!r}, {D!r})"
    lit = (f"light key {{ position = ({D + 3!r}, {D + 4!r}, {D + 2!r}); color = rgb(1, 1, 1) * 4; "
           f"shadow = {shadow} }}") if light else ""
    return f"""
sdf ball = sphere(center = {c}, radius = 1)
sdf bump = translate(sphere(radius = 0.4), ({D + 0.8!r}, {D + 0.3!r}, {D!r}))
scalar d = ramp(union(ball, bump), 0, 0.3)
volume cloud {{
  density = 2 * d
  color = rgb(0.9, 0.8, 0.7)
  emission = rgb(0.2, 0.3, 0.4) * d
  bounds = aabb(({D - 1.5!r}, {D - 1.5!r}, {D - 1.5!r}), ({D + 1.5!r}, {D + 1.5!r}, {D + 1.5!r}))
}}
{lit}
camera main {{ eye = ({D + 1!r}, {D + 0.5!r}, {D + 4.5!r}); look_at = {c}; fov = 40 deg; near = 0.1; far = 20 }}
render {{ width = 24; height = 16; step = 0.02; kappa = 3 }}
{extra}"""


def test_origin_is_identity_near_zero_and_float32_far_away():
    assert frame_origin([((-1, -1, -1), (1, 1, 1))]) == (0.0, 0.0, 0.0)
    assert frame_origin([((9, 9, 9), (11, 11, 11))]) == (0.0, 0.0, 0.0)     # 10 < 16 * 1
    assert frame_origin([((-1, 0, 0), (1, float("inf"), 1))]) == (0.0, 0.0, 0.0)
    C = frame_origin([((1e6 - 1.5,) * 3, (1e6 + 1.7,) * 3)])
    assert all(float(np.float32(c)) == c for c in C)
    assert np.abs(np.array(C) - (1e6 + 0.1)).max() <= 1.6


def test_large_constants_cancel_in_the_frame():
    """sphere(center = C + c) becomes |X - c|: no constant of the frame's size remains, so no
    float32 arithmetic ever sees 1e6."""
    prog = vdsl.loads(script(1e6))
    assert scene_origin(prog) == (1e6, 1e6, 1e6)
    (dens, col, emi), = frame_volumes(prog)[0]
    consts = [abs(n.attr) for n in topo_order(list(dens.comps) + list(emi.comps)) if n.op == "const"]
    assert max(consts) < 10


def _hand_written(D: float) -> str:
    """Scaled and mixed coordinates with the offset written out, a plane through the far
    point, a rotation about it, and a sum across axes: each needs constants pulled out of
    products and sums to cancel against the frame's C."""
    return f"""
scalar a = 0.6 * x.x + 0.8 * x.y - {1.4 * D!r}
scalar b = (x.z - {D!r}) / 4 - (x.x - {D!r}) * 2
sdf p = plane(point = ({D!r}, {D!r}, {D!r}), normal = (1, 2, 2))
sdf r = rotate(translate(sphere(radius = 0.5), ({D + 0.5!r}, {D!r}, {D!r})), axis = (1, 1, 0), angle = 40 deg, about = ({D!r}, {D!r}, {D!r}))
scalar q = {2 * D!r} - x.x - x.y
volume v {{
  density = ramp(intersect(r, p) + 0.01 * a * b - (x.y - {D!r}) * -(x.z + {-D!r}) + 0.1 * q, 0, 0.2)
  color = rgb(1, 1, 1)
  bounds = aabb(({D - 1!r}, {D - 1!r}, {D - 1!r}), ({D + 1!r}, {D + 1!r}, {D + 1!r}))
}}
"""


@pytest.mark.parametrize("D", [1e4, 1e6])
def test_large_constants_cancel_through_products_and_sums(D):
    prog = vdsl.loads(_hand_written(D))
    assert scene_origin(prog) == (D, D, D)
    (dens, _, _), = frame_volumes(prog)[0]
    consts = [abs(n.attr) for n in topo_order(list(dens.comps)) if n.op == "const"]
    assert max(consts) < 10, sorted(consts)[-3:]


@FAST
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
def test_products_and_sums_in_the_frame_are_the_world_field(p):
    prog = vdsl.loads(_hand_written(1e3))
    C = np.array(scene_origin(prog))
    (world, _, _), = lower_volumes(prog)
    (frame, _, _), = frame_volumes(prog)[0]
    x = np.array([p])
    assert np.allclose(evaluate(list(frame.comps), x)[0], evaluate(list(world.comps), x + C)[0],
                       rtol=1e-9, atol=1e-9)


@FAST
@given(st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3))
def test_frame_field_is_the_world_field_translated(p):
    """f_frame(X) = f_world(C + X), the NumPy reference in float64 (D = 1e3: float64 keeps
    both sides well resolved)."""
    prog = vdsl.loads(script(1e3))
    C = np.array(scene_origin(prog))
    (world, _, _), = lower_volumes(prog)
    (frame, _, _), = frame_volumes(prog)[0]
    x = np.array([p])
    a = evaluate(list(frame.comps), x)[0]
    b = evaluate(list(world.comps), x + C)[0]
    assert np.allclose(a, b, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("backend,shadow", [("c", "march"), ("llvm", "march"), ("opencl", "march"),
                                            ("c", "dsm(voxel = 0.1)"), ("opencl", "dsm(voxel = 0.1)")])
@pytest.mark.parametrize("D", [1e4, 1e6])
def test_far_scene_renders_like_the_scene_at_the_origin(backend, shadow, D):
    """Float32, a light with a marched or DSM shadow, emission: the image at (D, D, D) equals
    the one at the origin. Without the frame the difference was 1.4e-3 at 1e4 (alpha 6.5e-3 at
    1e6), so the 2e-5 bound fails without it."""
    near = render(vdsl.loads(script(0.0, shadow=shadow)), backend=backend, progress=False)
    far = render(vdsl.loads(script(D, shadow=shadow)), backend=backend, progress=False)
    assert near.rgba[..., 3].max() > 0.5
    assert np.isfinite(far.rgba).all()
    assert np.abs(far.rgba - near.rgba).max() < 2e-5


def test_far_scene_nan_is_reported_at_its_world_location():
    """A NaN density is reported with the world position, not the frame's."""
    D = 1e5
    src = script(D, light=False).replace("density = 2 * d", f"density = 2 * d + log(x.x - {D!r} - 0.25)")
    img = render(vdsl.loads(src), backend="c", progress=False)
    assert img.nan_report
    loc = img.stats.first_nan[:3]
    assert math.isfinite(loc[0]) and abs(loc[0] - D) < 2 and abs(loc[1] - D) < 2


@pytest.mark.parametrize("backend", ["c", "llvm"])
def test_a_far_scene_refuses_world_objects(backend):
    """The compiled far scene takes frame coordinates: rendering it with world objects (the
    default origin) is an error, not a silently misplaced image."""
    from dataclasses import replace

    from vdsl.rendering.frame import compile_scene, scene_objects
    prog = vdsl.loads(script(1e6, light=False))
    scene, _ = compile_scene(prog, backend)
    camera, vols, lights, settings = scene_objects(prog)
    assert scene.origin == (1e6, 1e6, 1e6) == settings.origin
    with pytest.raises(ValueError, match="frame"):
        scene.render(camera, vols, lights, replace(settings, origin=(0.0, 0.0, 0.0)),
                     scene_data=getattr(scene, "scene_data", None))


def _box_script(D: float, density: str) -> str:
    return f"""
volume v {{
  density = {density}
  color = rgb(1, 1, 1)
  emission = rgb(1, 1, 1)
  bounds = aabb(({D - 1!r}, {D - 1!r}, {D - 1!r}), ({D + 1!r}, {D + 1!r}, {D + 1!r}))
}}
camera main {{ eye = ({D + 0.3!r}, {D + 0.2!r}, {D + 4!r}); look_at = ({D!r}, {D!r}, {D!r}); fov = 30 deg }}
render {{ width = 8; height = 8; step = 0.05; kappa = 1 }}
"""


def test_constants_never_move_past_non_affine_terms_regression():
    """Review counterexample: abs(x) - x is exactly 0 in world float32 (both sides round C + x
    alike); pulling C past abs gave -C + (abs(C + x) - x), off by ulp(1e6), and the density
    max(0, 1 - 100 (abs(x) - x)) = 1 rendered alpha 0 instead of 0.86. The frame scene at 1e6
    must render like the same box at 10 (no frame there: 10 < 16 x its half-size)."""
    dens = "max(0.0, 1 - 100 * (abs(x.x) - x.x)) + 0 * min(x.y, {D!r})"
    imgs = {D: render(vdsl.loads(_box_script(D, dens.format(D=D))), backend="c", progress=False)
            for D in (10.0, 1e6)}
    assert scene_origin(vdsl.loads(_box_script(1e6, dens.format(D=1e6)))) == (1e6, 1e6, 1e6)
    a10, a6 = imgs[10.0].rgba[..., 3], imgs[1e6].rgba[..., 3]
    assert a10.max() > 0.8
    assert np.abs(a6 - a10).max() < 1e-4


def test_folded_constants_stay_within_float32():
    """k1·(k2 + a) -> k1k2 + k1·a only when k1k2 is a float32: a constant that overflows to inf
    in float32 code would turn a finite product into inf·0 = NaN (review)."""
    D = 1e6
    prog = vdsl.loads(_box_script(D, f"ramp(1e30 * 1e30 * (x.x - {D!r} + 0.5) + 3e38 * (x.y - {D!r}), 0, 1)"))
    (world, _, _), = lower_volumes(prog)
    (frame, _, _), = frame_volumes(prog)[0]
    big = lambda fv: {abs(n.attr) for n in topo_order(list(fv.comps))
                      if n.op == "const" and abs(n.attr) > 3.4028234663852886e38}
    assert big(frame) <= big(world)
