"""The declaration in the language: check output, errors, attribute expressions, frame,
determinism across chunk sizes, and randomness keyed by guide id."""
from __future__ import annotations

import numpy as np
import pytest

import vdsl
from vdsl.lang.check import check, describe
from vdsl.lang.parse import parse
from tests.particles._util import children, guides


def test_describe_lists_particles():
    c = check(parse('particles g = read("a.ply")\nsdf b = sphere()\n'
                    'particles k = children(g, count = 3, method = box_fill)'))
    assert describe(c) == [("g", "particles"), ("b", "sdf"), ("k", "particles")]
    assert "g" not in c.kinds and set(c.particles) == {"g", "k"}


def test_summary_gives_count_and_attributes():
    prog = vdsl.loads("particles g = external()\nparticles k = children(g, count = 5, method = "
                      "sphere_fill, heat = rand(1))", particles={"g": guides(7)})
    assert prog.particle_summary("k").startswith("particles  35 points: position, radius, color")
    assert "heat" in prog.particle_summary("k") and "guide" in prog.particle_summary("k")


@pytest.mark.parametrize("src,where,what", [
    ("particles k = children(g, count = 3, method = box_fill(size = index))", "index))",
     "'index' is a per-child value"),
    ("particles k = children(g, count = 3, method = box_fill, radius = sphere())", "sphere(",
     "sphere() makes a field"),
    ("particles k = children(g, count = 3, method = box_fill, radius = position)", "position)",
     "attribute 'radius' is scalar, but this is vector"),
    ("particles k = children(g, count = 3, method = box_fill, radius = b)", "b)",
     "'b' is a field: evaluate it at a point"),
    ("particles k = children(g, count = 3, method = box_fill, radius = radiuss)", "radiuss",
     "unknown name 'radiuss' (did you mean 'radius'?)"),
    ("particles k = children(g, count = 3, method = surface_walk(field = v))", "v))",
     "'v' is vector, not a scalar or sdf field"),
    ("particles k = children(g, count = 3, method = box_fill, id = 1)", "id =",
     "'id' is assigned by vdsl"),
    ("particles k = children(g, method = box_fill)", "children(", "children() needs a count"),
    ("scalar h = g", "g", "'g' is a particles set, not a field"),
])
def test_errors_are_located(src, where, what):
    where = f"3:{src.index(where) + 1}"
    text = f"particles g = external()\nsdf b = sphere()\n{src}\nvector v = x"
    with pytest.raises(vdsl.VolError) as ei:
        vdsl.loads(text, particles={"g": guides(3)})
    assert f"<string>:{where}: error: " in ei.value.format_all() and what in ei.value.format_all()


def test_child_radius_of_the_appendix_and_attribute_expressions():
    kids, g, _ = children("count = 100, method = sphere_fill, radius = 0.3 * radius / pow(count, 1/3), "
                          "color = rgb(1, 0.5, 0) * (0.5 + rand(3)), heat = index + 10 * level0",
                          pre="param level0 = 2")
    assert np.allclose(kids["radius"], 0.3 / 100 ** (1 / 3))
    c = kids["color"]
    assert np.all((c[:, 0] > 0.5) & (c[:, 0] < 1.5)) and np.allclose(c[:, 1], 0.5 * c[:, 0])
    assert np.array_equal(kids["heat"], np.tile(np.arange(100.0), len(g["position"])) + 20)
    u = c[:, 0] - 0.5
    assert abs(u.mean() - 0.5) < 0.01 and abs(u.var() - 1 / 12) < 0.003
    assert np.array_equal(kids["id"], np.repeat(g["id"], 100) * 100 + np.tile(np.arange(100), len(g["id"])))
    assert np.array_equal(kids["velocity"], np.repeat(g["velocity"], 100, axis=0))   # inherited


def test_field_evaluated_at_children():
    kids, g, _ = children("count = 10, method = sphere_fill, heat = ball(position + offset)", guides(50, 1.0),
                          pre="sdf ball = sphere(radius = 2)")
    assert np.allclose(kids["heat"], 2 - np.linalg.norm(kids["position"], axis=1))


def test_frame_moves_a_pulse_along_a_curve():
    """The appendix's pulse: spread = min + (max - min) / cosh((s - speed*frame)/w) along a curve;
    written with exp here. Its peak moves speed*frame along the curve."""
    line = ("count = 400, method = curve(length = 8, curvature = 0.5), "
            "radius = 0.01 + 0.1 * 2 / (exp((arclength - 0.5 * frame) / 0.3) + exp(-(arclength - 0.5 * frame) / 0.3))")
    for frame in (2.0, 6.0, 10.0):
        kids, g, _ = children(line, guides(3), frame=frame)
        r = kids["radius"].reshape(3, 400)
        s = kids["arclength"].reshape(3, 400)
        peak = s[0, np.argmax(r[0])]
        assert abs(peak - 0.5 * frame) <= 8 / 400


@pytest.mark.parametrize("method", [
    "random_walk(step = 0.1, mixin = 0.7)", "levy_flight", "sphere_fill", "cauliflower(clumps = 3, levels = 2)",
    "fill_walk(field = blob, step = 0.3)", "surface_walk(field = blob)", "implicit_fill(field = blob)"])
def test_chunking_does_not_change_children(method):
    count = "" if method.startswith("cauliflower") else "count = 30, "
    g = guides(37, spread=0.3)
    prog = vdsl.loads(f"particles g = external()\nscalar blob = 1 - dot(x, x) / 4\n"
                      f"particles k = children(g, {count}method = {method}, heat = rand(0))",
                      particles={"g": g})
    ref = prog.particles("k")
    for chunk in (1, 5, 36):
        out = prog.particles("k", chunk=chunk)
        for key in ref:
            assert np.array_equal(out[key], ref[key]), (chunk, key)


def test_children_follow_their_guide_id_not_its_row():
    g = guides(20, spread=1.0)
    perm = np.random.default_rng(5).permutation(20)
    h = {k: v[perm] for k, v in g.items()}
    a, _, _ = children("count = 8, method = random_walk, heat = rand(2)", g)
    b, _, _ = children("count = 8, method = random_walk, heat = rand(2)", h)
    for key in ("position", "heat", "id"):
        A = a[key].reshape(20, 8, -1)
        B = b[key].reshape(20, 8, -1)
        assert np.array_equal(A[perm], B)
    # and a different seed gives different children
    c, _, _ = children("count = 8, method = random_walk, seed = 1", g)
    assert not np.allclose(c["position"], a["position"])
