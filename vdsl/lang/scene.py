"""Scene blocks: their settings (names, types, defaults, ranges) and the checked volumes.

Camera, lights and render settings are the one scene model of vdsl/model/scene.py; the
defaults below are read from its dataclasses, so the language and the runtime share them.

Settings use the same parameter records (signatures.P) as the built-in forms, so they are
bound, kind-checked, folded and range-checked by the same code. Field-valued settings stay
ast expressions; everything else becomes python values.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from vdsl.core.errors import Span
from vdsl.lang import ast
from vdsl.model import values as V
from vdsl.model.scene import Camera, Light, RenderSettings
from vdsl.lang.signatures import NONZERO, OPTIONAL, REQUIRED, FieldDefault, P, Range, ge, gt

def _d(cls, name):
    """The model's default of a setting (one set of defaults: vdsl/model/scene.py)."""
    return cls.__dataclass_fields__[name].default


SETTINGS: dict[str, tuple[P, ...]] = {
    "volume": (
        P("density", "scalar", REQUIRED, doc="density rho, >= 0 (eq. 3.1)"),
        P("color", "color", FieldDefault("rgb(1, 1, 1)"), doc="scattering color c^S (eq. 3.3)"),
        P("emission", "color", OPTIONAL, doc="emitted color c^E (eq. 3.3); none by default"),
        P("bounds", "aabb", OPTIONAL, doc="the region the volume occupies; zero outside"),
    ),
    "light": (
        P("position", "vector3", REQUIRED, doc="point light position x^L (eq. 3.4)"),
        P("color", "color3", _d(Light, "color"), doc="light color c^L, components >= 0"),
        P("shadow", "shadow", _d(Light, "shadow"), doc="how T^L (eq. 3.5) is found"),
        P("falloff", "falloff", "none",
          doc="distance fall-off c^L / D^p: none (p = 0, eq. 3.4), linear, inverse_square, cubic"),
    ),
    "camera": (
        P("eye", "vector3", REQUIRED, doc="camera position x_C (3.4)"),
        P("look_at", "vector3", _d(Camera, "look_at"), doc="point at the image centre"),
        P("up", "vector3", _d(Camera, "up"), NONZERO, doc="up direction v_C"),
        P("fov", "number", _d(Camera, "fov"), Range(0, math.pi, True, True, unit="deg"),
          doc="horizontal field of view f_C"),
        P("aspect", "number", OPTIONAL, gt(0), doc="width / height; default: render width/height"),
        P("near", "number", _d(Camera, "near"), ge(0), doc="d_near"),
        P("far", "number", _d(Camera, "far"), gt(0), doc="d_far, > near"),
    ),
    "render": (
        P("width", "int", _d(RenderSettings, "width"), ge(1, 16384), doc="image width in pixels"),
        P("height", "int", _d(RenderSettings, "height"), ge(1, 16384), doc="image height in pixels"),
        P("step", "number", _d(RenderSettings, "step"), gt(0), doc="march step Delta s (3.2)"),
        P("kappa", "number", _d(RenderSettings, "kappa"), ge(0), doc="extinction kappa (eq. 3.1)"),
        P("phase", "phase", _d(RenderSettings, "phase"), doc="phase function P (eqs. 3.8-3.12)"),
        P("transmittance", "transmittance", _d(RenderSettings, "transmittance"),
          doc="Delta T per step (eqs. 3.25-3.28)"),
        P("jitter", "bool", _d(RenderSettings, "jitter"), doc="randomise the first sample along each ray"),
        P("threshold", "number", _d(RenderSettings, "threshold"), Range(0, 1, False, True),
          doc="stop a ray when its transmittance falls below this"),
        P("shadow_step", "number", OPTIONAL, gt(0),
          doc="step of shadow marches and DSM builds (eq. 3.5); default: step"),
        P("precision", "precision", OPTIONAL, doc="float32 | float64; the backend's default if absent"),
        P("deep_samples", "int", _d(RenderSettings, "deep_samples"), ge(1, 1024),
          doc="deep output (--deep, docs/deep.md): samples per pixel at most, merged in "
              "equal-opacity bins"),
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
