"""What a scene calls for: the effects the compiler derives from its blocks.

Each effect carries the scene line that asked for it, so `vdslc emit --explain` can say why a
kernel contains what it contains, and the prelude generator (prelude.py) emits only those
parts: compile-time switches, never runtime branches for absent effects. The switches' codes
are the marcher's ABI (vdsl/runtime/abi.py PHASE, TRANSMITTANCE, SHADOW).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from vdsl.core.errors import NOWHERE, Span
from vdsl.ir.node import topo_order
from vdsl.scene.volumes import lower_volumes


@dataclass(frozen=True)
class Effect:
    name: str
    value: str
    why: str            # what asked for it, in words
    span: Span = NOWHERE


@dataclass
class Effects:
    num_volumes: int
    num_lights: int
    emission: bool
    scatter: bool
    phase: str
    transmittance: str
    samples: int
    jitter: bool
    shadows: tuple[str, ...]
    constant_color: tuple[bool, ...]
    gridded: tuple[bool, ...]
    items: list[Effect] = field(default_factory=list)


def _const_comps(fv) -> bool:
    return all(c.op == "const" for c in fv.comps)


def derive(program, lowered_volumes) -> Effects:
    """lowered_volumes: per volume (density, color, emission|None) FieldValues."""
    c = program.checked
    r = c.render
    items: list[Effect] = []
    nv, nl = len(c.volumes), len(c.lights)
    items.append(Effect("volumes", str(nv), "one density per volume block",
                        c.volumes[0].span if c.volumes else NOWHERE))
    emission = any(v.emission is not None for v in c.volumes)
    for v in c.volumes:
        if v.emission is not None:
            items.append(Effect("emission", "yes", f"volume {v.name} sets emission",
                                v.spans.get("emission", v.span)))
    if not emission:
        items.append(Effect("emission", "no", "no volume sets emission"))
    items.append(Effect("lights", str(nl), "one per light block" if nl else "no light block",
                        c.lights[0].span if nl else NOWHERE))
    scatter = nl > 0
    items.append(Effect("scattering", "yes" if scatter else "no",
                        "lights illuminate the scattering colour c^S" if scatter
                        else "without lights only emission is seen",
                        c.lights[0].span if nl else NOWHERE))
    shadows = tuple(l.shadow.kind for l in c.lights)
    for l in c.lights:
        items.append(Effect(f"shadow[{l.name}]", l.shadow.kind,
                            "deep shadow map built before the march" if l.shadow.kind == "dsm"
                            else "secondary march per sample" if l.shadow.kind == "march"
                            else "no attenuation toward the light",
                            l.spans.get("shadow", l.span)))
    phase = r.phase.kind if scatter else "isotropic"
    items.append(Effect("phase", phase if scatter else "(unused)",
                        "render sets phase" if "phase" in r.spans else "default",
                        r.spans.get("phase", r.span)))
    items.append(Effect("transmittance", r.transmittance.kind,
                        "render sets transmittance" if "transmittance" in r.spans else "default",
                        r.spans.get("transmittance", r.span)))
    items.append(Effect("jitter", "yes" if r.jitter else "no",
                        "render sets jitter" if "jitter" in r.spans else "default",
                        r.spans.get("jitter", r.span)))
    const_color = []
    gridded = []
    for v, (dens, col, emi) in zip(c.volumes, lowered_volumes):
        cc = _const_comps(col)
        const_color.append(cc)
        if scatter:
            items.append(Effect(f"color[{v.name}]", "constant" if cc else "varying",
                                "folded into the kernel" if cc else "evaluated per sample",
                                v.spans.get("color", v.span)))
        g = any(n.op == "gridsample" for n in _nodes(dens))
        gridded.append(g)
        items.append(Effect(f"density[{v.name}]", "gridded" if g else "procedural",
                            "stamp() in its expression" if g else "evaluated from its expression",
                            v.spans.get("density", v.span)))
    return Effects(nv, nl, emission, scatter, phase, r.transmittance.kind,
                   int(r.transmittance.samples or 4), bool(r.jitter), shadows,
                   tuple(const_color), tuple(gridded), items)


def _nodes(fv):
    return topo_order(list(fv.comps))


def explain(program) -> str:
    eff = derive(program, lower_volumes(program))
    lines = ["effect              value       why"]
    for e in eff.items:
        where = f"{program.filename}:{e.span.line}" if e.span is not NOWHERE else "-"
        lines.append(f"{e.name:<19} {e.value:<11} {e.why} ({where})")
    return "\n".join(lines)
