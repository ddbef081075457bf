"""Diagnostics: FILE:LINE:COL, the source line and a caret; all independent errors reported."""
import pytest

from vdsl.core.errors import VolError, VolKindError, VolNameError, VolSyntaxError
from vdsl.lang.check import check, describe, parse_define
from vdsl.lang.parse import parse

from .conftest import checked, errors


def _format(text):
    with pytest.raises(VolError) as info:
        check(parse(text, "scene.vol"))
    return info.value


def test_format_has_location_source_and_caret():
    e = _format("sdf ball = sphere()\nscalar s = bal + 1\n")
    lines = e.format().splitlines()
    assert lines[0] == "scene.vol:2:12: error: unknown name 'bal' (did you mean 'ball'?)"
    assert lines[1] == "scalar s = bal + 1"
    assert lines[2] == " " * 11 + "^~~"
    assert (e.line, e.column, e.filename) == (2, 12, "scene.vol")


@pytest.mark.parametrize("text, line, col", [
    ("scalar a = 1\n  vector v = x * x", 2, 14),
    ("param p = 1\n\n\nsdf b = sphere(radius = -p)", 4, 25),
    ("render {\n  width = 10\n  kappa = -1\n}", 3, 11),
    ("scalar a = (1,\n 2)", 1, 12),
])
def test_caret_column(text, line, col):
    e = _format(text)
    assert (e.line, e.column) == (line, col)
    caret = e.format().splitlines()[2]
    assert caret.index("^") == col - 1
    assert e.format().splitlines()[1] == text.splitlines()[line - 1]


def test_syntax_errors_are_friendly():
    e = _format("scalar a = sin(x.x\nscalar b = 1")
    assert isinstance(e, VolSyntaxError) and e.message == "unclosed '('"
    assert (e.line, e.column) == (1, 15)
    assert "lark" not in e.format().lower() and "Token" not in e.format()


def test_multiple_independent_errors_all_reported_in_order():
    errs = errors("scalar a = nope\nvector v = x * x\nsdf s = box()\n"
                  "render { kappa = -1; widht = 3 }\ncamera c { eye = (0,0,4); fov = 400 deg }")
    assert [(e.line, type(e).__name__) for e in errs] == [
        (1, "VolNameError"), (2, "VolKindError"), (3, "VolKindError"), (4, "VolValueError"),
        (4, "VolNameError"), (5, "VolValueError")]
    text = errs[0].format_all()
    assert text.count("t.vol:") == 6


def test_one_error_per_declaration_no_cascade():
    # 'a' is broken; 'b' uses it by its declared kind and is fine
    errs = errors("scalar a = nope + 1\nscalar b = a * 2")
    assert len(errs) == 1


def test_error_classes():
    assert isinstance(errors("scalar a = nope")[0], VolNameError)
    assert isinstance(errors("scalar a = x")[0], VolKindError)


@pytest.mark.parametrize("text, expect", [
    ("scalar sphere = 1", "built-in form"),
    ("scalar x = 1", "predeclared"),
    ("param a = 1\nscalar a = 2", "already declared (line 1)"),
    ("scalar a = b\nscalar b = a", "cyclic definition: a -> b -> a"),
    ("scalar a = a", "defined in terms of itself"),
    ("param p = q\nparam q = p * 2", "cyclic definition: p -> q -> p"),
])
def test_names_and_cycles(text, expect):
    errs = errors(text)
    assert any(expect in e.message for e in errs), [e.message for e in errs]


def test_declarations_in_any_order():
    c = checked("volume v { density = ramp(b, 0, 0.1) }\nscalar b = a + 1\nsdf a = sphere(radius = r)\n"
                "param r = q * 2\nparam q = 0.5")
    assert c.params["r"] == 1.0 and c.kinds == {"b": "scalar", "a": "sdf"}


def test_overrides_and_frame():
    c = checked("param g = 1\nparam h = g * 2\nsdf b = sphere(radius = h + frame)", g=3, frame=1)
    assert c.params == {"g": 3.0, "h": 6.0, "frame": 1.0}
    assert c.bound(c.decls["b"].value).args["radius"] == 7.0
    e = errors("param gamma = 1", gama=2)[0]
    assert isinstance(e, VolNameError) and "did you mean 'gamma'?" in e.message
    assert e.filename == "<command line>"


def test_describe():
    c = checked("param g = 1\nsdf b = sphere()\nvolume v { density = b }\nrender { }")
    assert describe(c) == [("g", "param"), ("b", "sdf"), ("v", "volume"), ("render", "render")]


def test_parse_define():
    assert parse_define("gamma=1.2") == ("gamma", 1.2)
    assert parse_define(" a = -3e2 ") == ("a", -300.0)
    assert parse_define("t=90deg")[1] == pytest.approx(1.5707963267948966)
    for bad in ["gamma", "=1", "g=abc", "g=nan", "1g=2", ""]:
        with pytest.raises(VolError) as info:
            parse_define(bad)
        assert info.value.filename == "<command line>"
        assert info.value.format().startswith("<command line>:1:")


def test_const_and_resolve_api():
    c = checked("param p = 2\nscalar s = p * x.x\nmatrix m = identity")
    s = c.decls["s"].value
    assert c.resolve(s.left) == ("param", 2.0) and c.const(s.left) == 2.0
    assert c.resolve(s.right.target) == ("x",)
    assert c.resolve(c.decls["m"].value) == ("identity",)
    with pytest.raises(VolError):
        c.const(s)
