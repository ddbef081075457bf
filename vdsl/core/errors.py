"""Errors users see, and the one formatter that prints every diagnostic.

Every error a script can cause is a VolError carrying file, line, column and message, printed
as `FILE:LINE:COL: error: MESSAGE`, then the source line and a caret under the column.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Span:
    """A source position: 1-based line and column, with an optional end."""
    line: int
    column: int
    end_line: int = 0
    end_column: int = 0


NOWHERE = Span(1, 1)


class VolError(Exception):
    """An error in a .vol script (or in what a user passed for it).

    Several independent errors found in one pass are carried in `.errors` (this error first).
    """

    def __init__(self, message: str, span: Span | None = None, filename: str = "<string>",
                 source: str | None = None, notes: tuple[str, ...] = ()):
        self.message = message
        self.span = span or NOWHERE
        self.filename = filename
        self.source = source
        self.notes = tuple(notes)
        self.errors: list[VolError] = [self]
        super().__init__(self.format())

    @property
    def line(self) -> int:
        return self.span.line

    @property
    def column(self) -> int:
        return self.span.column

    def located(self, filename: str, source: str | None) -> "VolError":
        """Attach the file name and text (errors are often raised before they are known)."""
        self.filename = filename
        self.source = source
        self.args = (self.format(),)
        return self

    def format(self) -> str:
        return format_diagnostic(self.filename, self.span, self.message, self.source, self.notes)

    def format_all(self) -> str:
        return "\n".join(e.format() for e in self.errors)

    def __str__(self) -> str:  # str(e) is the full diagnostic
        return self.format()


class VolSyntaxError(VolError):
    """The text does not parse."""


class VolKindError(VolError):
    """A well-formed expression whose field kinds do not fit the rule applied to them."""


class VolNameError(VolError):
    """An unknown name, function or argument."""


class VolValueError(VolError):
    """A value out of its range (a negative kappa, a fov of 200 degrees, ...)."""


class VolRenderError(VolError):
    """A scene that cannot be rendered as given (no camera, unbounded density, ...)."""


class InternalError(Exception):
    """A bug in vdsl, never the user's fault (for example generated code that fails to compile)."""


def format_diagnostic(filename: str, span: Span, message: str, source: str | None,
                      notes: tuple[str, ...] = ()) -> str:
    head = f"{filename}:{span.line}:{span.column}: error: {message}"
    out = [head]
    if source is not None:
        lines = source.splitlines()
        if 1 <= span.line <= len(lines):
            text = lines[span.line - 1].expandtabs(1)
            out.append(text)
            width = 1
            if span.end_line == span.line and span.end_column > span.column:
                width = span.end_column - span.column
            out.append(" " * (span.column - 1) + "^" + "~" * (width - 1))
    for n in notes:
        out.append(f"note: {n}")
    return "\n".join(out)


def combine(errors: list[VolError]) -> VolError:
    """One exception that carries all of `errors`, sorted by position."""
    errors = sorted(errors, key=lambda e: (e.span.line, e.span.column))
    first = errors[0]
    first.errors = errors
    return first
