"""Quality presets: `--quality draft|preview|final` (docs/accuracy.md, "Presets").

A preset rewrites a loaded program's render settings; the script text is untouched. The step
and the deep-shadow-map voxel are *relative* to the script's own values (the author's step
encodes the scene's feature size, which a preset cannot know); the transmittance rule, jitter
and the termination threshold are absolute.

    import vdsl
    from vdsl.scene.quality import apply_quality
    prog = vdsl.load("scene.vol")
    fast = apply_quality(prog, "draft")          # a new Program; prog is unchanged
    img = vdsl.render(fast, backend="c")

`apply_quality` returns a Program with its own cache key, so a compiled scene is never shared
between presets (the transmittance rule and jitter are compile-time switches of the marcher).
The values were chosen from the Pareto fronts of `vdslc bench accuracy`.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
from dataclasses import dataclass

from vdsl.model import values as V
from vdsl.scene.skipping import SkipOptions


@dataclass(frozen=True)
class Preset:
    name: str
    step_scale: float           # march step = script step * step_scale
    transmittance: str          # "constant" | "linear" | "sampled(n)"
    jitter: bool
    threshold: float            # early termination (primary: T < threshold; shadows: tau > -ln)
    dsm_voxel_scale: float      # dsm voxel = script's dsm voxel * dsm_voxel_scale
    precision: str | None = None  # None: the script's (or the backend default, float32)
    doc: str = ""
    skip: bool = True           # empty-space skipping (scene/skipping.py): exact where it
    skip_cells: int = 32        # proves density 0, so on in every preset; cells per box axis
    skip_lipschitz: bool = True  # the distance bound of an sdf ramp (scene/lipschitz.py): exact
                                 # too, kept by its cost model only where it pays

    def describe(self) -> str:
        return (f"step x{self.step_scale:g}, transmittance {self.transmittance}, "
                f"jitter {'on' if self.jitter else 'off'}, threshold {self.threshold:g}, "
                f"dsm voxel x{self.dsm_voxel_scale:g}"
                + (f", {self.precision}" if self.precision else "")
                + ("" if self.skip else ", no skipping")
                + (f", skip cells {self.skip_cells}" if self.skip and self.skip_cells != 32 else "")
                + (", no Lipschitz skip" if self.skip and not self.skip_lipschitz else ""))


PRESETS: dict[str, Preset] = {
    "draft": Preset("draft", step_scale=4.0, transmittance="constant", jitter=False,
                    threshold=1e-2, dsm_voxel_scale=2.0,
                    doc="look development: the cheapest point of every front"),
    "preview": Preset("preview", step_scale=2.0, transmittance="sampled(4)", jitter=False,
                      threshold=1e-3, dsm_voxel_scale=1.0,
                      doc="checking a shot: about the script's error, in less time"),
    "final": Preset("final", step_scale=1.0, transmittance="sampled(4)", jitter=False,
                    threshold=1e-4, dsm_voxel_scale=0.5,
                    doc="below the script's error: 1/4..1/16 of its march error, 1/4 of its DSM's"),
}
QUALITIES = tuple(PRESETS)


def preset(quality: str | Preset) -> Preset:
    if isinstance(quality, Preset):
        return quality
    try:
        return PRESETS[quality]
    except KeyError:
        raise ValueError(f"unknown quality {quality!r}; choose one of "
                         f"{', '.join(QUALITIES)}") from None


def _transmittance(text: str) -> V.Transmittance:
    if text.startswith("sampled"):
        n = int(text[text.index("(") + 1:text.index(")")]) if "(" in text else 4
        return V.Transmittance("sampled", n)
    return V.Transmittance(text)


def render_settings(render, p: Preset):
    """The checked RenderSettings (vdsl.lang.scene) with the preset applied."""
    return dataclasses.replace(
        render, step=render.step * p.step_scale, transmittance=_transmittance(p.transmittance),
        jitter=p.jitter, threshold=p.threshold,
        precision=p.precision if p.precision else render.precision)


def light_settings(light, p: Preset):
    """A checked Light with the preset's DSM voxel scale applied (other shadows unchanged)."""
    sh = light.shadow
    if sh.kind != "dsm":
        return light
    return dataclasses.replace(light, shadow=V.Shadow("dsm", (sh.voxel or 0.05) * p.dsm_voxel_scale))


def apply_quality(prog, quality: str | Preset | None):
    """A new Program: `prog` with the preset's render settings (None: `prog` itself).

    The fields (and any stamped grids) are shared with `prog`; only the scene settings differ,
    and the new program's key (which keys the compiled-scene cache) names the preset."""
    if quality is None:
        return prog
    p = preset(quality)
    checked = copy.copy(prog.checked)
    checked.render = render_settings(prog.checked.render, p)
    checked.lights = [light_settings(l, p) for l in prog.checked.lights]
    new = object.__new__(type(prog))
    new.__dict__.update(prog.__dict__)       # lowerer, IR caches, params, filename, source
    new.checked = checked
    new.key = hashlib.sha256(f"{prog.key}|quality|{p!r}".encode()).hexdigest()[:16]
    new.quality = p.name
    new.skip_options = SkipOptions(p.skip, p.skip_cells, p.skip_lipschitz)
    return new
