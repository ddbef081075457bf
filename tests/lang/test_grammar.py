"""Grammar: statements, separators, precedence, and the spans every node carries."""
import pytest

from vdsl.core.errors import Span, VolSyntaxError
from vdsl.lang import ast
from vdsl.lang.parse import parse, parse_expr


def test_items_and_separators():
    p = parse("# c\nparam g = 1; sdf b = sphere()\n\n\nvolume v {\n density = b\n\n color = rgb(1,1,1); }\n"
              "render { width = 3 ; height = 2 }\ncamera c { eye = (0,0,1) }\nlight l { position = (1,1,1) }\n")
    kinds = [type(i).__name__ for i in p.items]
    assert kinds == ["Param", "Decl", "Block", "Block", "Block", "Block"]
    vol = p.items[2]
    assert vol.type == "volume" and vol.name == "v"
    assert [s.name for s in vol.settings] == ["density", "color"]
    assert p.items[3].name is None


def test_newline_inside_brackets_and_after_operator_continues():
    p = parse("scalar a = 1 +\n  2\nvector v = (1,\n 2,\n 3)\n")
    assert isinstance(p.items[0].value, ast.Binary)
    assert len(p.items[1].value.items) == 3


def test_newline_ends_an_item():
    with pytest.raises(VolSyntaxError):
        parse("scalar a = 1\n+ 2")


@pytest.mark.parametrize("text, shape", [
    ("-a^2", ("-", ("^", "a", "2"))),
    ("a^b^c", ("^", "a", ("^", "b", "c"))),
    ("a^-b", ("^", "a", ("-", "b"))),
    ("a + b * c", ("+", "a", ("*", "b", "c"))),
    ("a - b - c", ("-", ("-", "a", "b"), "c")),
    ("a * b @ c", ("@", ("*", "a", "b"), "c")),
    ("a @ b + c", ("+", ("@", "a", "b"), "c")),
    ("-a * b", ("*", ("-", "a"), "b")),
    ("a / b * c", ("*", ("/", "a", "b"), "c")),
])
def test_precedence(text, shape):
    def sh(e):
        if isinstance(e, ast.Binary):
            return (e.op, sh(e.left), sh(e.right))
        if isinstance(e, ast.Unary):
            return (e.op, sh(e.operand))
        if isinstance(e, ast.Name):
            return e.id
        return e.text
    assert sh(parse_expr(text)) == shape


def test_postfix_forms():
    e = parse_expr("f(x)[0].y")
    assert isinstance(e, ast.Member) and e.name == "y"
    assert isinstance(e.target, ast.Index) and isinstance(e.target.target, ast.Call)
    d = parse_expr("30 deg")
    assert isinstance(d, ast.Deg) and d.operand.value == 30
    c = parse_expr("rotate(f, axis = (0,0,1), angle = 30 deg)")
    assert [a.name for a in c.args] == [None, "axis", "angle"]


def test_numbers():
    for text, v in [("1", 1.0), ("1.5", 1.5), (".5", 0.5), ("2e3", 2000.0), ("1.e-2", 0.01)]:
        assert parse_expr(text).value == v


def test_positions():
    src = "param g = 2\n\nsdf   ball = sphere(radius = 1.0)\n"
    p = parse(src, "f.vol")
    d = p.items[1]
    assert d.span == Span(3, 1, 3, 34)
    assert d.name_span == Span(3, 7, 3, 11)
    call = d.value
    assert call.span == Span(3, 14, 3, 34)
    assert call.callee.span == Span(3, 14, 3, 20)
    arg = call.args[0]
    assert arg.name_span == Span(3, 21, 3, 27)
    assert arg.value.span == Span(3, 30, 3, 33)
    assert p.filename == "f.vol" and p.source == src


def test_multiline_span():
    p = parse("scalar a = max(1,\n   2)\n")
    assert p.items[0].value.span == Span(1, 12, 2, 6)


def test_empty_and_comment_only():
    assert parse("").items == ()
    assert parse("# nothing\n\n  # here\n").items == ()


def test_ast_is_frozen():
    e = parse_expr("1")
    with pytest.raises(Exception):
        e.value = 2
