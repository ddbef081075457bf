"""The syntax tree of a .vol script: frozen dataclasses, each carrying its source Span.

Built only by vdsl.lang.parse; given meaning only by vdsl.lang.check. Nodes compare by value,
so the checker keys its tables by node identity (id(node)); keep the Program alive while
using a Checked.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Union

from vdsl.core.errors import Span


@dataclass(frozen=True)
class Number:
    value: float
    text: str
    span: Span


@dataclass(frozen=True)
class Name:
    id: str
    span: Span


@dataclass(frozen=True)
class String:
    """`"text"`: a file name (read("guides.ply")); not a field."""
    value: str
    span: Span


@dataclass(frozen=True)
class Deg:
    """`E deg`: an angle in degrees (folded to radians)."""
    operand: "Expr"
    span: Span


@dataclass(frozen=True)
class Vector:
    """`(a, b, c)`; the grammar allows any length >= 2, the checker demands 3."""
    items: tuple["Expr", ...]
    span: Span


@dataclass(frozen=True)
class Unary:
    op: str                       # '-'
    operand: "Expr"
    span: Span


@dataclass(frozen=True)
class Binary:
    op: str                       # '+' '-' '*' '/' '@' '^'
    left: "Expr"
    right: "Expr"
    span: Span


@dataclass(frozen=True)
class Member:
    target: "Expr"
    name: str                     # x y z (vector) | r g b (color)
    span: Span
    name_span: Span


@dataclass(frozen=True)
class Index:
    target: "Expr"
    index: "Expr"
    span: Span


@dataclass(frozen=True)
class Arg:
    name: str | None              # None: positional
    value: "Expr"
    span: Span
    name_span: Span | None = None


@dataclass(frozen=True)
class Call:
    """`f(args)`: a built-in form, a contextual value (hg(0.4)), or composition f(X)."""
    callee: Name
    args: tuple[Arg, ...]
    span: Span


Expr = Union[Number, String, Name, Deg, Vector, Unary, Binary, Member, Index, Call]


@dataclass(frozen=True)
class Param:
    name: str
    value: Expr
    span: Span
    name_span: Span


@dataclass(frozen=True)
class Decl:
    kind: str                     # scalar | vector | matrix | color | sdf
    name: str
    value: Expr
    span: Span
    name_span: Span


@dataclass(frozen=True)
class ParticlesDecl:
    """`particles NAME = SOURCE`: a set of points with attributes (docs/particles.md)."""
    name: str
    value: Expr
    span: Span
    name_span: Span


@dataclass(frozen=True)
class Setting:
    name: str
    value: Expr
    span: Span
    name_span: Span


@dataclass(frozen=True)
class Block:
    """A scene block: volume / light / camera NAME { ... } or render [NAME] { ... }."""
    type: str
    name: str | None
    settings: tuple[Setting, ...]
    span: Span
    name_span: Span | None = None


Item = Union[Param, Decl, ParticlesDecl, Block]


@dataclass(frozen=True)
class Program:
    items: tuple[Item, ...]
    filename: str
    source: str
