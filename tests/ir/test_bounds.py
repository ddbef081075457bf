"""Bounds inference: the inferred AABB contains every point of positive density (sampled)."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vdsl
from vdsl.scene.bounds import infer_bounds
from vdsl.scene.volumes import lower_volumes

SHAPES = [
    "sphere(radius = {r}, center = ({a}, {b}, {c}))",
    "box(radius = {r}, q = 2)",
    "translate(torus(r_major = {r}, r_minor = 0.2), ({a}, {b}, {c}))",
    "cylinder(radius = {r}) + (-abs(x.z) + 1)",
    "scale(ellipse(r_major = {r}, r_minor = 0.3), 1.5, about = ({a}, {b}, {c}))",
]
COMBINE = ["union({0}, {1})", "intersect({0}, {1})", "cutout({0}, {1})", "{0} + 0.3 * sin(5 * x.x)",
           "blinn({0}, {1}, s = 0.2, beta = 1.5)", "{0} + 0.2 * perlin(seed = 3)"]


@st.composite
def densities(draw):
    def shape():
        t = draw(st.sampled_from(SHAPES))
        return "(" + t.format(r=draw(st.floats(0.2, 1.2)), a=draw(st.floats(-1, 1)),
                              b=draw(st.floats(-1, 1)), c=draw(st.floats(-1, 1))) + ")"
    f = shape()
    for _ in range(draw(st.integers(0, 2))):
        f = draw(st.sampled_from(COMBINE)).format(f, shape())
    return f"ramp({f}, 0, 0.1)"


def _bounds(density):
    prog = vdsl.loads(f"volume v {{ density = {density} }}")
    node = lower_volumes(prog)[0][0].s
    return prog, node, infer_bounds(node)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(densities(), st.integers(0, 1000))
def test_every_positive_sample_lies_in_the_inferred_box(density, seed):
    prog, node, b = _bounds(density)
    if b is None:        # no finite bound proven: the renderer asks for bounds (tested below)
        return
    lo, hi = np.array(b[0]), np.array(b[1])
    rng = np.random.default_rng(seed)
    pts = np.concatenate([rng.uniform(-4, 4, size=(20000, 3)),
                          rng.uniform(lo - 0.2, hi + 0.2, size=(20000, 3))])
    from vdsl.ir.evaluate import evaluate
    (rho,) = evaluate([node], pts)
    inside = np.all((pts >= lo) & (pts <= hi), axis=1)
    assert not np.any((rho > 0) & ~inside), density


def test_a_sphere_gets_a_tight_box():
    _, _, (lo, hi) = _bounds("ramp(sphere(radius = 1), 0, 0.1)")
    assert np.all(np.array(lo) >= -1.1) and np.all(np.array(hi) <= 1.1)
    assert np.all(np.array(lo) <= -1) and np.all(np.array(hi) >= 1)


def test_unbounded_density_asks_for_bounds():
    prog = vdsl.loads("volume v { density = ramp(x.x, 0, 1) }\ncamera c { eye = (0, 0, 4) }")
    with pytest.raises(vdsl.VolError, match="bounds = aabb"):
        vdsl.render(prog, width=4, height=4)
