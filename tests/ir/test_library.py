"""The implicit library, noise and surface maps against their definitions (seed ch. 2, 6, 10)."""
import math

import numpy as np
import pytest

import vdsl

PTS = np.random.default_rng(5).uniform(-2, 2, size=(400, 3))


def field(src, name, backend="numpy"):
    return vdsl.loads(src).field(name, backend=backend)


SDFS = {
    "sphere": "sphere(radius = 0.7, center = (0.1, 0.2, -0.3))",
    "plane": "plane(point = (0, 0.2, 0), normal = (1, 2, 2))",
    "cylinder": "cylinder(radius = 0.5, axis = (1, 1, 0))",
    "translated": "translate(sphere(radius = 1), (0.5, 0, 0))",
    "rotated": "rotate(cylinder(radius = 0.4, axis = (0, 0, 1)), axis = (1, 0, 0), angle = 30 deg)",
    "scaled": "scale(sphere(radius = 0.5), 3)",
    "dilated": "sphere(radius = 1) + 0.25",
    "negated": "-sphere(radius = 1)",
}


@pytest.mark.parametrize("name", SDFS)
def test_sdfs_have_unit_gradient(name):
    f = field(f"sdf d = {SDFS[name]}", "d")
    g = f.grad(PTS)
    n = np.linalg.norm(g, axis=1)
    assert np.allclose(n, 1.0, atol=1e-12)


@pytest.mark.parametrize("name", SDFS)
def test_field_vanishes_at_the_closest_point(name):
    prog = vdsl.loads(f"sdf d = {SDFS[name]}\nvector c = cpt(d)\nscalar r = d(cpt(d))")
    assert np.allclose(prog.field("r", backend="numpy")(PTS), 0.0, atol=1e-12)


def test_sphere_matches_eq_2_1_and_5_2():
    f = field("sdf d = sphere(radius = 1.0)", "d", backend="c")
    r = np.linalg.norm(PTS, axis=1)
    assert np.allclose(f(PTS), 1 - r, atol=1e-6)
    assert np.allclose(f.grad(PTS), -PTS / r[:, None], atol=1e-6)


IMPLICITS = {
    "ellipse": "ellipse(r_major = 1.2, r_minor = 0.6, axis = (0, 1, 0))",
    "torus": "torus(r_major = 1.0, r_minor = 0.35)",
    "box": "box(radius = 0.8, q = 3)",
    "steiner": "steiner()",
}


@pytest.mark.parametrize("name", IMPLICITS)
def test_inpt_converges_onto_the_surface(name):
    """Near the surface INPT lands on it (|f| < threshold); the residual f(inpt(x)) is the report."""
    src = f"scalar f = {IMPLICITS[name]}\nvector p = inpt(f, threshold = 1e-6, iterations = 24)\nscalar res = f(p)"
    prog = vdsl.loads(src)
    f, res = prog.field("f", backend="numpy"), prog.field("res", backend="numpy")
    g = np.linalg.norm(f.grad(PTS), axis=1)
    near = np.abs(f(PTS)) < 0.3 * g           # within ~0.3 of the surface, by the local slope
    near &= g > 1e-2
    assert near.sum() > 20
    r = np.abs(res(PTS[near]))
    assert np.mean(r < 1e-6) > 0.95, np.sort(r)[-5:]


def test_inpt_reports_non_convergence_at_a_critical_point():
    """At the centre of an ellipse |∇f| = 0: the point stays, and the residual says so."""
    src = f"scalar f = {IMPLICITS['ellipse']}\nscalar res = f(inpt(f))"
    assert field(src, "res")(np.zeros((1, 3)))[0] == pytest.approx(1.0)


def test_redistance_gives_an_sdf_of_the_ellipse_near_its_surface():
    src = f"scalar f = {IMPLICITS['ellipse']}\nsdf d = redistance(f, threshold = 1e-8, iterations = 30)"
    prog = vdsl.loads(src)
    f, d = prog.field("f", backend="numpy"), prog.field("d", backend="numpy")
    pts = PTS[(np.abs(f(PTS)) < 0.2)]
    assert np.all(np.sign(d(pts)) == np.sign(f(pts)))
    # on the y axis the ellipse's surface is at y = 1.2: the distance is exact there
    axis = np.array([[0, 1.0, 0], [0, 1.3, 0], [0, -1.1, 0]])
    assert np.allclose(d(axis), [0.2, -0.1, 0.1], atol=1e-9)


def test_cone_is_table_2_1_piecewise():
    f = field("scalar c = cone(axis = (0, 0, 1), height = 2, angle = 30 deg)", "c")
    p = np.array([[0, 0, -0.5], [0, 0, 2.5], [0.1, 0, 1.0], [1.0, 0, 0.5]])
    zc = p[:, 2] - np.linalg.norm(p, axis=1) * math.cos(math.radians(30))
    want = np.where(p[:, 2] < 0, p[:, 2], np.where(p[:, 2] > 2, 2 - p[:, 2], zc))
    assert np.allclose(f(p), want)


def test_icosahedron_outer_condition():
    f = field("scalar i = icosahedron()", "i")
    far = np.array([[6.0, 0, 0], [0, 0, -7.0]])
    assert np.allclose(f(far), -1.8 * math.pi)
    T = (1 + math.sqrt(5)) / 2
    x, y, z = 0.3, -0.2, 0.5
    want = (math.cos(x + T * y) + math.cos(x - T * y) + math.cos(y + T * z) + math.cos(y - T * z)
            + math.cos(z - T * x) + math.cos(z + T * x) - 2)
    assert f(np.array([[x, y, z]]))[0] == pytest.approx(want)


def test_fractal_normalisation_keeps_the_range():
    """eq. 6.1 with N terms and (1-r)/(1-r^N): a constant 'noise' of 1 sums to exactly 1."""
    f = field("scalar one = 1 + 0 * x.x\nscalar s = fractal(one, octaves = 5, roughness = 0.6)", "s")
    assert np.allclose(f(PTS), 1.0)


def test_blinn_blend_never_overflows_and_keeps_the_sign_of_eq_2_13():
    src = ("sdf a = sphere(radius = 1)\nsdf b = sphere(radius = 1, center = (1.5, 0, 0))\n"
           "scalar h = blinn(a, b, s = 0.01, beta = 0.5)")
    f = field(src, "h", backend="c")
    pts = np.concatenate([PTS, [[0, 0, 0], [100, 0, 0]]])
    v = f(pts)
    assert np.all(np.isfinite(v))
    a = 1 - np.linalg.norm(pts, axis=1)
    b = 1 - np.linalg.norm(pts - [1.5, 0, 0], axis=1)
    with np.errstate(over="ignore"):
        naive = np.exp(a / 0.01) + np.exp(b / 0.01) - 0.5
    ok = np.isfinite(naive) & (np.abs(naive) > 1e-9)
    assert np.all(np.sign(v[ok]) == np.sign(naive[ok]))
    assert v[-2] > 0                      # inside, where the naive form overflows to inf


def test_perlin_gradient_is_analytic_and_continuous():
    f = field("scalar n = perlin(seed = 3)", "n")
    p = np.random.default_rng(1).uniform(-4, 4, (300, 3))
    h = 1e-6
    fd = np.stack([(f(p + h * e) - f(p - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    assert np.allclose(f.grad(p), fd, atol=1e-7)
    lattice = np.array([[1.0, 2.0, 3.0], [-2.0, 0.0, 5.0]])
    assert np.allclose(f(lattice), 0.0)   # gradient noise vanishes on the lattice
