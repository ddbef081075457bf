"""Helpers for the front-end tests."""
from __future__ import annotations

import pytest

from vdsl.core.errors import VolError
from vdsl.lang.check import check
from vdsl.lang.infer import ExprChecker
from vdsl.lang.parse import parse, parse_expr


def kind_of(text: str, decls: dict[str, str] | None = None, params: dict | None = None) -> str:
    """The inferred kind of one expression, with the given declared names in scope."""
    ex = ExprChecker(dict(decls or {}), {"frame": 0.0, **(params or {})})
    return ex.infer(parse_expr(text))


def checked(text: str, **overrides):
    return check(parse(text, "t.vol"), overrides or None)


def errors(text: str, **overrides) -> list[VolError]:
    with pytest.raises(VolError) as info:
        checked(text, **overrides)
    return info.value.errors


def one_error(text: str, **overrides) -> VolError:
    errs = errors(text, **overrides)
    assert len(errs) == 1, [e.format() for e in errs]
    return errs[0]
