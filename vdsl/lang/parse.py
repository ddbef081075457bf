"""Text -> vdsl.lang.ast.Program.

    parse(text, filename="<string>") -> ast.Program      raises VolSyntaxError

The LALR parser is built once from grammar/vol.lark. A post-lexer decides where statements
end; a lark Transformer (non-recursive, so deep input cannot overflow the stack) only builds
AST nodes. Nesting deeper than MAX_DEPTH is refused so later (recursive) passes stay safe.
"""
from __future__ import annotations

from lark import Token, Transformer_NonRecursive, Tree, v_args
from lark.exceptions import LarkError, UnexpectedInput, VisitError

from vdsl.core.errors import Span, VolError, VolSyntaxError
from vdsl.lang import ast
from vdsl.lang.grammar import parser
from vdsl.lang.syntax import friendly, unknown_kind

MAX_DEPTH = 200

def _span(meta) -> Span:
    if getattr(meta, "empty", True):
        return Span(1, 1)
    return Span(meta.line, meta.column, meta.end_line, meta.end_column)


def _tspan(tok: Token) -> Span:
    return Span(tok.line, tok.column, tok.end_line, tok.end_column)


@v_args(meta=True)
class ToAst(Transformer_NonRecursive):
    """Builds AST nodes; no checking happens here."""

    def start(self, meta, items):
        return tuple(items)

    def param(self, meta, c):
        return ast.Param(str(c[0]), c[1], _span(meta), _tspan(c[0]))

    def decl(self, meta, c):
        return ast.Decl(str(c[0]), str(c[1]), c[2], _span(meta), _tspan(c[1]))

    def pdecl(self, meta, c):
        if str(c[0]) != "particles":
            raise VolSyntaxError(unknown_kind(str(c[0])), _tspan(c[0]))
        return ast.ParticlesDecl(str(c[1]), c[2], _span(meta), _tspan(c[1]))

    def string(self, meta, c):
        return ast.String(str(c[0])[1:-1], _span(meta))

    def kind(self, meta, c):
        return str(c[0])

    def arg_name(self, meta, c):
        return c[0]

    def setting_name(self, meta, c):
        return c[0]

    def setting(self, meta, c):
        return ast.Setting(str(c[0]), c[1], _span(meta), _tspan(c[0]))

    def block(self, meta, c):
        return tuple(c)

    def _scene(self, type_, meta, c):
        name = c[0] if len(c) == 2 else None
        return ast.Block(type_, str(name) if name is not None else None, c[-1], _span(meta),
                         _tspan(name) if name is not None else None)

    def volume(self, meta, c):
        return self._scene("volume", meta, c)

    def light(self, meta, c):
        return self._scene("light", meta, c)

    def camera(self, meta, c):
        return self._scene("camera", meta, c)

    def render(self, meta, c):
        return self._scene("render", meta, c)

    def _bin(op):
        def build(self, meta, c):
            return ast.Binary(op, c[0], c[1], _span(meta))
        return build

    add, sub, mul, div, matmul, pow = _bin("+"), _bin("-"), _bin("*"), _bin("/"), _bin("@"), _bin("^")
    del _bin

    def neg(self, meta, c):
        return ast.Unary("-", c[0], _span(meta))

    def member(self, meta, c):
        return ast.Member(c[0], str(c[1]), _span(meta), _tspan(c[1]))

    def index(self, meta, c):
        return ast.Index(c[0], c[1], _span(meta))

    def deg(self, meta, c):
        return ast.Deg(c[0], _span(meta))

    def number(self, meta, c):
        return ast.Number(float(c[0]), str(c[0]), _span(meta))

    def color_name(self, meta, c):
        return ast.Name("color", _span(meta))

    def name(self, meta, c):
        return ast.Name(str(c[0]), _span(meta))

    def call(self, meta, c):
        callee = ast.Name(str(c[0]), _tspan(c[0]))
        return ast.Call(callee, c[1] if c[1] is not None else (), _span(meta))

    def vector(self, meta, c):
        return ast.Vector(tuple(c), _span(meta))

    def arglist(self, meta, c):
        return tuple(c)

    def posarg(self, meta, c):
        return ast.Arg(None, c[0], _span(meta))

    def namedarg(self, meta, c):
        return ast.Arg(str(c[0]), c[1], _span(meta), _tspan(c[0]))


_NESTING = {"add", "sub", "mul", "div", "matmul", "pow", "neg", "member", "index", "deg", "call",
            "vector"}


def _too_deep(tree: Tree) -> Tree | None:
    """The first expression nested deeper than MAX_DEPTH (iteratively: the tree may be huge)."""
    stack = [(tree, 0)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH:
            return node
        for ch in node.children:
            if isinstance(ch, Tree):
                stack.append((ch, depth + (ch.data in _NESTING)))
    return None


def parse(text: str, filename: str = "<string>") -> ast.Program:
    """Parse a .vol script. Raises VolSyntaxError (located, with a friendly message)."""
    if not isinstance(text, str):
        raise VolSyntaxError("a script must be text", filename=filename)
    try:
        tree = parser().parse(text)
    except UnexpectedInput as e:
        raise friendly(e, text, filename) from None
    except LarkError as e:  # pragma: no cover - any other lark failure is still a syntax error
        raise VolSyntaxError(f"cannot parse: {e}").located(filename, text) from None
    deep = _too_deep(tree)
    if deep is not None:
        raise VolSyntaxError(f"expression nested too deeply (more than {MAX_DEPTH} levels); "
                             "split it into several declarations",
                             _span(deep.meta)).located(filename, text)
    try:
        items = ToAst().transform(tree)
    except VisitError as e:  # pragma: no cover - the transformer only builds nodes
        if isinstance(e.orig_exc, VolError):
            raise e.orig_exc.located(filename, text) from None
        raise
    return ast.Program(items, filename, text)


def parse_expr(text: str):
    """One expression (used for the textual defaults of field-valued settings)."""
    return parse(f"scalar _ = {text}", "<default>").items[0].value
