"""grad, composition, transforms (table 1.1) and which operations keep an sdf an sdf."""
import pytest

from vdsl.core.errors import VolKindError
from vdsl.lang.kinds import KINDS

from .conftest import checked, kind_of, one_error

DECLS = {"s": "scalar", "v": "vector", "m": "matrix", "c": "color", "d": "sdf"}


@pytest.mark.parametrize("arg, want", [("s", "vector"), ("d", "vector"), ("v", "matrix")])
def test_grad(arg, want):
    assert kind_of(f"grad({arg})", DECLS) == want


@pytest.mark.parametrize("arg, kind", [("c", "color"), ("m", "matrix")])
def test_grad_of_color_or_matrix_says_why(arg, kind):
    with pytest.raises(VolKindError) as info:
        kind_of(f"grad({arg})", DECLS)
    assert f"grad() of a {kind} field is not defined" in info.value.message
    assert "never needed" in info.value.message


@pytest.mark.parametrize("k", KINDS)
def test_composition_keeps_kind_except_sdf(k):
    want = "scalar" if k == "sdf" else k
    assert kind_of({"scalar": "s", "vector": "v", "matrix": "m", "color": "c", "sdf": "d"}[k]
                   + "(cpt(d))", DECLS) == want


def test_composition_needs_one_vector():
    with pytest.raises(VolKindError, match="needs a vector field X"):
        kind_of("s(s)", DECLS)
    with pytest.raises(VolKindError, match="takes one vector field"):
        kind_of("s(x, x)", DECLS)


def test_compose_bound():
    c = checked("scalar n = perlin()\nscalar m = n(x * 2)")
    call = c.decls["m"].value
    b = c.bound(call)
    assert b.form == "compose" and b.args["f"] is call.callee and b.args["X"] is call.args[0].value
    assert c.resolve(call.callee) == ("decl", "n")


@pytest.mark.parametrize("form", ["translate(F, (1, 0, 0))", "rotate(F, (0, 0, 1), 30 deg)",
                                  "scale(F, 2)", "scale(F, (2, 2, 2))",
                                  "scale(F, 0.5, about = (1, 0, 0))"])
@pytest.mark.parametrize("k", KINDS)
def test_transforms_keep_kind(form, k):
    name = {"scalar": "s", "vector": "v", "matrix": "m", "color": "c", "sdf": "d"}[k]
    assert kind_of(form.replace("F", name), DECLS) == k


@pytest.mark.parametrize("k, want", [("s", "scalar"), ("v", "vector"), ("m", "matrix"),
                                     ("c", "color"), ("d", "scalar")])
def test_nonuniform_scale(k, want):
    assert kind_of(f"scale({k}, (1, 2, 1))", DECLS) == want


def test_nonuniform_scale_diagnostic():
    e = one_error("sdf egg = translate(scale(sphere(), (1, 2, 1)), (0, 1, 0))")
    assert isinstance(e, VolKindError)
    assert "declared sdf" in e.message and "not uniform" in e.message
    assert "(1, 2, 1)" in e.message
    assert (e.line, e.column) == (1, 21)  # points at the scale() call


@pytest.mark.parametrize("text, want", [
    ("redistance(s)", "sdf"), ("as_sdf(s)", "sdf"), ("redistance(d)", "sdf"),
    ("union(d, d)", "scalar"), ("intersect(d, d, d)", "scalar"), ("cutout(d, d)", "scalar"),
    ("shell(d, 0.1)", "scalar"), ("abs(d)", "scalar"), ("d * d", "scalar"),
    ("d + abs(perlin())", "scalar"), ("stamp(d)", "scalar"), ("stamp(c)", "color"),
    ("sphere()", "sdf"), ("plane()", "sdf"), ("cylinder()", "sdf"), ("box()", "scalar"),
    ("torus(2, 1)", "scalar"), ("ellipse(2, 1)", "scalar"), ("cone()", "scalar"),
    ("icosahedron()", "scalar"), ("steiner()", "scalar"), ("fractal(perlin())", "scalar"),
    ("fractal(v)", "vector"), ("fractal(d)", "scalar"), ("terrain(perlin())", "scalar"),
    ("cpt(d)", "vector"), ("npt(s)", "vector"), ("inpt(s)", "vector"), ("cpt(redistance(s))", "vector"),
    ("cpt(-d)", "vector"), ("cpt(d + 1)", "vector"),
])
def test_form_results(text, want):
    assert kind_of(text, DECLS) == want


@pytest.mark.parametrize("arg", ["s", "box()", "union(d, d)", "d + x.x", "scale(d, (1,2,3))"])
def test_cpt_demands_sdf(arg):
    with pytest.raises(VolKindError) as info:
        kind_of(f"cpt({arg})", DECLS)
    msg = info.value.message
    assert msg.startswith("cpt() needs an sdf") and "npt" in msg and "inpt" in msg
    assert "redistance" in msg


def test_scalar_never_accepted_as_sdf():
    e = one_error("sdf b = box()")
    assert "never accepted as an sdf" in e.message and "as_sdf" in e.message


def test_sdf_accepted_as_scalar():
    c = checked("sdf b = sphere()\nscalar s = b\nscalar t = ramp(b, 0, 0.1)")
    assert c.kinds == {"b": "sdf", "s": "scalar", "t": "scalar"}


def test_union_diagnostic_explains_bound():
    e = one_error("sdf u = union(sphere(), plane())")
    assert "union() of sdfs is not a distance" in e.message and "bound" in e.message


def test_transform_bound_conventions():
    c = checked("sdf r = rotate(sphere(), axis = (0, 0, 2), angle = 90 deg, about = (1, 0, 0))\n"
                "scalar s = scale(box(), (1, 2, 3))\nsdf t = translate(sphere(), (1, 2, 3))")
    r = c.bound(c.decls["r"].value).args
    assert r["axis"] == (0.0, 0.0, 1.0) and r["angle"] == pytest.approx(1.5707963267948966)
    assert r["about"] == (1.0, 0.0, 0.0)
    assert c.bound(c.decls["s"].value).args["t"] == (1.0, 2.0, 3.0)
    assert c.bound(c.decls["t"].value).args["by"] == (1.0, 2.0, 3.0)


def test_scale_zero_is_an_error():
    assert "nonzero" in one_error("sdf a = scale(sphere(), 0)").message
