"""Effects: from a base scene, adding or removing ONE effect changes exactly the expected lines
of the emitted kernel (the scene prelude, vdsl.scene.prelude.prelude), compared with difflib;
and `vdslc emit FILE --explain` names each effect with the file:line that asked for it."""
import difflib
import re
from collections import Counter

import pytest

import vdsl
from vdsl.cli import main
from vdsl.scene.prelude import prelude

DENSITY = "ramp(ball, 0, 0.1)"
VARYING = "rgb(0.9, 0.8, 0.7) * ramp(ball, 0, 0.5)"


def scene(*, color=VARYING, emission=None, lights=("march",), phase=None, transmittance=None,
          jitter=None, volumes=1):
    vol_lines = []
    for i in range(volumes):
        s = [f"density = {DENSITY}", f"color = {color}"]
        if emission is not None:
            s.append(f"emission = {emission}")
        if i:
            s = [f"density = translate({DENSITY}, (2.5, 0, 0))", f"color = {color}"]
        vol_lines.append(f"volume v{i} {{ " + "; ".join(s) + " }")
    light_lines = [f"light l{i} {{ position = (3, 4, {5 + i}); color = rgb(1, 1, 1) * 8; shadow = {sh} }}"
                   for i, sh in enumerate(lights)]
    r = []
    if phase is not None:
        r.append(f"phase = {phase}")
    if transmittance is not None:
        r.append(f"transmittance = {transmittance}")
    if jitter is not None:
        r.append(f"jitter = {jitter}")
    render = "render { width = 32; height = 32; step = 0.02; kappa = 4" + "".join("; " + x for x in r) + " }"
    return "\n".join(["sdf ball = sphere(radius = 1)", *vol_lines, *light_lines,
                      "camera c { eye = (0, 0, 4) }", render]) + "\n"


def kernel(text: str) -> list[str]:
    return prelude(vdsl.loads(text, name="scene.vol"), "c")[0].splitlines()


def changes(a: list[str], b: list[str]) -> tuple[Counter, Counter]:
    """(removed, added) non-blank lines of the line diff a -> b, as multisets."""
    sm = difflib.SequenceMatcher(None, a, b, autojunk=False)
    rem, add = Counter(), Counter()
    for op, i1, i2, j1, j2 in sm.get_opcodes():
        if op in ("delete", "replace"):
            rem.update(l for l in a[i1:i2] if l.strip())
        if op in ("insert", "replace"):
            add.update(l for l in b[j1:j2] if l.strip())
    return rem, add


def functions(lines: list[str]) -> dict[str, list[str]]:
    """Each top-level C function of the prelude by name: its lines, the preceding comment too."""
    out, cur, comment = {}, None, None
    for l in lines:
        if cur is None:
            m = re.match(r"VDSL_(?:FIELD_)?INLINE .*?\b(vdsl_\w+)\(", l)
            if m:
                cur = m.group(1)
                out[cur] = ([comment] if comment else []) + [l]
                if l.rstrip().endswith("}"):
                    cur = None
                continue
            comment = l if l.startswith("/* vdsl_vol") else None
        else:
            out[cur].append(l)
            if l == "}":
                cur = None
    return out


def define(lines, name):
    hits = [l for l in lines if l.startswith(f"#define {name} ") or l.startswith(f"#define {name}(")]
    assert len(hits) <= 1
    return hits[0] if hits else None


def density_code(lines):
    f = functions(lines)
    return {k: v for k, v in f.items() if "density" in k}


def test_functions_parser_sees_the_scene_functions():
    f = functions(kernel(scene(emission="rgb(1, 0.5, 0.25)")))
    assert {"vdsl_vol0_density_eval", "vdsl_vol0_color_eval", "vdsl_vol0_emission_eval",
            "vdsl_scene_density", "vdsl_scene_color", "vdsl_scene_emission"} <= set(f)
    assert all(v[-1].rstrip().endswith("}") for v in f.values())


def test_adding_emission_adds_its_switch_and_functions_only():
    a = kernel(scene())
    b = kernel(scene(emission="rgb(1, 0.5, 0.25)"))
    rem, add = changes(a, b)
    fb = functions(b)
    assert rem == Counter({"#define VDSL_HAS_EMISSION 0": 1})
    want = Counter(["#define VDSL_HAS_EMISSION 1", *fb["vdsl_vol0_emission_eval"], *fb["vdsl_scene_emission"]])
    assert add == want
    assert density_code(a) == density_code(b)
    assert "vdsl_scene_emission" not in "\n".join(a)


def test_adding_a_light_adds_scattering_and_the_colour_function_only():
    a = kernel(scene(lights=(), emission="rgb(1, 0.5, 0.25)"))
    b = kernel(scene(lights=("march",), emission="rgb(1, 0.5, 0.25)"))
    rem, add = changes(a, b)
    fb = functions(b)
    assert rem == Counter({"#define VDSL_NUM_LIGHTS 0": 1, "#define VDSL_HAS_SCATTER 0": 1})
    want = Counter(["#define VDSL_NUM_LIGHTS 1", "#define VDSL_HAS_SCATTER 1",
                    "#define VDSL_LIGHT_SHADOW(i) (1)",
                    *fb["vdsl_vol0_color_eval"], *fb["vdsl_scene_color"]])
    assert add == want
    assert "vdsl_scene_color" not in "\n".join(a) and define(a, "VDSL_LIGHT_SHADOW") is None
    assert density_code(a) == density_code(b)


def test_a_second_light_changes_only_the_light_count_and_shadow_macro():
    a = kernel(scene(lights=("march",)))
    b = kernel(scene(lights=("march", "dsm(voxel = 0.1)")))
    rem, add = changes(a, b)
    assert rem == Counter({"#define VDSL_NUM_LIGHTS 1": 1, "#define VDSL_LIGHT_SHADOW(i) (1)": 1})
    assert add == Counter({"#define VDSL_NUM_LIGHTS 2": 1,
                           "#define VDSL_LIGHT_SHADOW(i) (((i) == 0 ? 1 : 2))": 1})


def test_march_to_dsm_changes_only_the_shadow_macro():
    a = kernel(scene(lights=("march",)))
    b = kernel(scene(lights=("dsm(voxel = 0.1)",)))
    rem, add = changes(a, b)
    assert rem == Counter({"#define VDSL_LIGHT_SHADOW(i) (1)": 1})
    assert add == Counter({"#define VDSL_LIGHT_SHADOW(i) (2)": 1})
    c = kernel(scene(lights=("none",)))
    assert changes(a, c) == (Counter({"#define VDSL_LIGHT_SHADOW(i) (1)": 1}),
                             Counter({"#define VDSL_LIGHT_SHADOW(i) (0)": 1}))


def _body(fn_lines):
    """The statements of a generated *_eval function (no comment, signature, (void)s, brace)."""
    return [l.strip() for l in fn_lines[1:] if l.strip() and not l.startswith("/*")
            and not l.strip().startswith("(void)") and l.strip() != "}"
            and not l.startswith(("VDSL_INLINE", "VDSL_FIELD_INLINE"))]


def test_a_constant_colour_is_only_constant_stores():
    k = kernel(scene(color="rgb(0.9, 0.8, 0.7) * 0.5"))
    body = _body(functions(k)["vdsl_vol0_color_eval"])
    assert body == ["out[0] = 0.45f;", "out[1] = 0.4f;", "out[2] = 0.35f;"], body
    varying = _body(functions(kernel(scene()))["vdsl_vol0_color_eval"])
    assert any(l.startswith("const vdsl_real") for l in varying)
    # varying -> constant colour touches the colour function only
    rem, add = changes(kernel(scene()), k)
    fa = functions(kernel(scene()))
    assert set(rem) <= set(fa["vdsl_vol0_color_eval"])
    assert set(add) <= set(functions(k)["vdsl_vol0_color_eval"])


def test_phase_changes_only_the_phase_switch():
    a = kernel(scene())
    for phase, code in (("hg(0.3)", 1), ("ff(4, 1.1)", 2), ("isotropic", 0)):
        rem, add = changes(a, kernel(scene(phase=phase)))
        if code == 0:
            assert not rem and not add
        else:
            assert rem == Counter({"#define VDSL_PHASE 0": 1})
            assert add == Counter({f"#define VDSL_PHASE {code}": 1})


def test_phase_is_unused_without_lights():
    a = kernel(scene(lights=(), emission="rgb(1, 1, 1)"))
    b = kernel(scene(lights=(), emission="rgb(1, 1, 1)", phase="hg(0.3)"))
    assert a == b


def test_jitter_changes_only_the_jitter_switch():
    rem, add = changes(kernel(scene()), kernel(scene(jitter="true")))
    assert rem == Counter({"#define VDSL_JITTER 0": 1})
    assert add == Counter({"#define VDSL_JITTER 1": 1})


@pytest.mark.parametrize("mode,code,samples", [("linear", 1, 4), ("sampled(8)", 2, 8), ("sampled", 2, 4)])
def test_transmittance_changes_only_its_switches(mode, code, samples):
    rem, add = changes(kernel(scene()), kernel(scene(transmittance=mode)))
    want_rem, want_add = Counter({"#define VDSL_TRANSMITTANCE 0": 1}), Counter({f"#define VDSL_TRANSMITTANCE {code}": 1})
    if samples != 4:
        want_rem["#define VDSL_TRANSMITTANCE_SAMPLES 4"] = 1
        want_add[f"#define VDSL_TRANSMITTANCE_SAMPLES {samples}"] = 1
    assert (rem, add) == (want_rem, want_add)


def test_a_second_volume_adds_its_functions_and_dispatch():
    a = kernel(scene())
    b = kernel(scene(volumes=2))
    fb = functions(b)
    assert define(b, "VDSL_NUM_VOLUMES") == "#define VDSL_NUM_VOLUMES 2"
    assert {"vdsl_vol1_density_eval", "vdsl_vol1_color_eval"} <= set(fb)
    assert functions(a)["vdsl_vol0_density_eval"] == fb["vdsl_vol0_density_eval"]
    assert any("if (v == 1)" in l for l in fb["vdsl_scene_density"])


# ---- vdslc emit --explain ------------------------------------------------------------------

EXPLAINED = """\
sdf ball = sphere(radius = 1)
volume cloud {
  density = ramp(ball, 0, 0.1)
  color = rgb(0.9, 0.8, 0.7) * ramp(ball, 0, 0.5)
  emission = rgb(0.1, 0.1, 0.2)
}
light key {
  position = (3, 4, 5)
  shadow = dsm(voxel = 0.1)
}
light fill { position = (-3, 1, 5); shadow = march }
camera c { eye = (0, 0, 4) }
render {
  step = 0.02
  phase = hg(0.3)
  transmittance = sampled(6)
  jitter = true
}
"""
# effect name -> (value, line of the setting that asked for it)
WANT = {"volumes": ("1", 2), "emission": ("yes", 5), "lights": ("2", 7), "shadow[key]": ("dsm", 9),
        "shadow[fill]": ("march", 11), "phase": ("hg", 15), "transmittance": ("sampled", 16),
        "jitter": ("yes", 17), "color[cloud]": ("varying", 4), "density[cloud]": ("procedural", 3)}


def _explain(tmp_path, capsys, text=EXPLAINED):
    p = tmp_path / "explained.vol"
    p.write_text(text)
    assert main(["emit", str(p), "--explain"]) == 0
    out = capsys.readouterr()
    rows = {}
    for line in out.err.splitlines()[1:]:
        parts = line.split()
        m = re.search(r"\((.*?):(\d+)\)$", line)
        rows[parts[0]] = (parts[1], (m.group(1), int(m.group(2))) if m else None)
    return p, rows, out


def test_explain_lists_each_effect_with_file_and_line(tmp_path, capsys):
    p, rows, _ = _explain(tmp_path, capsys)
    for name, (value, line) in WANT.items():
        assert name in rows, (name, rows)
        got_value, where = rows[name]
        assert got_value == value, (name, got_value)
        assert where == (str(p), line), (name, where)


def test_explain_scattering_points_at_a_light(tmp_path, capsys):
    p, rows, _ = _explain(tmp_path, capsys)
    assert rows["scattering"] == ("yes", (str(p), 7))


def test_emit_without_field_emits_the_scene_kernel(tmp_path, capsys):
    _, _, out = _explain(tmp_path, capsys)
    assert "vdsl_scene_density" in out.out
