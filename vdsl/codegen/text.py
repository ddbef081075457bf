"""User text in generated code: the one place it is made safe (docs/embedding.md).

Script paths, field names and file names reach C, OpenCL C and LLVM IR as comments, string
literals and symbol names. Every emitter passes them through these functions, so no user text
can end a comment, a string or a line and become code: a path `w*/ int f(void){...} /*x` must
stay a comment.

- comment text keeps printable ASCII except `*` (no `*/` or `/*`), `?` (no trigraph `??/`),
  `\\` (no line splice ending a `//` comment) and `%`, and writes everything else (newlines,
  NUL, non-ASCII) as `%XX`, the bytes of its UTF-8: safe in `/* */`, `//` and LLVM `;` lines,
  and unchanged for ordinary paths.
- a C string literal escapes `"`, `\\` and `?` and writes other bytes as three-digit octal
  escapes; NUL is refused, since C would cut the string there.
- symbols must be C identifiers; names from outside the grammar (file stems) are mangled into
  one by `field_name`.
"""
from __future__ import annotations

import re
import string

_PRINTABLE = set(string.ascii_letters + string.digits + string.punctuation + " ")
_COMMENT_SAFE = frozenset(_PRINTABLE - set("*?\\%"))
_STRING_SAFE = frozenset(_PRINTABLE - set('"?\\'))
_C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_NOT_IDENTIFIER = re.compile(r"[^A-Za-z0-9_]")


class SymbolError(ValueError):
    """A name that cannot become a symbol of the generated code: not a C identifier, or one
    the same output already defines. `field`: the field it came from, where known."""

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


def _utf8(ch: str) -> bytes:
    # lone surrogates (file names the OS could not decode) are written as their code points
    return ch.encode("utf-8", "surrogatepass")


def comment_text(text: str) -> str:
    """`text` made safe inside any comment of C, OpenCL C or LLVM IR (see the module note)."""
    return "".join(ch if ch in _COMMENT_SAFE else "".join(f"%{b:02X}" for b in _utf8(ch))
                   for ch in str(text))


def c_comment(text: str) -> str:
    """A `/* ... */` comment holding `text`."""
    return f"/* {comment_text(text)} */"


def c_string(text: str) -> str:
    """A C99 / OpenCL C string literal whose bytes are the UTF-8 of `text`."""
    out = ['"']
    for ch in str(text):
        if ch == "\0":
            raise ValueError(f"{text!r} has a NUL character, which a C string cannot hold")
        if ch in _STRING_SAFE:
            out.append(ch)
        elif ch in '"?\\':
            out.append("\\" + ch)
        else:
            out.extend(f"\\{b:03o}" for b in _utf8(ch))
    out.append('"')
    return "".join(out)


def llvm_string(text: str) -> str:
    """The inside of an LLVM IR "..." string (module IDs, source_filename, metadata strings):
    printable ASCII but `"` and `\\` as is, every other byte as `\\XX`."""
    return "".join(ch if ch in _PRINTABLE and ch not in '"\\' else
                   "".join(f"\\{b:02X}" for b in _utf8(ch)) for ch in str(text))


def is_c_identifier(name: str) -> bool:
    return isinstance(name, str) and bool(_C_IDENTIFIER.match(name))


def symbol(name: str, field: str | None = None) -> str:
    """`name` itself, checked to be a C identifier (so also a plain LLVM global name)."""
    if not is_c_identifier(name):
        raise SymbolError(f"{name!r} is not a C identifier (letters, digits and "
                          f"'_', not starting with a digit), so it cannot name generated code", field)
    return name


def field_name(text: str) -> str:
    """A field name made from any text (a file stem): every character outside [A-Za-z0-9_]
    becomes '_', and a leading digit gets a '_' before it, so `vdsl_<name>` is a C identifier
    and the name is one in a script too. 'my-file*' -> 'my_file_'."""
    name = _NOT_IDENTIFIER.sub("_", str(text)) or "_"
    return "_" + name if name[0].isdigit() else name


def identifiers(code: str) -> set[str]:
    """The `vdsl_` identifiers that C or OpenCL code uses, comments and `##` pastes left out:
    the names an emitted symbol must not take."""
    code = re.sub(r"/\*.*?\*/|//[^\n]*", " ", code, flags=re.S)
    return set(re.findall(r"(?<!##)\bvdsl_\w+\b(?!\s*##)", code))
