"""Scene blocks: their settings (names, types, defaults, ranges) and the checked results.

Settings use the same parameter records (signatures.P) as the built-in forms, so they are
bound, kind-checked, folded and range-checked by the same code. Field-valued settings stay
ast expressions; everything else becomes python values.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from vdsl.core.errors import NOWHERE, Span
from vdsl.lang import ast
from vdsl.model import values as V
from vdsl.lang.signatures import NONZERO, OPTIONAL, REQUIRED, FieldDefault, P, Range, ge, gt

SETTINGS: dict[str, tuple[P, ...]] = {
    "volume": (
        P("density", "scalar", REQUIRED, doc="density rho, >= 0 (eq. 3.1)"),
        P("color", "color", FieldDefault("rgb(1, 1, 1)"), doc="scattering color c^S (eq. 3.3)"),
        P("emission", "color", OPTIONAL, doc="emitted color c^E (eq. 3.3); none by default"),
        P("bounds", "aabb", OPTIONAL, doc="the region the volume occupies; zero outside"),
    ),
    "light": (
        P("position", "vector3", REQUIRED, doc="point light position x^L (eq. 3.4)"),
        P("color", "color3", (1.0, 1.0, 1.0), doc="light color c^L, components >= 0"),
        P("shadow", "shadow", V.Shadow("march"), doc="how T^L (eq. 3.5) is found"),
    ),
    "camera": (
        P("eye", "vector3", REQUIRED, doc="camera position x_C (3.4)"),
        P("look_at", "vector3", (0.0, 0.0, 0.0), doc="point at the image centre"),
        P("up", "vector3", (0.0, 1.0, 0.0), NONZERO, doc="up direction v_C"),
        P("fov", "number", math.radians(40), Range(0, math.pi, True, True, unit="deg"),
          doc="horizontal field of view f_C"),
        P("aspect", "number", OPTIONAL, gt(0), doc="width / height; default: render width/height"),
        P("near", "number", 0.1, ge(0), doc="d_near"),
        P("far", "number", 100.0, gt(0), doc="d_far, > near"),
    ),
    "render": (
        P("width", "int", 640, ge(1, 16384), doc="image width in pixels"),
        P("height", "int", 360, ge(1, 16384), doc="image height in pixels"),
        P("step", "number", 0.01, gt(0), doc="march step Delta s (3.2)"),
        P("kappa", "number", 1.0, ge(0), doc="extinction kappa (eq. 3.1)"),
        P("phase", "phase", V.Phase("isotropic"), doc="phase function P (eqs. 3.8-3.12)"),
        P("transmittance", "transmittance", V.Transmittance("constant"),
          doc="Delta T per step (eqs. 3.25-3.28)"),
        P("jitter", "bool", False, doc="randomise the first sample along each ray"),
        P("threshold", "number", 1e-4, Range(0, 1, False, True),
          doc="stop a ray when its transmittance falls below this"),
        P("shadow_step", "number", OPTIONAL, gt(0),
          doc="step of shadow marches and DSM builds (eq. 3.5); default: step"),
        P("precision", "precision", OPTIONAL, doc="float32 | float64; the backend's default if absent"),
    ),
}


@dataclass(frozen=True)
class Volume:
    name: str
    density: ast.Expr
    color: ast.Expr                 # default: a checked rgb(1, 1, 1) node (synthesised)
    emission: ast.Expr | None
    bounds: V.AABB | None
    span: Span
    spans: dict[str, Span] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class Light:
    name: str
    position: V.Vec3
    color: V.Vec3
    shadow: V.Shadow
    span: Span
    spans: dict[str, Span] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class Camera:
    name: str
    eye: V.Vec3
    look_at: V.Vec3
    up: V.Vec3
    fov: float                      # radians
    aspect: float                   # given, or render width / height
    near: float
    far: float
    span: Span
    spans: dict[str, Span] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class RenderSettings:
    width: int = 640
    height: int = 360
    step: float = 0.01
    kappa: float = 1.0
    phase: V.Phase = V.Phase("isotropic")
    transmittance: V.Transmittance = V.Transmittance("constant")
    jitter: bool = False
    threshold: float = 1e-4
    shadow_step: float | None = None
    precision: str | None = None
    span: Span = NOWHERE
    spans: dict[str, Span] = field(default_factory=dict, compare=False)


def settings_markdown() -> str:
    """The scene settings table shown in docs/language.md (a test compares the two)."""
    from vdsl.lang.signatures import _show_default
    out = []
    for block, params in SETTINGS.items():
        out += ["", f"#### {block}", "", "| setting | type | default | range | meaning |",
                "|---|---|---|---|---|"]
        for p in params:
            if p.default is REQUIRED:
                d = "required"
            elif p.default is OPTIONAL:
                d = "none"
            elif p.name == "fov":
                d = f"{math.degrees(p.default):g} deg"
            else:
                d = _show_default(p)
                if isinstance(p.default, (V.Shadow, V.Phase, V.Transmittance)):
                    d = p.default.kind
                elif isinstance(p.default, bool):
                    d = str(p.default).lower()
            rng = p.range.describe() if p.range is not None else ""
            out.append(f"| `{p.name}` | {p.type} | {d} | {rng} | {p.doc.replace('|', chr(92) + '|')} |")
    return "\n".join(out).strip()
