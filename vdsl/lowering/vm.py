"""Import the Prospero challenge's SSA text format (.vm) as a vdsl program.

Each line is `<out> <opcode> [<arg> ...]`; `#` starts a comment line; the last instruction is
the result. The file's convention is negative inside; vdsl's is positive inside (seed 2.1), so
the imported field is the negated result: inside where the field is > 0.
"""
from __future__ import annotations

from pathlib import Path

from vdsl.core.errors import Span, VolSyntaxError
from vdsl.ir import build as B
from vdsl.ir.fieldvalue import FieldValue
from vdsl.ir.node import X, Y, Z

_NULLARY = {"var-x": X, "var-y": Y, "var-z": Z}
_UNARY = {"neg": B.neg, "square": B.square, "sqrt": B.sqrt, "abs": B.abs_, "floor": B.floor,
          "ceil": lambda a: B.neg(B.floor(B.neg(a))), "sin": B.sin, "cos": B.cos, "tan": B.tan,
          "ln": B.log, "exp": B.exp}
_BINARY = {"add": B.add, "sub": B.sub, "mul": B.mul, "div": B.div, "min": B.min_, "max": B.max_}


def parse_vm(text: str, filename: str = "<vm>"):
    values: dict[str, object] = {}
    last = None
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        parts = stripped.split()
        col = line.index(parts[0]) + 1

        def err(msg, word=None):
            c = col if word is None else line.index(word, col - 1) + 1
            return VolSyntaxError(msg, Span(lineno, c), filename, text)

        if len(parts) < 2:
            raise err("expected '<name> <opcode> [args]'")
        out, op, args = parts[0], parts[1], parts[2:]
        if out in values:
            raise err(f"'{out}' is assigned twice")
        if op == "const":
            if len(args) != 1:
                raise err("const takes one number", op)
            try:
                node = B.const(float(args[0]))
            except ValueError:
                raise err(f"'{args[0]}' is not a number", args[0]) from None
        else:
            for a in args:
                if a not in values:
                    raise err(f"'{a}' is used before it is assigned", a)
            vals = [values[a] for a in args]
            if op in _NULLARY and not args:
                node = _NULLARY[op]
            elif op in _UNARY and len(args) == 1:
                node = _UNARY[op](*vals)
            elif op in _BINARY and len(args) == 2:
                node = _BINARY[op](*vals)
            else:
                known = sorted(set(_NULLARY) | set(_UNARY) | set(_BINARY) | {"const"})
                raise err(f"unsupported opcode '{op}' with {len(args)} argument(s); vdsl reads: "
                          f"{', '.join(known)}", op)
        values[out] = node
        last = node
    if last is None:
        raise VolSyntaxError("the file has no instructions", Span(1, 1), filename, text)
    return last


def read_vm(path, name: str | None = None) -> tuple[str, FieldValue, str]:
    """(field name, scalar field positive inside, file text) of a `.vm` file; the name is the
    file's stem unless given (api/program.import_vm makes it a Program)."""
    p = Path(path)
    text = p.read_text()
    result = parse_vm(text, str(p))
    return name or p.stem, FieldValue("scalar", (B.neg(result),)), text
