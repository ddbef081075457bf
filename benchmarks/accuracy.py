"""What accuracy costs in time: error against a reference and wall time, one knob at a time.

    vdslc bench accuracy [--quick] [-o DIR]          (or: python -m benchmarks.accuracy)

Every sweep moves one knob with the others at the language defaults (transmittance constant,
no jitter, threshold 1e-4, float32, C backend, march shadows) on fixed scenes:

  analytic scenes (closed-form references, constant emission so that L = c (1 - T) exactly and
  every error is the error of the optical depth):
    quad_box      box [-1,1]^3, rho = 0.5 (1 + 2 |x|^2): quadratic along every ray, smooth
                  between the AABB faces (which the marcher integrates exactly, "events")
    linear_box    box, rho = 1 + 0.4 x + 0.3 y + 0.2 z: linear along every ray
    quad_sphere   rho = 2 max(1 - |x|^2, 0): quadratic along the ray, a kink at the surface
    uniform_sphere rho = 1 inside the unit sphere: a jump at the surface
    gauss         rho = 2 exp(-|x|^2 / 0.25) in the box [-1.5,1.5]^3: smooth, decays to ~0
  converged-reference scene:
    cloud         fractal-noise sphere lit by one point light (HG 0.3, march shadows); its
                  reference is rendered in float64 with the step halved until the last change
                  is below the errors being measured (the report says how far)

Writes DIR/accuracy.csv (one row per measurement), DIR/orders.csv, DIR/*.png (log-log error
against time, Pareto front marked) and, in full mode, docs/accuracy.md and
docs/images/accuracy/*.png.  Times are medians of >= 3 runs with min-max.
"""
from __future__ import annotations

import csv
import dataclasses
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import vdsl  # noqa: E402
from vdsl.rendering import frame as R  # noqa: E402

COLUMNS = ["study", "scene", "knob", "value", "transmittance", "jitter", "precision", "backend",
           "step", "threshold", "width", "height", "reference", "rmse", "max_err", "rel_l2",
           "bias", "noise", "t_median", "t_min", "t_max", "repeats"]
ORDER_COLUMNS = ["scene", "transmittance", "jitter", "measured", "predicted", "tolerance",
                 "ok", "steps", "why"]
EMIT = (1.0, 0.6, 0.3)
RULES = ("constant", "linear", "sampled(4)")
QUICK_BUDGET_S = 60         # what --quick should take (warm build cache, 2 cores); reported
THRESHOLD_SLACK = 1e-7      # float32 rounding between a render and its threshold-1e-9 twin


# ------------------------------------------------------------------------------------------
# scenes
# ------------------------------------------------------------------------------------------
CAMERA = "camera c { eye = (0, 0.3, 4); look_at = (0, 0, 0); fov = 40 deg; aspect = 1; near = 0.1; far = 10 }"

ANALYTIC = {
    "quad_box": dict(
        decls="scalar d = 0.5 * (1 + 2 * dot(x, x))",
        lo=(-1, -1, -1), hi=(1, 1, 1), kappa=1.0),
    "linear_box": dict(
        decls="scalar d = 1 + 0.4 * x.x + 0.3 * x.y + 0.2 * x.z",
        lo=(-1, -1, -1), hi=(1, 1, 1), kappa=1.0),
    "quad_sphere": dict(
        decls="scalar d = 2 * max(1 - dot(x, x), 0)",
        lo=(-1.2, -1.2, -1.2), hi=(1.2, 1.2, 1.2), kappa=1.0),
    "uniform_sphere": dict(
        decls="scalar d = mask(sphere(radius = 1.0))",
        lo=(-1.2, -1.2, -1.2), hi=(1.2, 1.2, 1.2), kappa=1.0),
    "gauss": dict(
        decls="scalar d = 2 * exp(-dot(x, x) / 0.25)",
        lo=(-1.5, -1.5, -1.5), hi=(1.5, 1.5, 1.5), kappa=1.0),
}

CLOUD_DECLS = """
sdf    ball = sphere(radius = 0.8)
scalar n    = fractal(perlin(seed = 7), octaves = 3, roughness = 0.5, frequency = 2.5, fjump = 2.1)
scalar d    = 3 * ramp(ball + 0.35 * n, 0, 0.15)
"""
CLOUD_LO, CLOUD_HI = (-1.2, -1.2, -1.2), (1.2, 1.2, 1.2)


def render_block(width, height, step, kappa, transmittance="constant", jitter=False,
                 threshold=None, precision=None, phase=None) -> str:
    parts = [f"width = {width}", f"height = {height}", f"step = {step!r}", f"kappa = {kappa!r}",
             f"transmittance = {transmittance}", f"jitter = {'true' if jitter else 'false'}"]
    if threshold is not None:
        parts.append(f"threshold = {threshold!r}")
    if precision:
        parts.append(f"precision = {precision}")
    if phase:
        parts.append(f"phase = {phase}")
    return "render { " + "; ".join(parts) + " }"


def analytic_text(name, width, height, step=0.05, density="d", extra="", **opts) -> str:
    s = ANALYTIC[name]
    lo, hi = s["lo"], s["hi"]
    return "\n".join([
        s["decls"], extra,
        f"volume v {{ density = {density}; emission = rgb{EMIT}; bounds = aabb({lo}, {hi}) }}",
        CAMERA,
        render_block(width, height, step, s["kappa"], **opts), ""])


def cloud_text(width, height, step=0.02, shadow="march", density="d", decls="", **opts) -> str:
    return "\n".join([
        CLOUD_DECLS + decls,
        f"volume v {{ density = {density}; color = rgb(0.9, 0.85, 0.8); "
        f"bounds = aabb({CLOUD_LO}, {CLOUD_HI}) }}",
        f"light key {{ position = (3, 4, 2); color = rgb(1, 1, 1) * 8; shadow = {shadow} }}",
        CAMERA,
        render_block(width, height, step, 4.0, phase="hg(0.3)", **opts), ""])


# ------------------------------------------------------------------------------------------
# closed forms
# ------------------------------------------------------------------------------------------
def pixel_rays(eye, look_at, up, fov, width, height):
    """Pixel-centre rays exactly as the marcher builds them (eqs. 3.35-3.37, u = n x v), float64."""
    eye = np.asarray(eye, float)
    n = np.asarray(look_at, float) - eye
    n /= np.linalg.norm(n)
    up = np.asarray(up, float)
    v = up - up.dot(n) * n
    v /= np.linalg.norm(v)
    u = np.cross(n, v)
    tu = math.tan(fov / 2)
    xs = (np.arange(width) + 0.5) / width
    ys = 1 - (np.arange(height) + 0.5) / height
    uu = (2 * xs - 1) * tu
    vv = (2 * ys - 1) * tu / (width / height)
    q = uu[None, :, None] * u + vv[:, None, None] * v + n
    return eye, q / np.linalg.norm(q, axis=2, keepdims=True)


def _box_interval(eye, d, lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - eye) / d, (hi - eye) / d
    s0 = np.maximum(np.nanmax(np.minimum(t1, t2), axis=-1), 0.0)
    s1 = np.nanmin(np.maximum(t1, t2), axis=-1)
    s1 = np.maximum(s1, s0)
    return s0, s1


_erf = np.vectorize(math.erf)


def optical_depth(name, eye, d):
    """kappa * integral of rho along each pixel ray, in closed form (float64)."""
    s = ANALYTIC[name]
    k = s["kappa"]
    ed = d @ eye                        # e.d
    ee = float(eye @ eye)
    if name in ("quad_box", "linear_box", "gauss"):
        s0, s1 = _box_interval(eye, d, s["lo"], s["hi"])
        if name == "quad_box":          # 0.5 (1 + 2 (|e|^2 + 2 s e.d + s^2))
            I = 0.5 * ((1 + 2 * ee) * (s1 - s0) + 2 * ed * (s1**2 - s0**2) + 2 * (s1**3 - s0**3) / 3)
        elif name == "linear_box":
            g = np.array([0.4, 0.3, 0.2])
            I = (1 + g @ eye) * (s1 - s0) + (d @ g) * (s1**2 - s0**2) / 2
        else:                           # 2 exp(-(b^2 + (s - sc)^2) / sig^2)
            sig = 0.5
            sc, b2 = -ed, ee - ed**2
            I = 2 * np.exp(-b2 / sig**2) * sig * math.sqrt(math.pi) / 2 * (
                _erf((s1 - sc) / sig) - _erf((s0 - sc) / sig))
        return k * I
    b2 = ee - ed**2                     # squared distance of the ray from the centre
    h2 = np.maximum(1.0 - b2, 0.0)      # squared half chord of the unit sphere
    h = np.sqrt(h2)
    if name == "uniform_sphere":
        return k * 2 * h
    if name == "quad_sphere":           # 2 int_{-h}^{h} (h^2 - s^2) ds = 8 h^3 / 3
        return k * 8 * h**3 / 3
    raise KeyError(name)


def analytic_reference(name, width, height):
    eye, d = pixel_rays((0, 0.3, 4), (0, 0, 0), (0, 1, 0), math.radians(40), width, height)
    T = np.exp(-optical_depth(name, eye, d))
    out = np.empty((height, width, 4))
    for c in range(3):
        out[..., c] = EMIT[c] * (1 - T)
    out[..., 3] = 1 - T
    return out


# ------------------------------------------------------------------------------------------
# measuring
# ------------------------------------------------------------------------------------------
class Case:
    """A loaded, compiled script and its marcher objects; render(...) mutates only the
    runtime settings (step, threshold, shadow_step, frame)."""

    def __init__(self, text, backend="c", prog=None):
        self.text = text
        self.prog = prog if prog is not None else vdsl.loads(text)
        self.precision = self.prog.checked.render.precision or "float32"
        self.backend = backend
        self.camera, self.vols, self.lights, self.settings = R.scene_objects(self.prog)
        self.scene, self.effects = R.compile_scene(self.prog, backend, self.precision)
        self.data = getattr(self.scene, "scene_data", None)
        r = self.prog.checked.render
        self.transmittance = r.transmittance.kind + (
            f"({r.transmittance.samples})" if r.transmittance.kind == "sampled" else "")
        self.jitter = bool(r.jitter)

    def render(self, repeats=1, **runtime):
        s = dataclasses.replace(self.settings, **runtime)
        times, img = [], None
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            img = self.scene.render(self.camera, self.vols, self.lights, s,
                                    scene_data=self.data, report=False)
            times.append(time.perf_counter() - t0)
        return img.rgba.astype(np.float64), times, s


def metrics(img, ref):
    e = img - ref
    rmse = float(np.sqrt(np.mean(e * e)))
    mx = float(np.abs(e).max())
    nref = float(np.sqrt(np.sum(ref * ref)))
    return dict(rmse=rmse, max_err=mx, rel_l2=float(np.sqrt(np.sum(e * e))) / nref if nref else 0.0)


def fit_order(steps, errs):
    """Least-squares slope of log(err) against log(step)."""
    x, y = np.log(np.asarray(steps, float)), np.log(np.asarray(errs, float))
    return float(np.polyfit(x, y, 1)[0])


class Study:
    def __init__(self, quick, out_dir):
        self.quick = quick
        self.out = Path(out_dir)
        self.rows: list[dict] = []
        self.orders: list[dict] = []
        self.notes: dict[str, object] = {}
        self.W = 24 if quick else 64          # cloud images (W x W)
        self.Wa = 32 if quick else 128        # analytic images: cheap, and long enough to time
        self.repeats = 3
        self._refs: dict[str, np.ndarray] = {}
        self._cases: dict[tuple, Case] = {}
        self.t0 = time.perf_counter()

    # -- helpers ---------------------------------------------------------------------------
    def case(self, text, backend="c") -> Case:
        key = (text, backend)
        c = self._cases.get(key)
        if c is None:
            c = self._cases[key] = Case(text, backend)
        return c

    def row(self, study, scene, knob, value, case: Case, s, ref_name, img, ref, times, **extra):
        m = metrics(img, ref) if ref is not None else dict(rmse="", max_err="", rel_l2="")
        r = dict(study=study, scene=scene, knob=knob, value=value,
                 transmittance=case.transmittance, jitter=int(case.jitter),
                 precision=case.precision, backend=case.backend, step=s.step,
                 threshold=s.threshold, width=s.width, height=s.height, reference=ref_name,
                 bias="", noise="", t_median=statistics.median(times), t_min=min(times),
                 t_max=max(times), repeats=len(times))
        r.update(m)
        r.update(extra)
        self.rows.append(r)
        return r

    def ref(self, name):
        if name not in self._refs:
            self._refs[name] = analytic_reference(name, self.Wa, self.Wa)
        return self._refs[name]

    def timed(self, case: Case, **runtime):
        """Render `self.repeats` times (more, up to 9, while the renders take < 20 ms, so that
        the median is not one scheduler tick); returns (rgba, times, settings)."""
        img, times, s = case.render(repeats=self.repeats, **runtime)
        while statistics.median(times) < 0.02 and len(times) < 9:
            _, t, _ = case.render(repeats=2, **runtime)
            times += t
        return img, times, s

    def log(self, msg):
        print(f"[accuracy {time.perf_counter() - self.t0:6.1f}s] {msg}", flush=True)

    # -- the converged reference of the cloud ----------------------------------------------
    def cloud_reference(self):
        """float64, constant rule, no jitter, threshold 1e-6: step halved from 0.02 until the
        RMSE change falls below `target` or the step reaches `h_min`."""
        if "cloud" in self._refs:
            return self._refs["cloud"]
        target, h_min = (1e-3, 0.01) if self.quick else (2e-4, 0.005)
        case = self.case(cloud_text(self.W, self.W, precision="float64"))
        h, prev, hist = 0.02, None, []
        t0 = time.perf_counter()
        while True:
            img, _, _ = case.render(step=h, threshold=1e-6)
            if prev is not None:
                m = metrics(prev, img)
                hist.append((h, m["rmse"], m["max_err"]))
                if m["rmse"] < target or h <= h_min * 1.0001:
                    break
            prev = img
            h /= 2
        self.notes["cloud_ref"] = dict(step=h, history=hist, seconds=time.perf_counter() - t0,
                                       est_error=hist[-1][1] / 3, target=target)
        self._refs["cloud"] = img
        return img

    def scene_ref(self, scene):
        return self.cloud_reference() if scene == "cloud" else self.ref(scene)

    def text(self, scene, **kw):
        if scene == "cloud":
            return cloud_text(self.W, self.W, **kw)
        return analytic_text(scene, self.Wa, self.Wa, **kw)

    # -- 1. march step and the transmittance rule -----------------------------------------
    FLOOR = 2e-6     # ~20x the float32 rounding level of these images (linear_box: 1e-7)

    @staticmethod
    def predicted_order(scene, rule, jitter):
        """(order, why) from the analysis in docs/accuracy.md; None where theory gives none."""
        mc = rule.startswith("sampled") and jitter
        if scene == "uniform_sphere":
            return 1.0, "jump in rho inside a step: O(ds) per ray (MC: the straddling stratum)"
        if mc:
            return 1.5, "stratified MC: std ~ sqrt(l/12) |rho'| (ds/n)^(3/2)"
        if scene == "linear_box":
            return math.inf, "midpoint and trapezoid are exact on linear rho (events at faces)"
        if scene == "gauss":
            return None, "smooth, rho' ~ 0 at the faces: Euler-Maclaurin terms vanish (super-algebraic)"
        if scene == "cloud":
            return 2.0, ("asymptotically O(ds^2) (C0 kinks of ramp, smooth noise; MC: 1.5); not "
                         "tested: pre-asymptotic steps, the reference is itself a render")
        return 2.0, {"constant": "midpoint: +ds^3/24 rho'' per step",
                     "linear": "trapezoid: -ds^3/12 rho'' per step (x -2 the midpoint's)"}.get(
            rule, "composite midpoint on n sub-steps: midpoint error / n^2")

    def step_study(self):
        q = self.quick
        scenes = ["quad_box", "linear_box", "uniform_sphere"] + ([] if q else ["quad_sphere", "gauss"])
        steps = [0.4, 0.2, 0.1, 0.05] if q else [0.4, 0.2, 0.1, 0.05, 0.025, 0.0125]
        variants = [(r, False) for r in RULES] + [("sampled(4)", True)]
        for scene in scenes + ["cloud"]:
            ref = self.scene_ref(scene)
            sc_steps = ([0.08, 0.04] if q else [0.08, 0.04, 0.02, 0.01]) if scene == "cloud" else steps
            sc_vars = variants[:3] if (scene == "cloud" and q) else variants
            for rule, jit in sc_vars:
                case = self.case(self.text(scene, transmittance=rule, jitter=jit))
                errs, maxs = [], []
                for h in sc_steps:
                    img, times, s = self.timed(case, step=h)
                    r = self.row("step", scene, "step", h, case, s,
                                 "converged" if scene == "cloud" else "closed form", img, ref, times)
                    errs.append(r["rmse"])
                    maxs.append(r["max_err"])
                pred, why = self.predicted_order(scene, rule, jit)
                use = [(h, e) for h, e in zip(sc_steps, errs) if e > self.FLOOR]
                if scene == "cloud":
                    est = self.notes["cloud_ref"]["est_error"]
                    use = [(h, e) for h, e in use if e > 10 * est]
                if pred == math.inf:
                    meas = "exact" if max(maxs) < 10 * self.FLOOR else fit_order(sc_steps, errs)
                    ok = meas == "exact"
                    tol = ""
                elif len(use) >= 2:
                    meas = fit_order(*zip(*use))
                    tol = "" if pred is None else (0.3 if pred == 1.5 else 0.25)
                    ok = "" if pred is None else abs(meas - pred) <= tol
                    if scene == "cloud":      # asymptotic statement only: reported, not tested
                        tol, ok = "", ""
                else:
                    meas, tol, ok = "", "", ""
                self.orders.append(dict(
                    scene=scene, transmittance=rule, jitter=int(jit),
                    measured=meas if isinstance(meas, str) else round(meas, 3),
                    predicted="exact" if pred == math.inf else ("" if pred is None else pred),
                    tolerance=tol, ok=ok if ok == "" else int(bool(ok)),
                    steps=" ".join(f"{h:g}" for h, _ in use), why=why))
            self.log(f"step study: {scene}")

    # -- 2. jitter: bias against noise --------------------------------------------------------
    def jitter_study(self):
        q = self.quick
        K = 4 if q else 16
        plan = [("uniform_sphere", [0.1, 0.05] if q else [0.2, 0.1, 0.05, 0.025]),
                ("quad_box", [0.05])]
        if not q:
            plan.append(("cloud", [0.02]))
        for scene, steps in plan:
            ref = self.scene_ref(scene)
            k = 6 if scene == "cloud" else K
            for jit in (False, True):
                case = self.case(self.text(scene, jitter=jit))
                for h in steps:
                    imgs, times = [], []
                    for f in range(k if jit else 1):
                        img, t, s = (self.timed(case, step=h, frame=f) if f == 0
                                     else case.render(step=h, frame=f))
                        imgs.append(img)
                        times += t if f == 0 else []
                    stack = np.stack(imgs)
                    mean = stack.mean(axis=0)
                    noise = float(np.sqrt(np.mean(stack.var(axis=0, ddof=1)))) if jit else 0.0
                    b2 = float(np.mean((mean - ref) ** 2)) - (noise ** 2 / len(imgs) if jit else 0.0)
                    per = [metrics(im, ref) for im in imgs]
                    r = self.row("jitter", scene, "jitter", int(jit), case, s,
                                 "converged" if scene == "cloud" else "closed form", imgs[0], ref,
                                 times, bias=math.sqrt(max(b2, 0.0)), noise=noise, frames=len(imgs),
                                 bias_resolution=noise / math.sqrt(len(imgs)))
                    r["rmse"] = float(np.mean([m["rmse"] for m in per]))
                    r["max_err"] = float(max(m["max_err"] for m in per))
                    r["rel_l2"] = float(np.mean([m["rel_l2"] for m in per]))
        self.log("jitter study")

    # -- 3. early termination ---------------------------------------------------------------
    THRESHOLDS = [0.1, 0.03, 0.01, 3e-3, 1e-3, 1e-4, 1e-5, 1e-6]

    def threshold_study(self):
        q = self.quick
        ths = [0.1, 0.01, 1e-3, 1e-4] if q else self.THRESHOLDS
        # quad_box made opaque at run time (kappa 8: T ~ 2e-5 through the centre)
        case = self.case(self.text("quad_box"))
        eye, d = pixel_rays((0, 0.3, 4), (0, 0, 0), (0, 1, 0), math.radians(40), self.Wa, self.Wa)
        T = np.exp(-8 * optical_depth("quad_box", eye, d))
        closed = np.concatenate([np.stack([c * (1 - T) for c in EMIT], -1), (1 - T)[..., None]], -1)
        own, _, _ = case.render(kappa=8.0, threshold=1e-9)
        for th in ths:
            img, times, s = self.timed(case, kappa=8.0, threshold=th)
            self.row("threshold", "quad_box_k8", "threshold", th, case, s, "same step, threshold 1e-9",
                     img, own, times)
            self.row("threshold", "quad_box_k8", "threshold", th, case, s, "closed form",
                     img, closed, times)
        case = self.case(self.text("cloud"))
        own, _, _ = case.render(threshold=1e-9)
        conv = self.cloud_reference()
        for th in ths:
            img, times, s = self.timed(case, threshold=th)
            self.row("threshold", "cloud", "threshold", th, case, s, "same step, threshold 1e-9",
                     img, own, times)
            self.row("threshold", "cloud", "threshold", th, case, s, "converged", img, conv, times)
        self.log("threshold study")

    # -- 4. gridded density: interpolation order and voxel size -----------------------------
    def interp_study(self):
        q = self.quick
        voxels = [0.2, 0.1] if q else [0.2, 0.1, 0.05, 0.025]
        orders = [1, 2] if q else [1, 2, 3, 4]
        ref = analytic_reference("gauss", self.W, self.W)
        for N in orders:
            errs = []
            for vx in voxels:
                decls = (f"scalar g = stamp(d, grid = sparse(voxel = {vx}), "
                         f"bounds = aabb((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5)), interp = {N})")
                t0 = time.perf_counter()
                case = self.case(analytic_text("gauss", self.W, self.W, density="g",
                                               extra=decls))
                build = time.perf_counter() - t0
                img, times, s = self.timed(case)
                r = self.row("interp", "gauss", f"interp={N}", vx, case, s, "closed form", img,
                             ref, times, interp=N, voxel=vx, build_s=build,
                             grid_mb=math.ceil(math.ceil(3 / vx) / 8) ** 3 * 512 * 4 / 2**20)
                errs.append(r["rmse"])
            use = [(v, e) for v, e in zip(voxels, errs) if e > self.FLOOR]
            self.orders.append(dict(
                scene="gauss (stamped)", transmittance=f"interp={N} (in voxel size)", jitter=0,
                measured=round(fit_order(*zip(*use)), 3) if len(use) >= 2 else "",
                predicted=2 * N, tolerance="", ok="",
                steps=" ".join(f"{v:g}" for v, _ in use),
                why=f"Lagrange, 2N = {2 * N} taps per axis: exact to degree {2 * N - 1}"))
        self.log("interp study")

    # -- 5. finite-difference order against the symbolic gradient ---------------------------
    def fd_study(self):
        q = self.quick
        fds = [1, 2, 4, 8] if q else list(range(1, 9))
        plan = [(1, 0.1), (4, 0.1)] + ([] if q else [(1, 0.05), (4, 0.05)])
        pts = np.random.default_rng(7).uniform(-0.6, 0.6, (1000 if q else 2000, 3))
        exact = vdsl.loads("scalar d = 2 * exp(-dot(x, x) / 0.25)").field("d").grad(pts)
        nref = float(np.sqrt(np.sum(exact ** 2)))
        for M, vx in plan:
            if True:
                for N in fds:
                    p = vdsl.loads("scalar d = 2 * exp(-dot(x, x) / 0.25)\n"
                                   f"scalar g = stamp(d, grid = sparse(voxel = {vx}), "
                                   f"bounds = aabb((-2, -2, -2), (2, 2, 2)), interp = {M}, "
                                   f"fd_order = {N})")
                    f = p.field("g")
                    f.grad(pts[:8])             # compile and stamp outside the timing
                    times = []
                    for _ in range(self.repeats):
                        t0 = time.perf_counter()
                        g = f.grad(pts)
                        times.append(time.perf_counter() - t0)
                    e = g - exact
                    self.rows.append(dict(
                        study="fd", scene="gauss (stamped)", knob=f"interp={M}", value=N,
                        transmittance="", jitter="", precision="float32", backend="llvm",
                        step="", threshold="", width=len(pts), height="",
                        reference="symbolic grad", rmse=float(np.sqrt(np.mean(e * e))),
                        max_err=float(np.abs(e).max()),
                        rel_l2=float(np.sqrt(np.sum(e * e))) / nref, bias="", noise="",
                        t_median=statistics.median(times), t_min=min(times), t_max=max(times),
                        repeats=len(times), interp=M, voxel=vx, fd_order=N))
        # orders in the voxel size, from the two voxels (full mode)
        for M in sorted({m for m, _ in plan}):
            for N in fds:
                rr = {r["voxel"]: r["rmse"] for r in self.rows
                      if r["study"] == "fd" and r["interp"] == M and r["fd_order"] == N}
                if len(rr) < 2:
                    continue
                (v1, e1), (v0, e0) = sorted(rr.items())[:2]
                meas = math.log(e0 / e1) / math.log(v0 / v1)
                pred = min(2 * N, 2 * M)
                floor = 5 * 1.2e-7 * 4.0 / v1      # float32 data: eps * max|f| / voxel, x5
                tested = e1 > floor
                self.orders.append(dict(
                    scene="gauss grad (stamped)", transmittance=f"interp={M} fd_order={N} (in voxel)",
                    jitter=0, measured=round(meas, 3), predicted=pred,
                    tolerance=0.3 if tested else "", ok=int(abs(meas - pred) <= 0.3) if tested else "",
                    steps=f"{v0:g} {v1:g}",
                    why=("FD O(dx^2N) + interpolant O(dx^2M)" if tested else
                         f"at the float32 floor of the grid data (~{floor:.1g})")))
        self.log("fd study")

    # -- 1b. sampled(n): the error against n at a fixed step ---------------------------------
    def samples_study(self):
        q = self.quick
        ns = [2, 4, 8] if q else [1, 2, 4, 8, 16]
        h = 0.1
        ref = self.ref("quad_box")
        for jit in (False, True):
            errs = []
            for n in ns:
                case = self.case(self.text("quad_box", transmittance=f"sampled({n})", jitter=jit))
                img, times, s = self.timed(case, step=h)
                r = self.row("samples", "quad_box", "n", n, case, s, "closed form", img, ref, times)
                errs.append(r["rmse"])
            pred = 1.5 if jit else 2.0
            meas = -fit_order(ns, errs)
            self.orders.append(dict(
                scene="quad_box", transmittance=f"sampled(n) in n at step {h:g}", jitter=int(jit),
                measured=round(meas, 3), predicted=pred, tolerance=0.3 if jit else 0.25,
                ok=int(abs(meas - pred) <= (0.3 if jit else 0.25)),
                steps="n = " + " ".join(map(str, ns)),
                why="stratified MC: std ~ n^(-3/2)" if jit else "composite midpoint: error ~ n^(-2)"))
        self.log("samples study")

    # -- 6. deep shadow maps against secondary-march shadows --------------------------------
    def dsm_study(self):
        q = self.quick
        voxels = [0.4, 0.2, 0.1] if q else [0.4, 0.2, 0.1, 0.05, 0.025]
        march = self.case(self.text("cloud"))
        ref, times, s = self.timed(march)
        self.row("dsm", "cloud", "shadow", "march", march, s, "self", ref, ref, times)
        conv = self.cloud_reference()
        self.row("dsm", "cloud", "shadow", "march", march, s, "converged", ref, conv, times)
        case = self.case(self.text("cloud", shadow="dsm(voxel = 0.05)"))
        for vx in voxels:
            lights = [dataclasses.replace(l, shadow=dataclasses.replace(l.shadow, voxel=vx))
                      for l in case.lights]
            saved, case.lights = case.lights, lights
            img, times, s = self.timed(case)
            case.lights = saved
            self.row("dsm", "cloud", "dsm voxel", vx, case, s, "march shadows, same step",
                     img, ref, times, voxel=vx)
            self.row("dsm", "cloud", "dsm voxel", vx, case, s, "converged", img, conv, times,
                     voxel=vx)
        self.log("dsm study")

    # -- 7. float32 against float64 ---------------------------------------------------------
    def precision_study(self):
        q = self.quick
        steps = [0.1, 0.025] if q else [0.1, 0.025, 0.00625, 0.0015625]
        ref = self.ref("quad_box")
        for prec in ("float32", "float64"):
            case = self.case(self.text("quad_box", precision=prec))
            for h in steps:
                img, times, s = self.timed(case, step=h)
                self.row("precision", "quad_box", "precision", prec, case, s, "closed form",
                         img, ref, times)
        c64 = self.case(self.text("cloud", precision="float64"))
        r64, t64, s64 = self.timed(c64)
        c32 = self.case(self.text("cloud"))
        r32, t32, s32 = self.timed(c32)
        self.row("precision", "cloud", "precision", "float64", c64, s64, "float64, same step",
                 r64, r64, t64)
        self.row("precision", "cloud", "precision", "float32", c32, s32, "float64, same step",
                 r32, r64, t32)
        self.log("precision study")

    # -- 8. backends: time only, the images must agree ---------------------------------------
    BACKEND_TOL = 2e-4

    def backend_study(self):
        for scene in ("quad_box",) if self.quick else ("quad_box", "cloud"):
            imgs = {}
            for be in ("c", "llvm", "opencl"):
                try:
                    case = self.case(self.text(scene), backend=be)
                except Exception as exc:            # no OpenCL platform: say so, go on
                    self.notes.setdefault("backend_skipped", []).append(f"{scene}/{be}: {exc}")
                    continue
                img, times, s = self.timed(case)
                imgs[be] = img
                diff = float(np.abs(img - imgs["c"]).max())
                self.row("backend", scene, "backend", be, case, s, "C image", img, imgs["c"],
                         times, agree=int(diff <= self.BACKEND_TOL))
            for be, img in imgs.items():
                d = float(np.abs(img - imgs["c"]).max())
                assert d <= self.BACKEND_TOL, (
                    f"{scene}: backend {be} differs from C by {d:.3g} > {self.BACKEND_TOL}")
        self.log("backend study")

    # -- 8b. empty-space skipping: time and samples; the image must not move ---------------
    SKIP_CELLS = (8, 16, 32, 64)

    def skip_study(self):
        """Skipping off, then on at several grid resolutions (scene/skipping.py): the images
        are compared with skipping off, which they must equal bit for bit (docs/marcher.md
        §3), and with the scene's reference."""
        from vdsl.scene.skipping import with_skipping
        for scene in ("quad_box",) if self.quick else ("quad_box", "cloud"):
            text = self.text(scene)
            base = vdsl.loads(text)
            ref = self.scene_ref(scene)
            off = None
            for cells in (None,) + (self.SKIP_CELLS[:2] if self.quick else self.SKIP_CELLS):
                prog = with_skipping(base, cells is not None, cells or 32)
                case = self.case_from(prog, text, ("skip", cells))
                img, times, s = self.timed(case)
                samples = case.scene.render(case.camera, case.vols, case.lights, s,
                                            scene_data=case.data, report=False).stats.samples
                off = img if off is None else off
                self.row("skip", scene, "skip cells", cells or "off", case, s,
                         "converged" if scene == "cloud" else "closed form", img, ref, times,
                         samples=samples, same_as_off=int(np.array_equal(img, off)))
                assert np.array_equal(img, off), f"{scene}: skipping changed the image"
        self.log("skip study")

    # -- 9. the presets ----------------------------------------------------------------------
    PRESET_SCENES = ("quad_box", "uniform_sphere", "cloud")

    def preset_study(self):
        from vdsl.scene.quality import QUALITIES, apply_quality
        for scene in self.PRESET_SCENES:
            if self.quick and scene == "uniform_sphere":
                continue
            ref = self.scene_ref(scene)
            dsm = "dsm(voxel = 0.1)" if self.quick else "dsm(voxel = 0.05)"
            text = self.text(scene, shadow=dsm) if scene == "cloud" else self.text(scene)
            base = vdsl.loads(text)
            for qname in (None,) + QUALITIES:
                prog = apply_quality(base, qname)
                case = self.case_from(prog, text, qname)
                img, times, s = self.timed(case)
                self.row("preset", scene, "quality", qname or "script", case, s,
                         "converged" if scene == "cloud" else "closed form", img, ref, times)
        self.log("preset study")

    def case_from(self, prog, text, tag):
        key = (text, "c", tag)
        c = self._cases.get(key)
        if c is None:
            c = self._cases[key] = Case(text, "c", prog=prog)
        return c

    # -- all ----------------------------------------------------------------------------------
    def run(self):
        self.cloud_reference()
        self.log(f"cloud reference: step {self.notes['cloud_ref']['step']:g}")
        for f in (self.step_study, self.samples_study, self.jitter_study, self.threshold_study, self.interp_study,
                  self.fd_study, self.dsm_study, self.precision_study, self.backend_study,
                  self.skip_study, self.preset_study):
            f()
        self.notes["total_seconds"] = time.perf_counter() - self.t0
        self.notes["loadavg"] = os.getloadavg()


# ------------------------------------------------------------------------------------------
# output
# ------------------------------------------------------------------------------------------
def write_csv(path, rows, columns):
    extra = sorted({k for r in rows for k in r} - set(columns))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns) + extra, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(r.get(k, "")) for k in list(columns) + extra})


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    return v


def pareto(points):
    """Indices of the non-dominated (time, error) points: no other is both faster and better."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    out, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            out.append(i)
            best = points[i][1]
    return out


def _series_plot(ax, series, title, xlabel="wall time (s), median, bars min-max",
                 ylabel="RMSE of linear RGBA", annotate=None):
    """series: {label: [row, ...]}; one line per series, the Pareto front over all of them."""
    allpts = []
    for label, rows in series.items():
        rows = [r for r in rows if r["rmse"] not in ("", None) and r["rmse"] > 0]
        if not rows:
            continue
        t = np.array([r["t_median"] for r in rows])
        e = np.array([r["rmse"] for r in rows])
        lo = t - np.array([r["t_min"] for r in rows])
        hi = np.array([r["t_max"] for r in rows]) - t
        ax.errorbar(t, e, xerr=[lo, hi], marker="o", ms=4, capsize=2, label=label, lw=1)
        if annotate:
            for r in rows:
                ax.annotate(annotate(r), (r["t_median"], r["rmse"]), fontsize=6,
                            textcoords="offset points", xytext=(3, 3))
        allpts += [(r["t_median"], r["rmse"], label) for r in rows]
    if allpts:
        idx = pareto([(p[0], p[1]) for p in allpts])
        px = [allpts[i][0] for i in idx]
        py = [allpts[i][1] for i in idx]
        ax.step(px, py, where="post", color="k", lw=2, alpha=0.35, zorder=0,
                label="Pareto front")
        ax.scatter(px, py, s=90, facecolors="none", edgecolors="k", zorder=5)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=6)


def plots(study: Study, out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = study.rows
    made = []

    def sel(**kw):
        return [r for r in rows if all(r.get(k) == v for k, v in kw.items())]

    def save(fig, name):
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p)

    # step: error against time, one panel per scene
    scenes = list(dict.fromkeys(r["scene"] for r in sel(study="step")))
    fig, axes = plt.subplots(2, (len(scenes) + 1) // 2, figsize=(4.2 * ((len(scenes) + 1) // 2), 7.2))
    axes = np.atleast_1d(axes).ravel()
    for ax, sc in zip(axes, scenes):
        series = {}
        for r in sel(study="step", scene=sc):
            series.setdefault(r["transmittance"] + (" +jitter" if r["jitter"] else ""), []).append(r)
        _series_plot(ax, series, f"march step: {sc}", annotate=lambda r: f"{r['step']:g}")
    for ax in axes[len(scenes):]:
        ax.axis("off")
    save(fig, "step_error_time.png")

    # step: error against step (the orders)
    fig, axes = plt.subplots(2, (len(scenes) + 1) // 2, figsize=(4.2 * ((len(scenes) + 1) // 2), 7.2))
    axes = np.atleast_1d(axes).ravel()
    for ax, sc in zip(axes, scenes):
        for r0 in study.orders:
            if r0["scene"] != sc:
                continue
            rr = [r for r in sel(study="step", scene=sc, transmittance=r0["transmittance"],
                                 jitter=r0["jitter"])]
            h = [r["step"] for r in rr]
            e = [r["rmse"] for r in rr]
            lab = r0["transmittance"] + (" +jitter" if r0["jitter"] else "")
            ax.loglog(h, e, "o-", ms=4, lw=1, label=f"{lab}: p={r0['measured']} (theory {r0['predicted']})")
        hh = np.array([min(r["step"] for r in sel(study="step", scene=sc)),
                       max(r["step"] for r in sel(study="step", scene=sc))])
        ax.axhline(study.FLOOR, color="gray", ls=":", lw=1)
        ax.set_title(f"convergence in the step: {sc}", fontsize=9)
        ax.set_xlabel("step ds", fontsize=8)
        ax.set_ylabel("RMSE", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=6)
        del hh
    for ax in axes[len(scenes):]:
        ax.axis("off")
    save(fig, "step_orders.png")

    # jitter: bias and noise against step
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for jit, mk in ((0, "o-"), (1, "s-")):
        rr = sel(study="jitter", scene="uniform_sphere", value=jit)
        h = [r["step"] for r in rr]
        axes[0].loglog(h, [max(r["bias"], 1e-9) for r in rr], mk, label=f"bias, jitter {'on' if jit else 'off'}")
        if jit:
            axes[0].loglog(h, [r["noise"] for r in rr], "^--", label="noise (per-pixel std), jitter on")
    axes[0].set_title("jitter on a jump (uniform sphere)", fontsize=9)
    axes[0].set_xlabel("step ds", fontsize=8)
    axes[0].set_ylabel("RMS over pixels", fontsize=8)
    axes[0].legend(fontsize=7)
    axes[0].grid(True, which="both", alpha=0.25)
    series = {}
    for r in sel(study="jitter"):
        series.setdefault(f"{r['scene']} jitter {'on' if r['value'] else 'off'}", []).append(r)
    _series_plot(axes[1], series, "jitter: single-frame RMSE against time",
                 annotate=lambda r: f"{r['step']:g}")
    save(fig, "jitter.png")

    # threshold
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, sc in zip(axes, ("quad_box_k8", "cloud")):
        rr = [r for r in sel(study="threshold", scene=sc) if r["reference"].startswith("same step")]
        _series_plot(ax, {"threshold (own error)": rr}, f"early termination: {sc}",
                     annotate=lambda r: f"{r['threshold']:g}")
    save(fig, "threshold.png")

    # interp / voxel
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    series = {}
    for r in sel(study="interp"):
        series.setdefault(r["knob"], []).append(r)
    _series_plot(axes[0], series, "gridded density (gauss): interp order N, voxel",
                 annotate=lambda r: f"{r['voxel']:g}")
    for k, rr in series.items():
        axes[1].loglog([r["voxel"] for r in rr], [r["rmse"] for r in rr], "o-", ms=4, label=k)
    axes[1].axhline(study.FLOOR, color="gray", ls=":", lw=1)
    axes[1].set_xlabel("voxel size", fontsize=8)
    axes[1].set_ylabel("RMSE", fontsize=8)
    axes[1].set_title("error against voxel size", fontsize=9)
    axes[1].legend(fontsize=7)
    axes[1].grid(True, which="both", alpha=0.25)
    save(fig, "interp.png")

    # fd
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    series = {}
    for r in sel(study="fd"):
        series.setdefault(f"{r['knob']}, voxel {r['voxel']:g}", []).append(r)
    _series_plot(axes[0], series, "grad of a stamped field: fd_order N",
                 xlabel="time of grad at the points (s)", ylabel="RMSE of the gradient",
                 annotate=lambda r: f"{r['fd_order']}")
    for k, rr in series.items():
        axes[1].semilogy([r["fd_order"] for r in rr], [r["rmse"] for r in rr], "o-", ms=4, label=k)
    axes[1].set_xlabel("fd_order N", fontsize=8)
    axes[1].set_ylabel("RMSE of the gradient", fontsize=8)
    axes[1].set_title("gradient error against fd_order", fontsize=9)
    axes[1].legend(fontsize=7)
    axes[1].grid(True, which="both", alpha=0.25)
    save(fig, "fd.png")

    # dsm
    fig, ax = plt.subplots(figsize=(5, 3.8))
    rr = [r for r in sel(study="dsm", knob="dsm voxel") if r["reference"] == "march shadows, same step"]
    _series_plot(ax, {"dsm(voxel)": rr}, "deep shadow map against march shadows (cloud)",
                 annotate=lambda r: f"{r['voxel']:g}")
    m = [r for r in sel(study="dsm", knob="shadow") if r["reference"] == "converged"]
    if m:
        ax.axvline(m[0]["t_median"], color="r", ls="--", lw=1, label="march shadows: time")
        ax.legend(fontsize=6)
    save(fig, "dsm.png")

    # precision
    fig, ax = plt.subplots(figsize=(5, 3.8))
    series = {}
    for r in sel(study="precision", scene="quad_box"):
        series.setdefault(r["value"], []).append(r)
    _series_plot(ax, series, "float32 against float64 (quad_box, closed form)",
                 annotate=lambda r: f"{r['step']:g}")
    save(fig, "precision.png")

    # backends
    fig, ax = plt.subplots(figsize=(5, 3.4))
    rr = sel(study="backend")
    labels = [f"{r['scene']}\n{r['backend']}" for r in rr]
    t = np.array([r["t_median"] for r in rr])
    ax.bar(range(len(rr)), t, yerr=[t - [r["t_min"] for r in rr], np.array([r["t_max"] for r in rr]) - t],
           capsize=3, color=["C0", "C1", "C2"] * (len(rr) // 3 + 1))
    ax.set_xticks(range(len(rr)))
    ax.set_xticklabels(labels, fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("render time (s)", fontsize=8)
    ax.set_title("backends at equal settings (images agree)", fontsize=9)
    save(fig, "backends.png")

    # presets over the step fronts
    fig, axes = plt.subplots(1, len(Study.PRESET_SCENES), figsize=(4.2 * len(Study.PRESET_SCENES), 3.8))
    for ax, sc in zip(np.atleast_1d(axes), Study.PRESET_SCENES):
        series = {}
        for r in sel(study="step", scene=sc):
            series.setdefault(r["transmittance"] + (" +jitter" if r["jitter"] else ""), []).append(r)
        _series_plot(ax, series, f"presets on the step front: {sc}")
        for r in sel(study="preset", scene=sc):
            ax.scatter([r["t_median"]], [r["rmse"]], marker="*", s=120, zorder=6)
            ax.annotate(r["value"], (r["t_median"], r["rmse"]), fontsize=8, weight="bold",
                        textcoords="offset points", xytext=(4, -8))
    save(fig, "presets.png")
    return made


# ------------------------------------------------------------------------------------------
# docs/accuracy.md
# ------------------------------------------------------------------------------------------
def _g(v, d=3):
    if v in ("", None):
        return ""
    if isinstance(v, str):
        return v
    if v == 0:
        return "0"
    return f"{v:.{d}g}"


def _cell(c):
    import re
    return re.sub(r"(?<!\\)\|", r"\\|", c if isinstance(c, str) else _g(c))


def _table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _t(r):
    if r["t_median"] >= 1:
        return f"{r['t_median']:.3g} s ({r['t_min']:.3g}–{r['t_max']:.3g})"
    return f"{r['t_median'] * 1e3:.3g} ms ({r['t_min'] * 1e3:.3g}–{r['t_max'] * 1e3:.3g})"


def render_doc(study: Study) -> str:
    from vdsl.scene.quality import PRESETS
    rows, notes = study.rows, study.notes
    W, Wa = study.W, study.Wa

    def sel(**kw):
        return [r for r in rows if all(r.get(k) == v for k, v in kw.items())]

    def one(**kw):
        rr = sel(**kw)
        return rr[0] if rr else None

    cref = notes["cloud_ref"]
    hist = "; ".join(f"{h:g}: RMSE change {e:.2g} (max {m:.2g})" for h, e, m in cref["history"])
    la = notes.get("loadavg", (0, 0, 0))
    L = []
    A = L.append
    A("# Accuracy and what it costs in time")
    A("")
    A("Generated by `vdslc bench accuracy` (`benchmarks/accuracy.py`; CSV and plots in the output "
      "folder, the figures below copied to `docs/images/accuracy/`). Each sweep moves **one** knob "
      "with the others at the language defaults (transmittance `constant`, no jitter, threshold "
      "1e-4, float32, C backend, march shadows). Errors are of linear premultiplied RGBA against a "
      "reference: RMSE over all pixels and channels, the maximum absolute error, and the relative "
      "L2 norm ‖img − ref‖₂/‖ref‖₂ (in the CSV). Times are wall-clock medians of ≥ 3 renders "
      "(more, up to 9, for renders under 20 ms) with min–max; they include the DSM build and "
      "exclude compilation.")
    A("")
    A(f"This run: {notes['total_seconds']:.0f} s on a {os.cpu_count()}-core machine shared with other "
      f"jobs (load average {la[0]:.1f} / {la[1]:.1f} / {la[2]:.1f} at the end), so times carry "
      f"scheduler noise of tens of percent: read the spreads. Images: analytic scenes {Wa}×{Wa}, "
      f"cloud and gridded scenes {W}×{W}.")
    A("")
    A("## Scenes and references")
    A("")
    A("Camera at (0, 0.3, 4) looking at the origin, 40° field of view. The analytic scenes emit a "
      f"constant colour c = {EMIT} and do not scatter, so L = c (1 − T) holds exactly at any step "
      "(the marcher's weights T(1 − ΔT) telescope) and every error is the error of the optical "
      "depth τ = κ∫ρ ds; the references are closed forms evaluated in float64 on the same pixel rays.")
    A("")
    A(_table(["scene", "density", "along a ray", "closed form of ∫ρ ds"], [
        ["quad_box", "0.5 (1 + 2 \\|x\\|²) in the box [−1, 1]³", "quadratic, smooth between the faces",
         "0.5[(1 + 2\\|e\\|²)Δ + 2(e·d)(s₁² − s₀²) + 2(s₁³ − s₀³)/3]"],
        ["linear_box", "1 + 0.4x + 0.3y + 0.2z in the box", "linear", "(1 + g·e)Δ + (g·d)(s₁² − s₀²)/2"],
        ["quad_sphere", "2 max(1 − \\|x\\|², 0)", "quadratic, C⁰ kink at the surface", "8h³/3, h the half chord"],
        ["uniform_sphere", "mask(sphere(1))", "a jump at the surface", "2h"],
        ["gauss", "2 exp(−\\|x\\|²/0.25) in [−1.5, 1.5]³", "smooth, ρ′ ≈ 0 at the faces",
         "2 e^(−b²/σ²) σ√π/2 [erf((s₁ − s_c)/σ) − erf((s₀ − s_c)/σ)]"],
    ]))
    A("")
    A("(e the eye, d the unit ray, [s₀, s₁] the ray's interval in the box, Δ = s₁ − s₀, b the "
      "ray's distance from the origin, s_c = −e·d.)")
    A("")
    A("**cloud** (no closed form): `3 ramp(sphere(0.8) + 0.35 fractal(perlin, 3 octaves), 0, 0.15)` "
      "in [−1.2, 1.2]³, κ = 4, one point light (colour 8, HG g = 0.3), march shadows. Its "
      "reference is a **converged render**: float64, constant rule, threshold 1e-6, the step "
      f"halved from 0.02 until the RMSE change fell below {cref['target']:g} or the step reached "
      f"its floor — here it stopped at step **{cref['step']:g}** ({hist}). With the measured "
      f"order 2 the reference's own error is about a third of the last change, "
      f"**≈ {cref['est_error']:.2g} RMSE**; cloud errors within 10× of that are not used to fit "
      f"orders, and the cloud's smallest errors below carry that uncertainty. Building it took "
      f"{cref['seconds']:.0f} s.")
    A("")

    # ---- 1. step
    A("## 1. March step Δs and the transmittance rule")
    A("")
    A("**What the marcher samples** (`runtime_c/march.c`, `vdsl_march_pixel`). The ray is cut "
      "at the global lattice t_k = (k + o)Δs and at every AABB face (\"events\"), so each "
      "sub-interval [a, b] (length ≤ Δs) lies wholly inside or outside every box. Per "
      "sub-interval, with t_m = (a + b)/2:")
    A("")
    A("* `constant` (3.25): ⟨ρ⟩ = ρ(t_m) — the **midpoint rule**;")
    A("* `linear` (3.26): ⟨ρ⟩ = (ρ(a) + ρ(b))/2, ρ(b) reused as the next ρ(a) — the **trapezoid "
      "rule** (one new density per step, plus ρ(t_m) for the colour);")
    A("* `sampled(n)` (3.27–3.28): the mean of ρ at a + (i + u_i)Δs/n, i = 0..n−1, with "
      "u_i = ½ without jitter — the **composite midpoint rule on n sub-steps** — and u_i hashed "
      "per (pixel, k, i) with jitter — **stratified Monte Carlo**;")
    A("* then ΔT = exp(−κ⟨ρ⟩ds), L += c^T(t_m) T (1 − ΔT), T ← T ΔT. With a constant colour "
      "Σ T(1 − ΔT) telescopes, so L = c(1 − T) and the image error is c·T·δτ to first order: "
      "the order of the image error is the order of the quadrature of ∫ρ.")
    A("")
    A("**Predicted orders.** On one sub-interval of length h the midpoint rule's error is "
      "∫ρ − hρ(t_m) = +h³ρ″/24 + O(h⁵) and the trapezoid's is −h³ρ″/12 + O(h⁵): both are "
      "O(h³) per step, **O(Δs²) globally** (Δs⁻¹ steps), with the trapezoid's error −2× the "
      "midpoint's. Consequences for the scenes:")
    A("")
    A("* smooth ρ between events (quad_box): order 2 for `constant`, `linear` and `sampled(n)`; "
      "\\|error(linear)/error(constant)\\| → 2 and error(sampled(n))/error(constant) → 1/n²;")
    A("* ρ linear along the ray (linear_box): both rules are **exact** (error at float32 rounding);")
    A("* a C⁰ kink inside a step (quad_sphere's surface): that step's error is O(h²·[ρ′]), one "
      "per ray, so still order 2;")
    A("* a jump inside a step (uniform_sphere): that step's error is up to ½ h [ρ], **order 1** "
      "for every rule (sampled(n): the jump's stratum, still O(Δs/n));")
    A("* smooth ρ whose derivatives vanish at the ends (gauss): the Euler–Maclaurin terms of "
      "the composite rules, (Δs²/24)[ρ′]ₐᵇ + …, all vanish: convergence is faster than any power "
      "until float32 rounding (~1e-7) stops it — no finite order to predict;")
    A("* `sampled(n)` with jitter: unbiased for ∫ρ, with stratum width w = Δs/n the per-stratum "
      "variance is w²·Var ρ ≈ w⁴ρ′²/12, and a ray of length ℓ has ℓ/w strata, so the standard "
      "deviation is √(ℓ/12)·\\|ρ′\\|·(Δs/n)^{3/2}: **order 3/2 in Δs and n^{−3/2} in n** "
      "(plain, unstratified MC would be (Δs/n)^{1/2}); on a jump, order 1. The exponential adds "
      "a Jensen bias of order Var, O(Δs³), below the noise.")
    A("")
    A("**Measured** (least-squares slope of log RMSE against log Δs, over the steps listed, "
      f"RMSE > {study.FLOOR:g} ≈ 20× the float32 rounding level; `ok` = within the tolerance):")
    A("")
    A(_table(["scene", "rule", "jitter", "measured", "theory", "tol.", "ok", "steps used", "why"],
             [[o["scene"], o["transmittance"], "on" if o["jitter"] else "off", _g(o["measured"]),
               _g(o["predicted"]), _g(o["tolerance"]) if o["predicted"] != "" else "",
               {1: "yes", 0: "**no**"}.get(o["ok"], ""),
               o["steps"], o["why"]] for o in study.orders
              if o["transmittance"] in RULES and o["scene"] in ANALYTIC or o["scene"] == "cloud"]))
    A("")
    qb = {(r["transmittance"], r["jitter"], r["step"]): r for r in sel(study="step", scene="quad_box")}
    ratio_rows = []
    for h in sorted({k[2] for k in qb}, reverse=True):
        c, l, s4 = qb.get(("constant", 0, h)), qb.get(("linear", 0, h)), qb.get(("sampled(4)", 0, h))
        if c and l and s4:
            ratio_rows.append([_g(h), _g(c["rmse"]), _g(l["rmse"] / c["rmse"]), _g(s4["rmse"] / c["rmse"])])
    A("The error constants on quad_box (theory: linear/constant = 2, sampled(4)/constant = "
      "1/16 = 0.0625):")
    A("")
    A(_table(["Δs", "RMSE constant", "linear / constant", "sampled(4) / constant"], ratio_rows))
    A("")
    A("![orders](images/accuracy/step_orders.png)")
    A("")
    A("Error against time, each point one step (labels), the Pareto front (no other point is both "
      "faster and more accurate) circled:")
    A("")
    A("![step: error against time](images/accuracy/step_error_time.png)")
    A("")
    front_count = {}
    for sc in dict.fromkeys(r["scene"] for r in sel(study="step")):
        rr = [r for r in sel(study="step", scene=sc) if r["rmse"] > 0]
        for i in pareto([(r["t_median"], r["rmse"]) for r in rr]):
            k = rr[i]["transmittance"] + (" +jitter" if rr[i]["jitter"] else "")
            front_count.setdefault(k, []).append(sc)
    A("How often each rule is on a scene's front (points): " + "; ".join(
        f"**{k}** {len(v)} ({', '.join(sorted(set(v)))})" for k, v in sorted(front_count.items())) + ".")
    A("")
    cl = {(r["transmittance"], r["jitter"], r["step"]): r for r in sel(study="step", scene="cloud")}
    lin_wins = []
    for sc in dict.fromkeys(r["scene"] for r in sel(study="step")):
        st_ = {(r["transmittance"], r["jitter"], r["step"]): r for r in sel(study="step", scene=sc)}
        for (tr, j, h), r in st_.items():
            c = st_.get(("constant", 0, h))
            if tr == "linear" and c and r["rmse"] < 0.9 * c["rmse"] and c["rmse"] > study.FLOOR:
                lin_wins.append(f"{sc} Δs = {h:g}")
    A("Reading the fronts: `linear` gains nothing over `constant` — at the same step its error is "
      "never more than 10% below constant's where either is above the rounding floor"
      + (f" except {', '.join(lin_wins)}" if lin_wins else "") +
      " (on quad_box it is 2× constant's at every step, as derived), and it evaluates the density "
      "twice per step (the end for ΔT, the midpoint for the colour); where it touches a front "
      "it is level with a `constant` point within timing noise, or on linear_box/gauss where "
      "every rule sits at the float32 floor. `sampled(4)` without jitter reaches the "
      "error of `constant` at a 4× smaller step for less time on the emissive scenes, because "
      "its extra samples are density-only while a step also pays for colour and lighting. On "
      "the lit cloud the march shadows make each step cost ∝ 1/Δs (a shadow march per sample at "
      "shadow step = Δs), so time ∝ Δs⁻² and error ∝ Δs²: `constant` and `sampled(4)` "
      "alternate on the front there"
      + (f" (e.g. Δs = 0.02: constant {_g(cl[('constant', 0, 0.02)]['rmse'])} in "
         f"{_t(cl[('constant', 0, 0.02)])}, sampled(4) {_g(cl[('sampled(4)', 0, 0.02)]['rmse'])} in "
         f"{_t(cl[('sampled(4)', 0, 0.02)])})" if ("constant", 0, 0.02) in cl and
         ("sampled(4)", 0, 0.02) in cl else "") +
      ". `sampled(4)` with jitter trades its deterministic O(Δs²) error for O(Δs^{3/2}) noise "
      "and is off the RMSE front wherever ρ is smooth; it pays on jumps only.")
    A("")

    # ---- samples
    sm = sel(study="samples")
    if sm:
        A("### sampled(n) against n (quad_box, Δs = 0.1)")
        A("")
        A(_table(["n", "RMSE, no jitter", "time", "RMSE, jitter", "time"],
                 [[str(n), _g(a["rmse"]), _t(a), _g(b["rmse"]), _t(b)] for n in
                  sorted({r["value"] for r in sm})
                  for a in [one(study="samples", value=n, jitter=0)]
                  for b in [one(study="samples", value=n, jitter=1)] if a and b]))
        A("")
        so = [o for o in study.orders if o["transmittance"].startswith("sampled(n)")]
        A("Measured slopes in n: " + "; ".join(
            f"jitter {'on' if o['jitter'] else 'off'}: {o['measured']} (theory {o['predicted']})"
            for o in so) + ". Without jitter n = 1 is the `constant` rule exactly.")
        A("")

    # ---- 2. jitter
    A("## 2. Jitter: bias against noise")
    A("")
    A("Jitter draws one lattice offset o per pixel (and, for `sampled`, the sub-sample "
      "positions) from a hash of (pixel, frame, seed). Over frames f = 0..K−1 the per-pixel mean "
      "and standard deviation give **bias** = RMS over pixels of (mean − reference), corrected for "
      "the mean's own noise (bias² ≈ mean((m − ref)²) − noise²/K; 0 means below the resolution "
      "noise/√K), and **noise** = RMS over pixels of the per-pixel standard deviation. Without "
      "jitter the error is deterministic: bias = RMSE, noise = 0. RMSE is the mean single-frame "
      "RMSE.")
    A("")
    A("Theory: with a uniformly random offset the midpoint sum is an unbiased estimate of ∫ρ "
      "(each point of the ray is sampled with density 1/Δs), so on a jump the O(Δs) error of a "
      "fixed lattice — the same for neighbouring pixels, i.e. **banding** — becomes zero-mean "
      "noise of the same size, leaving a Jensen bias from exp of order Var(τ) = O(Δs²). On "
      "smooth ρ the O(Δs²) error is the same on every lattice, and jitter changes nothing.")
    A("")
    A(_table(["scene", "Δs", "jitter", "frames", "bias", "noise", "single-frame RMSE", "max", "time / frame"],
             [[r["scene"], _g(r["step"]), "on" if r["value"] else "off", str(r.get("frames", 1)),
               _g(r["bias"]) + (f" (res. {_g(r['bias_resolution'], 2)})" if r["value"] else ""),
               _g(r["noise"]), _g(r["rmse"]), _g(r["max_err"]), _t(r)] for r in sel(study="jitter")]))
    A("")
    A("![jitter](images/accuracy/jitter.png)")
    A("")
    A("So jitter does not lower the RMSE of one frame; it removes the structured part (the "
      "bias falls by an order of magnitude or more on the jump) and costs no extra density "
      "evaluations. "
      "Noise averages away over frames (or pixels of a filter); banding does not.")
    A("")

    # ---- 3. threshold
    A("## 3. Early termination threshold")
    A("")
    A("A ray stops once T < threshold; what is not marched is at most threshold·max c "
      "(max c = 1 here), and shadow rays stop once κ∫ρ > −ln threshold (T^L underestimated by "
      "less than the threshold). Prediction: max error ≤ threshold, RMSE ∝ threshold (order 1). "
      "Two scenes: quad_box made opaque at run time (κ = 8, T ≈ 2e-5 through the centre; closed "
      "form) and the cloud; the error shown is the knob's own, against the same render with "
      "threshold 1e-9 (the total error against the closed form / converged reference is in the "
      "CSV).")
    A("")
    th = sel(study="threshold")
    A(_table(["threshold", "quad_box κ=8: RMSE", "max", "time", "cloud: RMSE", "max", "time",
              "cloud vs converged"],
             [[_g(t), _g(a["rmse"]), _g(a["max_err"]), _t(a), _g(b["rmse"]), _g(b["max_err"]), _t(b),
               _g(c["rmse"])]
              for t in sorted({r["threshold"] for r in th}, reverse=True)
              for a in [one(study="threshold", scene="quad_box_k8", threshold=t,
                            reference="same step, threshold 1e-9")]
              for b in [one(study="threshold", scene="cloud", threshold=t,
                            reference="same step, threshold 1e-9")]
              for c in [one(study="threshold", scene="cloud", threshold=t, reference="converged")]
              if a and b and c]))
    A("")
    A("![threshold](images/accuracy/threshold.png)")
    A("")
    mx_ok = all(r["max_err"] <= 1.001 * r["threshold"] + THRESHOLD_SLACK
                for r in th if r["reference"].startswith("same"))
    A(f"The bound max error ≤ threshold (+ {THRESHOLD_SLACK:g} for float32 rounding of the two "
      f"renders) holds in every row: **{'yes' if mx_ok else 'NO'}**. "
      "The saving is in the cloud (opaque core, shadow rays through it): a threshold of 1e-3 "
      "costs an error at or below the cloud's step error at the default Δs (last column: the "
      "total stays at the step error) and saves time against 1e-4 — a nearly free speed knob "
      "down to there; above it the termination error dominates.")
    A("")

    # ---- 4. interp
    A("## 4. Gridded density: interpolation order N and voxel size")
    A("")
    A("`stamp(d, grid = sparse(voxel = h), interp = N)` of the gauss density, rendered at Δs = "
      "0.05 (where the march error of this smooth density is ~1e-7) against the closed form: the "
      "error is the interpolation error. Lagrange order N uses 2N taps per axis and reproduces "
      "polynomials of degree 2N − 1 (docs/grids.md), so its error is **O(h^{2N})**; (2N)³ taps "
      "per density sample make the render cost grow like N³.")
    A("")
    A(_table(["N", "voxel", "grid MB", "RMSE", "max", "render time", "stamp + compile (s)"],
             [[str(r["interp"]), _g(r["voxel"]), _g(r["grid_mb"], 2), _g(r["rmse"]), _g(r["max_err"]),
               _t(r), _g(r["build_s"], 2)] for r in sel(study="interp")]))
    A("")
    io = [o for o in study.orders if o["scene"] == "gauss (stamped)"]
    A("Orders in the voxel size (RMSE > floor): " + "; ".join(
        f"N = {o['transmittance'].split('=')[1].split()[0]}: {o['measured'] or 'n/a (one point above the float32 floor)'} "
        f"(theory {o['predicted']})" for o in io) + ".")
    A("")
    A("![interp](images/accuracy/interp.png)")
    A("")
    a2 = one(study="interp", interp=2, voxel=0.1)
    a1 = one(study="interp", interp=1, voxel=0.025)
    A("In render time a finer trilinear grid competes with a higher order (each order costs "
      "(2N)³ taps); the higher orders buy **memory**"
      + (f": N = 2 at voxel 0.1 (RMSE {_g(a2['rmse'])}, {_g(a2['grid_mb'], 2)} MB, {_t(a2)}) "
         f"against N = 1 at 0.025 (RMSE {_g(a1['rmse'])}, {_g(a1['grid_mb'], 2)} MB, {_t(a1)})"
         if a2 and a1 else "") +
      ". N ≥ 3 reaches the float32 floor of the grid data (~1.5e-7) by voxel 0.05 on this density.")
    A("")

    # ---- 5. fd
    A("## 5. Finite-difference order of grad(stamped) against the symbolic gradient")
    A("")
    A("`grad(stamp(d, interp = M, fd_order = N))` at random points in [−0.6, 0.6]³ against "
      "`prog.field(\"d\").grad` (exact), LLVM backend; time = evaluating the gradient at the "
      "points (median of 3). The FD stencil (eq. 4.28) is exact to degree 2N, so its truncation "
      "is O(h^{2N}); but it differences the order-M interpolant, whose error at a fixed "
      "fractional cell position is a smooth O(h^{2M}) function, so the gradient error is "
      "**O(h^{min(2N, 2M)})**: with trilinear data (M = 1, the default) no fd_order above 1–2 can "
      "help.")
    A("")
    fd = sel(study="fd")
    A(_table(["interp M", "voxel", "fd_order N", "RMSE", "max", "rel. L2", "time"],
             [[str(r["interp"]), _g(r["voxel"]), str(r["fd_order"]), _g(r["rmse"]), _g(r["max_err"]),
               _g(r["rel_l2"]), _t(r)] for r in fd]))
    A("")
    fo = [o for o in study.orders if o["scene"] == "gauss grad (stamped)"]
    if fo:
        A("Orders in the voxel size (from the two voxels; theory min(2N, 2M)):")
        A("")
        A(_table(["case", "measured", "theory", "ok", "note"],
                 [[o["transmittance"], _g(o["measured"]), _g(o["predicted"]),
                   {1: "yes", 0: "**no**"}.get(o["ok"], "—"), o["why"]] for o in fo]))
        A("")
    A("![fd](images/accuracy/fd.png)")
    A("")

    # ---- 6. dsm
    A("## 6. Deep shadow maps against secondary-march shadows")
    A("")
    A("The cloud with `shadow = dsm(voxel = h)` against the same render with `shadow = march` "
      "(the DSM's own error; against the converged reference in the CSV). A DSM vertex holds "
      "exactly the secondary march from that vertex, so the error is that of trilinear "
      "interpolation of the integrated density, O(h²) where it is smooth. Its cost is "
      "(extent/h + 1)³ shadow marches, **independent of the image size**; march shadows cost "
      "one shadow march per primary sample.")
    A("")
    dm = [r for r in sel(study="dsm") if r["reference"] in ("march shadows, same step",)]
    mr = one(study="dsm", knob="shadow", reference="converged")
    A(_table(["shadow", "RMSE vs march", "max", "time (incl. build)"],
             ([["march", "0", "0", _t(mr)]] if mr else []) +
             [[f"dsm({_g(r['voxel'])})", _g(r["rmse"]), _g(r["max_err"]), _t(r)] for r in dm]))
    A("")
    A("![dsm](images/accuracy/dsm.png)")
    A("")
    slopes = [f"{math.log(a['rmse'] / b['rmse']) / math.log(a['voxel'] / b['voxel']):.2f} "
              f"({_g(a['voxel'])}→{_g(b['voxel'])})" for a, b in zip(dm, dm[1:])]
    A(f"At {W}×{W} the march shadows are both faster and more accurate than any DSM that is "
      "accurate to the step error: a DSM pays when pixels × samples per ray ≫ vertices, i.e. "
      "for large images and for several renders of one lighting (the DSM stores ∫ρ without κ). "
      "Local orders in h: " + ", ".join(slopes) + " — below 2 at coarse h, where the DSM does "
      "not resolve the noise's shadow edges, approaching 2 as h falls.")
    A("")

    # ---- 7. precision
    A("## 7. float32 against float64")
    A("")
    pr = sel(study="precision", scene="quad_box")
    A(_table(["Δs", "float32 RMSE", "time", "float64 RMSE", "time"],
             [[_g(h), _g(a["rmse"]), _t(a), _g(b["rmse"]), _t(b)]
              for h in sorted({r["step"] for r in pr}, reverse=True)
              for a in [one(study="precision", scene="quad_box", value="float32", step=h)]
              for b in [one(study="precision", scene="quad_box", value="float64", step=h)] if a and b]))
    A("")
    c32 = one(study="precision", scene="cloud", value="float32")
    c64 = one(study="precision", scene="cloud", value="float64")
    if c32 and c64:
        A(f"On the cloud at its default step, float32 differs from float64 by {_g(c32['rmse'])} RMSE "
          f"(max {_g(c32['max_err'])}), against a step error of "
          f"{_g((one(study='step', scene='cloud', transmittance='constant', step=0.02) or {'rmse': ''})['rmse'])} "
          f"(constant rule, Δs = 0.02, vs converged); "
          f"times {_t(c32)} (float32) and {_t(c64)} (float64).")
    A("")
    A("float32 accumulates rounding of ~1e-7 per step in T, so its floor (a few 1e-7 RMSE here) "
      "rises slowly as Δs falls; float64 keeps order 2 below it. Every setting that a render "
      "can afford in time sits far above the float32 floor, so float32 is right for all presets.")
    A("")
    A("![precision](images/accuracy/precision.png)")
    A("")

    # ---- 8. backends
    A("## 8. Backends at equal settings")
    A("")
    A(f"Same script, same settings; the images must agree (asserted: max \\|difference\\| ≤ "
      f"{study.BACKEND_TOL:g}, else the benchmark fails), so only the time differs.")
    A("")
    A(_table(["scene", "backend", "max \\|img − C\\|", "time"],
             [[r["scene"], r["backend"], _g(r["max_err"]), _t(r)] for r in sel(study="backend")]))
    A("")
    if notes.get("backend_skipped"):
        A("Skipped: " + "; ".join(notes["backend_skipped"]))
        A("")
    A("![backends](images/accuracy/backends.png)")
    A("")
    A("OpenCL runs on PoCL's CPU device here; `llvm` JIT-compiles the fields and runs the C "
      "marcher (scene_llvm.py).")
    A("")

    # ---- 9. presets
    t1 = one(study="threshold", scene="cloud", threshold=0.01, reference="converged")
    t4 = one(study="threshold", scene="cloud", threshold=1e-4, reference="converged")
    thr_save = (1 - t1["t_median"] / t4["t_median"]) if t1 and t4 else None
    A("## 9. Quality presets: `--quality draft|preview|final`")
    A("")
    A("`vdsl/scene/quality.py`. A preset rewrites the loaded program's render settings (the script "
      "text is not touched); step and DSM voxel are **relative to the script's own values** — "
      "the author's step encodes the scene's feature size, which a preset cannot know — the rest "
      "is absolute.")
    A("")
    A(_table(["preset", "step", "transmittance", "jitter", "threshold", "dsm voxel", "precision", "purpose"],
             [[p.name, f"× {p.step_scale:g}", p.transmittance, "on" if p.jitter else "off",
               _g(p.threshold), f"× {p.dsm_voxel_scale:g}", p.precision or "script's", p.doc]
              for p in PRESETS.values()]))
    A("")
    A("Why these values (from the fronts above):")
    A("")
    A("* **step**: the one knob with a real trade — error ∝ Δs² (Δs on jumps), time ∝ Δs⁻¹ "
      "(Δs⁻² with march shadows). ×4 / ×2 / ×1 of the script's step.")
    A("* **transmittance**: `linear` is dominated on every front; `sampled(4)` without jitter "
      "is on every front from the middle down (its extra samples are density-only, while a "
      "step also pays colour and lighting), so preview and final use it — preview's "
      "`sampled(4)` at 2Δs has about the error of `constant` at Δs; `constant` is the cheapest "
      "point at coarse steps, so draft uses it.")
    A("* **jitter**: off in all three. It does not lower one frame's RMSE with `constant` "
      "(section 2) and raises it with `sampled(n)` (stratified MC noise, order 3/2 instead of "
      "2, table of section 1). Where banding on hard edges shows (animation), set "
      "`jitter = true` with `transmittance = constant` in the script: same RMSE, no bias.")
    A("* **threshold**: its own error (max ≤ threshold, RMSE ≈ threshold/2..10) stays below the "
      "step error of each preset" + (f"; 1e-2 saves {thr_save:.0%} of the cloud's time against 1e-4" if thr_save else "") + ".")
    A("* **dsm voxel**: at the script's voxel the DSM error already dominates the cloud's error "
      "(section 6), and a DSM's cost does not grow with the image size: final halves it "
      "(error ÷ 3–4, build × 8), preview keeps it, draft doubles it.")
    A("* **precision**: float32 throughout (section 7).")
    A("")
    A("Measured (error against the scene's reference; `script` = the script as written, the "
      "cloud with `shadow = dsm(voxel = " + ("0.1" if study.quick else "0.05") + ")`):")
    A("")
    ps = sel(study="preset")
    A(_table(["scene", "quality", "step", "transmittance", "jitter", "threshold", "RMSE", "max", "rel. L2", "time"],
             [[r["scene"], r["value"], _g(r["step"]), r["transmittance"], "on" if r["jitter"] else "off",
               _g(r["threshold"]), _g(r["rmse"]), _g(r["max_err"]), _g(r["rel_l2"]), _t(r)] for r in ps]))
    A("")
    A("![presets](images/accuracy/presets.png)")
    A("")
    A("Use: `vdslc render scene.vol -o out.exr --quality preview`, or "
      "`vdsl.render(prog, quality=\"preview\")`; in Python also "
      "`vdsl.scene.quality.apply_quality(prog, \"preview\")` → a new Program.")
    A("")
    A("## Reproducing")
    A("")
    A("`vdslc bench accuracy -o out/accuracy` (full, ~" + f"{notes['total_seconds'] / 60:.0f}" +
      " min on 2 cores; rewrites this page and its figures) or `--quick` (tiny images, < 1 min, "
      "writes only the output folder; `tests/accuracy/` runs it and checks the CSV columns and "
      "the orders against theory).")
    A("")
    return "\n".join(L)


def main(quick: bool = False, out_dir: str | os.PathLike = "out/bench", docs: bool | None = None):
    """Run the study; write DIR/accuracy.csv, DIR/orders.csv, DIR/*.png and (full mode, or
    docs=True) docs/accuracy.md with docs/images/accuracy/*.png.  Returns the Study."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    docs = (not quick) if docs is None else docs
    study = Study(quick, out)
    study.run()
    write_csv(out / "accuracy.csv", study.rows, COLUMNS)
    write_csv(out / "orders.csv", study.orders, ORDER_COLUMNS)
    import json
    (out / "study.json").write_text(json.dumps(
        dict(quick=quick, W=study.W, Wa=study.Wa, rows=study.rows, orders=study.orders,
             notes=study.notes), default=float))
    try:
        made = plots(study, out)
    except ImportError:                     # matplotlib is the optional `plots` extra
        made = []
        print("accuracy: matplotlib not installed (pip install .[plots]): no plots", file=sys.stderr)
    if docs:
        img_dir = ROOT / "docs" / "images" / "accuracy"
        img_dir.mkdir(parents=True, exist_ok=True)
        for p in made:
            (img_dir / p.name).write_bytes(p.read_bytes())
        (ROOT / "docs" / "accuracy.md").write_text(render_doc(study))
    print(f"accuracy: {len(study.rows)} rows, {len(study.orders)} orders, "
          f"{study.notes['total_seconds']:.0f} s -> {out}")
    if quick and study.notes["total_seconds"] > QUICK_BUDGET_S:
        # the budget is a measurement reported here, not a test: timings depend on the machine
        print(f"accuracy: the quick study took {study.notes['total_seconds']:.0f} s, over its "
              f"{QUICK_BUDGET_S} s budget (warm build cache, 2 cores)", file=sys.stderr)
    for o in study.orders:
        print(f"  order {o['scene']:<16} {o['transmittance']:<28} jitter={o['jitter']} "
              f"measured {o['measured']!s:<7} theory {o['predicted']!s:<6} ok={o['ok']}")
    return study


def doc_from(out_dir) -> str:
    """docs/accuracy.md text from a finished run's DIR/study.json (no re-measuring)."""
    import json
    d = json.loads((Path(out_dir) / "study.json").read_text())
    st = Study.__new__(Study)
    st.quick, st.W, st.Wa = d["quick"], d["W"], d["Wa"]
    st.rows, st.orders, st.notes = d["rows"], d["orders"], d["notes"]
    return render_doc(st)


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("-o", "--out", default="out/bench")
    ap.add_argument("--no-docs", action="store_true", help="do not rewrite docs/accuracy.md")
    a = ap.parse_args()
    main(quick=a.quick, out_dir=a.out, docs=False if a.no_docs else None)
