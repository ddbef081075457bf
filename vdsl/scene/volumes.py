"""The scene's volumes as the compiler sees them: each volume block's density, colour and
emission lowered and simplified, and each volume's box (given or inferred)."""
from __future__ import annotations

from vdsl.ir.fieldvalue import FieldValue
from vdsl.ir.simplify import simplifier, simplify
from vdsl.scene.bounds import infer_bounds


def lower_volumes(program):
    """Per volume: (density, colour, emission or None), simplified FieldValues."""
    low = program._lowerer
    rw = simplifier()
    out = []
    for v in program.checked.volumes:
        def s(expr, kind):
            fv = low.value(expr)
            return FieldValue(kind, tuple(simplify(fv.comps, rw)))
        out.append((s(v.density, "scalar"), s(v.color, "color"),
                    s(v.emission, "color") if v.emission is not None else None))
    return out


def volume_boxes(program) -> list:
    """Per volume its world AABB: the script's `bounds`, else inferred from the density
    (vdsl/scene/bounds.py); None where no finite bound can be proved. Cached on the program."""
    hit = getattr(program, "_vdsl_volume_boxes", None)
    if hit is not None:
        return hit
    boxes = []
    for v, (d, _, _) in zip(program.checked.volumes, lower_volumes(program)):
        boxes.append((tuple(v.bounds.lo), tuple(v.bounds.hi)) if v.bounds is not None
                     else infer_bounds(d.s))
    program._vdsl_volume_boxes = boxes
    return boxes
