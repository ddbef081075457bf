"""The accuracy/time study (benchmarks/accuracy.py) in quick mode, and the quality presets.

One quick run (tiny images) is shared by the module: its CSVs must have the documented columns,
and every convergence order for which theory gives a value must lie within the tolerance stated
in the orders table (docs/accuracy.md). How long the run takes is the benchmark's to report
(benchmarks/accuracy.py, QUICK_BUDGET_S), never an assertion here."""
from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import vdsl  # noqa: E402
from vdsl.scene.quality import PRESETS, QUALITIES, apply_quality, preset  # noqa: E402

# one worker runs the module, so the quick study (the module fixture) runs once under xdist
pytestmark = pytest.mark.xdist_group("accuracy")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    from benchmarks import accuracy
    out = tmp_path_factory.mktemp("accuracy")
    return accuracy.main(quick=True, out_dir=out), out


def _csv(path):
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        return r.fieldnames, list(r)


def test_quick_study_writes_expected_csv(quick):
    from benchmarks.accuracy import COLUMNS, ORDER_COLUMNS
    study, out = quick
    cols, rows = _csv(out / "accuracy.csv")
    assert cols[:len(COLUMNS)] == COLUMNS
    studies = {r["study"] for r in rows}
    assert studies >= {"step", "samples", "jitter", "threshold", "interp", "fd", "dsm",
                       "precision", "backend", "preset"}
    for r in rows:
        assert int(r["repeats"]) >= 3
        assert float(r["t_min"]) <= float(r["t_median"]) <= float(r["t_max"])
        if r["rmse"] != "":
            assert math.isfinite(float(r["rmse"])) and float(r["rmse"]) <= float(r["max_err"])
    ocols, orders = _csv(out / "orders.csv")
    assert ocols[:len(ORDER_COLUMNS)] == ORDER_COLUMNS
    assert len(orders) >= 10
    for name in ("step_error_time.png", "step_orders.png", "jitter.png", "threshold.png",
                 "interp.png", "fd.png", "dsm.png", "precision.png", "backends.png", "presets.png"):
        assert (out / name).stat().st_size > 1000, name


def test_orders_match_theory(quick):
    study, _ = quick
    checked = 0
    for o in study.orders:
        if o["ok"] == "":
            continue                      # theory gives no order there (reported only)
        checked += 1
        assert o["ok"] == 1, (f"{o['scene']} {o['transmittance']} jitter={o['jitter']}: measured "
                              f"{o['measured']}, theory {o['predicted']} ± {o['tolerance']}")
    assert checked >= 12
    # the specific claims of docs/accuracy.md
    got = {(o["scene"], o["transmittance"], o["jitter"]): o for o in study.orders}
    for rule in ("constant", "linear", "sampled(4)"):
        assert got[("linear_box", rule, 0)]["measured"] == "exact"
        assert abs(got[("quad_box", rule, 0)]["measured"] - 2) <= 0.25
        assert abs(got[("uniform_sphere", rule, 0)]["measured"] - 1) <= 0.25
    assert abs(got[("quad_box", "sampled(4)", 1)]["measured"] - 1.5) <= 0.3


def test_error_constants_and_bounds(quick):
    """Trapezoid error = 2x midpoint on quad_box; sampled(4) = midpoint / 16; the threshold's
    own error never exceeds the threshold; backends agree."""
    from benchmarks.accuracy import THRESHOLD_SLACK
    study, _ = quick
    rows = study.rows
    step = {(r["transmittance"], r["jitter"], r["step"]): r["rmse"] for r in rows
            if r["study"] == "step" and r["scene"] == "quad_box"}
    for h in (0.2, 0.1, 0.05):
        c = step[("constant", 0, h)]
        assert 1.8 < step[("linear", 0, h)] / c < 2.2
        assert 1 / 20 < step[("sampled(4)", 0, h)] / c < 1 / 13
    for r in rows:
        if r["study"] == "threshold" and r["reference"].startswith("same step"):
            assert r["max_err"] <= 1.001 * r["threshold"] + THRESHOLD_SLACK
        if r["study"] == "backend":
            assert r["max_err"] <= study.BACKEND_TOL


SCENE = """
scalar d = 2 * max(1 - dot(x, x), 0)
volume v { density = d; emission = rgb(1, 0.5, 0.25); bounds = aabb((-1.2,-1.2,-1.2),(1.2,1.2,1.2)) }
light l { position = (3, 3, 3); shadow = dsm(voxel = 0.1) }
camera c { eye = (0, 0, 4); look_at = (0, 0, 0); aspect = 1 }
render { width = 16; height = 16; step = 0.05; kappa = 1; transmittance = linear }
"""


def test_apply_quality_rewrites_settings_not_the_program():
    prog = vdsl.loads(SCENE)
    assert apply_quality(prog, None) is prog
    for q in QUALITIES:
        p = PRESETS[q]
        new = apply_quality(prog, q)
        r = new.checked.render
        assert r.step == pytest.approx(0.05 * p.step_scale)
        assert r.threshold == p.threshold and r.jitter == p.jitter
        assert r.transmittance.kind == p.transmittance.split("(")[0]
        assert new.checked.lights[0].shadow.voxel == pytest.approx(0.1 * p.dsm_voxel_scale)
        assert new.key != prog.key and new.source == prog.source
    # the original is untouched
    assert prog.checked.render.step == 0.05 and prog.checked.render.transmittance.kind == "linear"
    assert prog.checked.lights[0].shadow.voxel == 0.1
    with pytest.raises(ValueError, match="draft, preview, final"):
        preset("best")


def test_presets_render_and_order_by_time_and_error():
    from vdsl.rendering import frame as R
    prog = vdsl.loads(SCENE)
    imgs = {}
    for q in QUALITIES:
        new = apply_quality(prog, q)
        cam, vols, lights, settings = R.scene_objects(new)
        scene, eff = R.compile_scene(new, "c", "float32")
        assert eff.transmittance == PRESETS[q].transmittance.split("(")[0]
        assert eff.jitter == PRESETS[q].jitter
        assert settings.step == pytest.approx(new.checked.render.step)
        assert lights[0].shadow.voxel == pytest.approx(0.1 * PRESETS[q].dsm_voxel_scale)
        imgs[q] = scene.render(cam, vols, lights, settings, report=False).rgba
    # quad_sphere closed form: tau = 8 h^3 / 3 (kappa 1)
    from benchmarks.accuracy import pixel_rays
    eye, d = pixel_rays((0, 0, 4), (0, 0, 0), (0, 1, 0), math.radians(40), 16, 16)
    ed = d @ eye
    h = np.sqrt(np.maximum(1 - (eye @ eye - ed ** 2), 0))
    a = 1 - np.exp(-8 * h ** 3 / 3)
    err = {q: float(np.sqrt(np.mean((imgs[q][..., 3] - a) ** 2))) for q in QUALITIES}
    assert err["final"] < err["preview"] < err["draft"], err


def test_quality_presets_reach_vdsl_render_and_vdslc_render(tmp_path):
    """The wiring: --quality changes the render the documented way (draft: 4x the step)."""
    from pathlib import Path

    import vdsl
    from vdsl.cli import main
    from vdsl.formats.image import read_exr
    sphere = Path(__file__).resolve().parents[2] / "examples" / "sphere.vol"
    prog = vdsl.load(sphere)
    base = vdsl.render(prog, width=16, height=16)
    draft = vdsl.render(prog, width=16, height=16, quality="draft")
    assert float(draft.metadata["vdsl.step"]) == 4 * float(base.metadata["vdsl.step"])
    assert draft.metadata["vdsl.quality"] == "draft"
    out = tmp_path / "d.exr"
    assert main(["render", str(sphere), "-o", str(out), "--width", "16", "--height", "16",
                 "--quality", "draft"]) == 0
    assert read_exr(out).metadata["vdsl.quality"] == "draft"
