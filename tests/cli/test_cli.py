"""vdslc's contract (CONTRACT.md §2): commands, exit statuses, diagnostics."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vdsl
from vdsl.cli import main

ROOT = Path(__file__).resolve().parents[2]
SPHERE = str(ROOT / "examples" / "sphere.vol")


def run(*args):
    return subprocess.run([sys.executable, "-m", "vdsl.cli", *args], capture_output=True, text=True)


def test_check_prints_each_declaration_and_kind():
    out = run("check", SPHERE)
    assert out.returncode == 0
    assert out.stdout.split("\n")[0].split() == ["ball", "sdf"]


def test_syntax_error_exit_1_with_position_line_and_caret(tmp_path):
    bad = tmp_path / "bad.vol"
    bad.write_text("sdf ball = sphere(radius = 1.0)\nscalar s = ball * * 2\n")
    out = run("check", str(bad))
    assert out.returncode == 1
    lines = out.stderr.splitlines()
    assert lines[0].startswith(f"{bad}:2:19: error:")
    assert lines[1] == "scalar s = ball * * 2"
    assert lines[2] == " " * 18 + "^"
    assert "Traceback" not in out.stderr


def test_usage_errors_exit_2():
    assert run("frobnicate").returncode == 2
    assert run("eval", SPHERE, "--field", "ball", "--at", "1,2").returncode == 2


def test_unknown_field_is_a_script_error_with_suggestion():
    out = run("eval", SPHERE, "--field", "bal", "--at", "0,0,0")
    assert out.returncode == 1 and "did you mean 'ball'" in out.stderr


def test_eval_value_and_gradient():
    v = run("eval", SPHERE, "--field", "ball", "--at", "0.3,0.4,0")
    assert v.returncode == 0 and float(v.stdout) == pytest.approx(0.5)
    g = run("eval", SPHERE, "--field", "ball", "--at", "0.3,0.4,0", "--grad")
    assert [float(t) for t in g.stdout.split()] == pytest.approx([-0.6, -0.8, 0.0])


def test_define_overrides_a_param_and_bad_overrides_are_errors():
    pyro = str(ROOT / "examples" / "pyro.vol")
    a = run("eval", pyro, "--field", "pyro", "--at", "0.9,0.3,0.2")
    b = run("eval", pyro, "--field", "pyro", "--at", "0.9,0.3,0.2", "-D", "gamma=1.5")
    assert a.returncode == b.returncode == 0 and a.stdout != b.stdout
    want = vdsl.load(pyro, gamma=1.5).field("pyro", backend="numpy")(np.array([[0.9, 0.3, 0.2]]))[0]
    assert float(b.stdout) == pytest.approx(want, rel=1e-8)  # 9 digits printed
    bad = run("check", pyro, "-D", "gama=1")
    assert bad.returncode == 1 and "<command line>" in bad.stderr and "gamma" in bad.stderr


@pytest.mark.parametrize("target", ["c", "opencl", "llvm"])
def test_emit_each_target(target, tmp_path):
    out = tmp_path / f"f.{target}"
    r = run("emit", SPHERE, "--target", target, "--field", "ball", "-o", str(out))
    assert r.returncode == 0
    text = out.read_text()
    assert "vdsl_ball" in text
    if target == "c":
        assert (tmp_path / "f.h").read_text().count("void vdsl_ball_grad(") == 1


@pytest.mark.parametrize("target", ["c", "opencl", "llvm"])
def test_emit_without_field_gives_the_scene_kernels(target, tmp_path):
    out = tmp_path / f"scene.{target}"
    assert run("emit", SPHERE, "--target", target, "-o", str(out)).returncode == 0
    text = out.read_text()
    assert ("vdsl_vol0_density" in text) and ("vdsl_ball_grad" not in text)
    if target == "c":   # the prelude and the marcher make one translation unit
        obj = tmp_path / "scene.o"
        cc = subprocess.run(["cc", "-std=c99", "-c", "-x", "c", str(out), "-I", str(ROOT / "runtime_c"),
                             "-o", str(obj)], capture_output=True, text=True)
        assert cc.returncode == 0, cc.stderr[-2000:]


def test_emit_stats_counts_nodes():
    r = run("emit", SPHERE, "--stats")
    assert r.returncode == 0
    row = [line for line in r.stderr.splitlines() if line.startswith("ball")][0].split()
    assert row[1] == "sdf" and int(row[2]) >= int(row[3]) > 0


def test_missing_file_is_a_clean_error():
    r = run("check", "/nonexistent/scene.vol")
    assert r.returncode == 1 and "cannot read" in r.stderr and "Traceback" not in r.stderr


def test_mutated_examples_never_escape_as_tracebacks(tmp_path, capsys):
    rng = np.random.default_rng(7)
    texts = [p.read_text() for p in sorted((ROOT / "examples").glob("*.vol"))]
    for i in range(60):
        t = list(texts[i % len(texts)])
        for _ in range(rng.integers(1, 6)):
            pos = int(rng.integers(0, len(t)))
            op = rng.integers(0, 3)
            if op == 0 and t:
                del t[pos]
            elif op == 1:
                t.insert(pos, rng.choice(list("(),=;{}#.*^@-+0123456789 xyzdeg\n")))
            else:
                t[pos:pos] = t[max(0, pos - 5):pos]
        f = tmp_path / f"m{i}.vol"
        f.write_text("".join(t))
        code = main(["check", str(f)])
        err = capsys.readouterr().err
        assert code in (0, 1), err
        assert "internal error" not in err and "Traceback" not in err


def test_render_stats_lists_every_phase(tmp_path):
    r = run("render", str(ROOT / "examples" / "stamped.vol"), "-o", str(tmp_path / "s.exr"),
            "--width", "16", "--height", "12", "--stats")
    assert r.returncode == 0, r.stderr
    phases = [line.split()[0] for line in r.stderr.splitlines() if line.strip()]
    assert phases == ["backend", "compile", "stamp", "dsm", "march", "write", "total"]
