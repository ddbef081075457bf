"""Friendly messages for lark's parse errors (never a raw lark exception reaches a user)."""
from __future__ import annotations

import difflib

from lark import Token
from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken

from vdsl.core.errors import Span, VolSyntaxError
from vdsl.lang.grammar import parser

KINDS = ("scalar", "vector", "matrix", "color", "sdf")
_STATEMENT_KEYWORDS = {"PARAM", "SCALAR", "VECTOR", "MATRIX", "SDF", "VOLUME", "LIGHT",
                       "CAMERA", "RENDER"}
_KEYWORDS = {"param", "scalar", "vector", "matrix", "color", "sdf", "volume", "light",
             "camera", "render", "deg"}
_OPERATORS = {"PLUS", "MINUS", "STAR", "SLASH", "AT", "CIRCUMFLEX", "DOT", "LSQB", "DEG"}
_OPENERS = {"LPAR": "(", "LSQB": "[", "LBRACE": "{"}
_CLOSERS = {"RPAR": "LPAR", "RSQB": "LSQB", "RBRACE": "LBRACE"}
_LITERAL = {"EQUAL": "=", "LPAR": "(", "RPAR": ")", "LSQB": "[", "RSQB": "]", "LBRACE": "{",
            "RBRACE": "}", "COMMA": ",", "DOT": ".", "PLUS": "+", "MINUS": "-", "STAR": "*",
            "SLASH": "/", "AT": "@", "CIRCUMFLEX": "^"}


def unknown_kind(word: str) -> str:
    close = difflib.get_close_matches(word, KINDS + ("particles",), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else \
        " (kinds: scalar, vector, matrix, color, sdf, particles)"
    return f"unknown declaration kind '{word}'{hint}"


def describe_token(tok: Token) -> str:
    t = tok.type
    if t == "$END":
        return "end of file"
    if t == "_SEP":
        return "';'" if tok.value == ";" else "end of line"
    if t == "NAME":
        return f"name '{tok.value}'"
    if t == "NUMBER":
        return f"number {tok.value}"
    if t == "STRING":
        return f"text {tok.value}"
    return f"'{tok.value}'"


def _describe_expected(expected: set[str]) -> str:
    parts = []
    if expected & {"NUMBER", "NAME", "LPAR"} and "NUMBER" in expected:
        parts.append("an expression")
    elif "NAME" in expected:
        parts.append("a name")
    if expected & (_OPERATORS - {"DOT", "LSQB", "DEG"}):
        parts.append("an operator")
    for t in ("EQUAL", "COMMA", "RPAR", "RSQB", "RBRACE", "LBRACE"):
        if t in expected:
            parts.append(f"'{_LITERAL[t]}'")
    if "_SEP" in expected:
        parts.append("';' or a line break")
    if "$END" in expected and "_SEP" not in expected:
        parts.append("end of file")
    if expected & _STATEMENT_KEYWORDS and not parts:
        parts.append("a declaration (scalar|vector|matrix|color|sdf NAME = ...), "
                     "param or a scene block (volume, light, camera, render)")
    if not parts:
        return ""
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " or " + parts[-1]


def _tokens_before(text: str, pos: int) -> list[Token]:
    out = []
    try:
        for tok in parser().lex(text):
            if tok.start_pos is not None and tok.start_pos >= pos:
                break
            out.append(tok)
    except UnexpectedInput:
        pass
    return out


def _open_brackets(tokens: list[Token]) -> list[Token]:
    stack: list[Token] = []
    for tok in tokens:
        if tok.type in _OPENERS:
            stack.append(tok)
        elif tok.type in _CLOSERS and stack and stack[-1].type == _CLOSERS[tok.type]:
            stack.pop()
    return stack


def _at(tok: Token) -> Span:
    return Span(tok.line, tok.column, tok.line, tok.column + max(1, len(str(tok.value).strip())))


def _after(tok: Token) -> Span:
    return Span(tok.end_line, tok.end_column)


def friendly(e: UnexpectedInput, text: str, filename: str) -> VolSyntaxError:
    msg, span = _explain(e, text)
    return VolSyntaxError(msg, span).located(filename, text)


def _explain(e: UnexpectedInput, text: str) -> tuple[str, Span]:
    if isinstance(e, UnexpectedCharacters):
        ch = text[e.pos_in_stream] if 0 <= e.pos_in_stream < len(text) else "?"
        hint = {"'": " (file names take double quotes: read(\"guides.ply\"))",
                '"': " (text in quotes ends on the same line)"}.get(ch, "")
        return f"unexpected character {ch!r}{hint}", Span(e.line, e.column, e.line, e.column + 1)
    if not isinstance(e, UnexpectedToken):
        return "cannot parse this", Span(max(1, getattr(e, "line", 1) or 1),
                                         max(1, getattr(e, "column", 1) or 1))
    tok, expected = e.token, set(e.expected)
    end = tok.type == "$END"
    pos = len(text) if end else (tok.start_pos or 0)
    before = _tokens_before(text, pos)
    prev = before[-1] if before else None
    opened = _open_brackets(before)
    here = _at(tok) if not end else (_after(prev) if prev else Span(1, 1))

    if opened and (end or tok.type in _STATEMENT_KEYWORDS):
        o = opened[-1]
        what = {"LPAR": "'('", "LSQB": "'['", "LBRACE": "'{'"}[o.type]
        return f"unclosed {what}", _at(o)
    if tok.type in _CLOSERS and (not opened or opened[-1].type != _CLOSERS[tok.type]):
        return f"unmatched '{tok.value}'", here
    if "NUMBER" in expected and "NAME" in expected and prev is not None \
            and prev.type in _LITERAL and prev.type not in _CLOSERS:
        return f"expected an expression after '{prev.value}'", here
    if tok.type == "NAME" and (prev is None or prev.type == "_SEP") and expected & _STATEMENT_KEYWORDS:
        nxt = _next_token(text, tok)
        if nxt is not None and nxt.type == "NAME":
            return unknown_kind(tok.value), here
        if nxt is not None and nxt.type == "EQUAL":
            return (f"a declaration needs a kind: write 'scalar {tok.value} = ...' "
                    "(kinds: scalar, vector, matrix, color, sdf), or 'param "
                    f"{tok.value} = ...' for a constant"), here
    if tok.type == "EQUAL" and prev is not None and prev.type == "NAME" and \
            (len(before) < 2 or before[-2].type == "_SEP"):
        # `ball = ...`: a NAME at the start of a statement parses as the kind word of
        # `particles NAME = ...`, so the '=' is where it fails
        return (f"a declaration needs a kind: write 'scalar {prev.value} = ...' "
                "(kinds: scalar, vector, matrix, color, sdf), or 'param "
                f"{prev.value} = ...' for a constant"), _at(prev)
    if expected == {"NAME", "LBRACE"} and prev is not None:
        return f"expected '{{' after '{prev.value}', got {describe_token(tok)}", here
    if expected == {"NAME"}:
        after = f" after '{prev.value}'" if prev is not None else ""
        if tok.type in _KEYWORD_TYPES:
            return f"'{tok.value}' is a reserved word and cannot be used as a name", here
        return f"expected a name{after}, got {describe_token(tok)}", here
    if expected == {"EQUAL"} and prev is not None:
        return f"expected '=' after '{prev.value}', got {describe_token(tok)}", here
    want = _describe_expected(_in_context(expected, opened))
    tail = f"; expected {want}" if want else ""
    return f"unexpected {describe_token(tok)}{tail}", here


_KEYWORD_TYPES = {k.upper() for k in _KEYWORDS}


def _in_context(expected: set[str], opened: list[Token]) -> set[str]:
    """LALR merges lookaheads; keep only the closers that fit the brackets open here."""
    inner = opened[-1].type if opened else None
    keep = {"LPAR": {"RPAR", "COMMA"}, "LSQB": {"RSQB"}, "LBRACE": {"RBRACE", "_SEP"},
            None: {"_SEP", "$END"}}[inner]
    drop = {"RPAR", "RSQB", "RBRACE", "COMMA", "_SEP", "$END"} - keep
    return expected - drop


def _next_token(text: str, tok: Token) -> Token | None:
    try:
        for t in parser().lex(text[tok.end_pos:]):
            return t if t.type != "_SEP" else None
    except UnexpectedInput:
        return None
    return None
