"""The built-in forms table: completeness, binding, defaults and Bound conventions."""
import math
from pathlib import Path

import pytest

from vdsl.core.errors import VolError, VolNameError, VolValueError
from vdsl.model import values as V
from vdsl.lang.signatures import CONTEXT, FORMS, OPTIONAL, REQUIRED, FieldDefault, is_field_type

from .conftest import checked, kind_of, one_error

VDB_FILE = Path(__file__).resolve().parents[1] / "formats" / "data" / "openvdb12.vdb"

CONTRACT_FORMS = """exp log sqrt sin cos tan abs min max pow clamp dot cross outer length normalize
transpose union intersect cutout mask ramp blinn shell sphere ellipse torus box plane cone cylinder
icosahedron steiner translate scale rotate grad cpt npt inpt redistance as_sdf perlin fractal terrain
rgb mat stamp""".split()

TYPES = {"scalar", "sdf", "vector", "color", "matrix", "any", "number", "int", "vector3", "color3",
         "bool", "number|vector3", "grid", "aabb", "blend", "phase", "transmittance", "shadow",
         "precision", "scalar|vector", "scalar|color", "scalar|vector|color", "particles", "attribute",
         "solver", "text"}


def test_every_contract_form_exists():
    assert sorted(set(CONTRACT_FORMS) - set(FORMS)) == []


@pytest.mark.parametrize("name", sorted(FORMS))
def test_form_entry_complete(name):
    f = FORMS[name]
    assert f.doc and f.seed and f.group
    assert f.result in {"scalar", "vector", "matrix", "color", "sdf", "transform", "grad",
                        "same", "stamp", "vdb"}
    names = [p.name for p in f.params]
    assert len(names) == len(set(names))
    for p in f.params:
        assert p.type in TYPES, p
        if p.default not in (REQUIRED, OPTIONAL) and not is_field_type(p.type) \
                and p.type not in CONTEXT and p.range is not None:
            assert p.range.ok(p.default), (name, p.name)


@pytest.mark.parametrize("name", sorted(FORMS))
def test_every_form_checks_with_required_args(name):
    f = FORMS[name]
    samples = {"scalar": "x.x", "sdf": "sphere()", "vector": "x", "color": "rgb(1, 1, 1)",
               "matrix": "identity", "any": "x.x", "number": "2", "int": "2",
               "vector3": "(1, 1, 1)", "number|vector3": "2", "scalar|vector": "x.x",
               "scalar|color": "x.x", "scalar|vector|color": "x.x",
               "aabb": "aabb((0, 0, 0), (1, 1, 1))",
               # vdb() reads its file's header at check time: one written by OpenVDB 12
               "text": f'"{VDB_FILE}"'}
    args = []
    for p in f.params:
        if p.variadic:
            args += [samples[p.type]] * p.variadic
        elif p.default is REQUIRED:
            v = "3" if p.name in ("hi", "r_major") else samples[p.type]
            args.append(f"{p.name} = {v}")
    text = f"{name}({', '.join(args)})"
    assert kind_of(text) in {"scalar", "vector", "matrix", "color", "sdf"}


def test_positional_and_named_binding_agree():
    c = checked("sdf a = sphere(2, (1, 0, 0))\nsdf b = sphere(center = (1, 0, 0), radius = 2)\n"
                "sdf c = sphere(2, center = (1, 0, 0))")
    args = [c.bound(c.decls[n].value).args for n in "abc"]
    assert args[0] == args[1] == args[2] == {"radius": 2.0, "center": (1.0, 0.0, 0.0)}


def test_defaults_fill_every_parameter():
    c = checked("scalar n = fractal(perlin())\nscalar g = stamp(n)")
    b = c.bound(c.decls["n"].value)
    assert list(b.args) == [p.name for p in FORMS["fractal"].params]
    assert b.args["octaves"] == 4 and b.args["roughness"] == 0.5 and b.args["fjump"] == 2.0
    assert c.bound(b.args["noise"]).args == {"seed": 0}
    s = c.bound(c.decls["g"].value).args
    assert s["grid"] == V.GridSpec("sparse", 0.05, 8, 1)
    assert s["bounds"] is None and s["blend"] == V.Blend("add")
    assert s["interp"] == 1 and s["fd_order"] == 1


def test_variadic_and_keyword_only():
    c = checked("scalar u = union(x.x, x.y, x.z)\nscalar b = blinn(x.x, x.y, s = 0.5, beta = 2)")
    u = c.bound(c.decls["u"].value).args["fields"]
    assert isinstance(u, tuple) and len(u) == 3
    b = c.bound(c.decls["b"].value).args
    assert len(b["fields"]) == 2 and b["s"] == 0.5 and b["beta"] == 2.0
    assert "at least 2" in one_error("scalar u = union(x.x)").message


@pytest.mark.parametrize("ctx, word", [(t, next(iter(forms))) for t, forms in CONTEXT.items()])
def test_a_contextual_word_out_of_place_says_where_it_belongs(ctx, word):
    """Every contextual type names its place (lang/infer.CONTEXT_PLACES): a word used as a
    field is a clear error, not an internal one."""
    from vdsl.lang.infer import CONTEXT_PLACES
    assert ctx in CONTEXT_PLACES
    if CONTEXT[ctx][word].params and any(p.default is REQUIRED for p in CONTEXT[ctx][word].params):
        return
    err = one_error(f"scalar s = {word}")     # a word of several types ('none') names one place
    assert "valid only in" in str(err) or "not a field" in str(err), str(err)
    assert err.span.line == 1 and err.span.column == 12


def test_contextual_values_in_stamp():
    c = checked("scalar g = stamp(perlin(), grid = dense(0.1), bounds = aabb((-1,-1,-1), (1,1,1)),"
                " blend = alpha(0.25), interp = 2, fd_order = 4)")
    b = c.bound(c.decls["g"].value).args
    assert b["grid"] == V.GridSpec("dense", 0.1, 8, 1)
    assert b["bounds"] == V.AABB((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    assert b["blend"] == V.Blend("alpha", 0.25)
    assert c.kind(c.decls["g"].value.args[1].value) == "grid"


@pytest.mark.parametrize("text, expect", [
    ("sdf a = sphere(radus = 1)", "did you mean 'radius'?"),
    ("scalar a = fractal(perlin(), octave = 3)", "did you mean 'octaves'?"),
    ("scalar a = stamp(perlin(), blnd = max)", "did you mean 'blend'?"),
    ("scalar a = terrain(perlin(), a_pls = 2)", "did you mean 'a_plus'?"),
    ("scalar a = sphre()", "did you mean 'sphere'?"),
])
def test_unknown_argument_suggests(text, expect):
    e = one_error(text)
    assert isinstance(e, VolNameError) and expect in e.message


@pytest.mark.parametrize("text, expect", [
    ("sdf a = sphere(-1)", "must be > 0, got -1"),
    ("scalar a = box(q = 1.5)", "must be an integer"),
    ("scalar a = fractal(perlin(), octaves = 0)", "must be in [1, 32]"),
    ("scalar a = fractal(perlin(), roughness = 1)", "roughness 1"),
    ("scalar a = ramp(x.x, 1, 1)", "lo and hi must differ"),
    ("scalar a = clamp(x.x, 2, 1)", "lo must not exceed hi"),
    ("scalar a = stamp(perlin(), blend = alpha(2))", "must be in [0, 1]"),
    ("scalar a = stamp(perlin(), fd_order = 9)", "must be in [1, 8]"),
    ("scalar a = stamp(perlin(), bounds = aabb((1,1,1), (0,0,0)))", "lo < hi"),
    ("sdf a = plane(normal = (0, 0, 0))", "nonzero"),
    ("scalar a = cone(angle = 100 deg)", "(0 deg, 90 deg)"),
])
def test_ranges(text, expect):
    e = one_error(text)
    assert expect in e.message, e.message


@pytest.mark.parametrize("text, expect", [
    ("sdf a = sphere(1, (0,0,0), 2)", "at most 2 positional"),
    ("scalar a = icosahedron(1)", "takes no arguments"),
    ("sdf a = sphere(radius = 1, 2)", "positional argument cannot follow"),
    ("sdf a = sphere(1, radius = 1)", "given twice"),
    ("scalar a = torus(1)", "needs argument 'r_minor'"),
    ("scalar a = hg(0.5)", "valid only in render"),
    ("scalar a = sphere", "call it"),
    ("scalar a = sphere(radius = (1, 1, 1))", "constant number, got a vector"),
    ("scalar a = translate(x.x, by = x)", "constant vector"),
    ("scalar a = perlin(seed = x.x)", "'x' is the position field"),
])
def test_binding_errors(text, expect):
    e = one_error(text)
    assert isinstance(e, VolError) and expect in e.message, e.message


def test_constants_fold_params_and_deg():
    c = checked("param r = 2\nparam a = 45\nsdf b = sphere(radius = r * 1.5)\n"
                "sdf q = rotate(b, (0,0,1), a deg)")
    assert c.bound(c.decls["b"].value).args["radius"] == 3.0
    assert c.bound(c.decls["q"].value).args["angle"] == pytest.approx(math.pi / 4)
    assert c.const(c.decls["q"].value.args[2].value) == pytest.approx(math.pi / 4)


def test_axis_and_normal_normalised():
    c = checked("sdf p = plane(normal = (0, 3, 4))")
    assert c.bound(c.decls["p"].value).args["normal"] == pytest.approx((0.0, 0.6, 0.8))


def test_bad_constant_arithmetic():
    e = one_error("sdf a = sphere(radius = 1 / 0)")
    assert isinstance(e, VolValueError) and "no finite" in e.message
