"""The grammar: grammar/vol.lark loaded once into an LALR(1) parser with positions.

A post-lexer (`Separators`) decides where statements end, so the grammar itself needs no
newline rules. Used by parse.py (text -> AST) and syntax.py (friendly messages re-lex the text).
"""
from __future__ import annotations

from functools import lru_cache

from lark import Lark, Token

from vdsl.core import resources

# After these tokens a newline does not end the statement: the expression continues.
_CONTINUES = {"PLUS", "MINUS", "STAR", "SLASH", "AT", "CIRCUMFLEX", "EQUAL", "COMMA", "DOT",
              "LPAR", "LSQB"}


class Separators:
    """Turns runs of newlines / ';' into one _SEP where they can end an item."""
    always_accept = ("_NL", "SEMI")

    def process(self, stream):
        depth = 0
        pending = None
        prev = None
        for tok in stream:
            t = tok.type
            if t in ("_NL", "SEMI"):
                if t == "_NL" and (depth > 0 or prev in _CONTINUES):
                    continue
                if prev is None or prev == "LBRACE" or pending is not None:
                    continue
                pending = Token.new_borrow_pos("_SEP", tok.value, tok)
                continue
            if t in ("LPAR", "LSQB"):
                depth += 1
            elif t in ("RPAR", "RSQB"):
                depth = max(0, depth - 1)
            if pending is not None and t != "RBRACE":
                yield pending
            pending = None
            prev = t
            yield tok


@lru_cache(maxsize=1)
def parser() -> Lark:
    text = (resources.grammar_dir() / "vol.lark").read_text()
    return Lark(text, parser="lalr", lexer="basic", propagate_positions=True,
                postlex=Separators(), maybe_placeholders=True)
