"""Every field of a program compiled into one library per backend (one cc run, one LLVM
module, one OpenCL program), handed out as the same `Field` objects Program.field gives: the
same FieldIR parts and the same emitters, so the same code, compiled once instead of twice per
field. `vdslc test` uses it; a user's test may too."""
from __future__ import annotations

from vdsl.backends import compile_fields
from vdsl.backends.field import Field
from vdsl.codegen.emit import FieldIR


def compile_program(prog, names, backend: str, precision: str = "float64") -> dict:
    """{name: Field} for `names` of `prog`, compiled together."""
    parts = []
    for n in names:
        fir = prog.ir(n)
        parts.append(FieldIR(n, fir.kind, fir.value, None))
        if fir.grad is not None:
            parts.append(FieldIR(f"{n}_grad", "vector" if len(fir.grad) == 3 else "matrix",
                                 fir.grad, None))
    exe = compile_fields(parts, backend, precision)
    return {n: Field(prog.ir(n), lambda which, exe=exe: exe, precision) for n in names}
