"""Generated code carries no user text unescaped (issue 15, item 7).

A script's path and names reach C, OpenCL C and LLVM IR; whatever they hold (`*/`, newlines,
`\\` at a line's end, trigraphs, NUL, non-ASCII), the compiled result must be the one a plain
path gives. The judges are the tools themselves: the C preprocessor (comments gone, trigraphs
and line splices applied, with -std=c99) must see the same tokens, the object must define the
same symbols (nm), PoCL must find the same kernels, llvmlite must parse the same functions.
The expected symbols come from the emission of the same script under a clean path.
"""
import os
import shutil
import subprocess
import tempfile
import urllib.parse
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from llvmlite import binding as llvm

import vdsl
from vdsl.api.program import import_vm
from vdsl.cli.main import main
from vdsl.codegen import text as T
from vdsl.codegen.emit import FieldIR
from vdsl.codegen.llvm import emit_module

ROOT = Path(__file__).resolve().parents[2]
CC = shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None or shutil.which("nm") is None, reason="needs cc and nm")

FIELDS = "scalar ball = sphere(radius = 1)\ncolor tint = rgb(1, 0.5, 0.2)\n"
SCENE = FIELDS + "volume v { density = mask(ball); color = tint; bounds = aabb((-1, -1, -1), (1, 1, 1)) }\n"
ISSUE_DIR = "w*/ int injected_by_path(void){return 42;} /*x"

# what ends or bends a comment, a string or a line, and what is not ASCII
NASTY = ["*/", "/*", "//", "\n", "\r", "\\", "\\\n", "??/", "??=", "?", '"', "'", "\0", "%", "%2A",
         "#", "\t", "\x1b", "\x7f", "é", "✓", "\u2028", "\U0001F600", "\udcff", "\ud800", " "]
user_text = st.lists(st.one_of(st.sampled_from(NASTY), st.text(max_size=4)), min_size=1,
                     max_size=8).map("".join)
SOME = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _run(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, **kw)


def tokens(src: str, *flags: str) -> bytes:
    """The preprocessed text: what a C compiler reads once comments are gone."""
    return _run([CC, "-std=c99", "-E", "-P", *flags, "-x", "c", "-"], input=src.encode()).stdout


def defined(src: str, *flags: str) -> set[tuple[str, str]]:
    """(nm type, name) of every symbol the compiled source defines, local ones included."""
    with tempfile.TemporaryDirectory() as d:
        c, o = Path(d) / "f.c", Path(d) / "f.o"
        c.write_bytes(src.encode())
        _run([CC, "-std=c99", *(flags or ("-Wall", "-Werror")), "-c", str(c), "-o", str(o)])
        out = _run(["nm", "--defined-only", str(o)], text=True).stdout
    return {tuple(line.split()[-2:]) for line in out.splitlines() if line.strip()}


def llvm_functions(ir_text: str) -> set[str]:
    mod = llvm.parse_assembly(ir_text)
    mod.verify()
    return {f.name for f in mod.functions if not f.is_declaration}


def kernel_names(src: str) -> set[str]:
    cl = pytest.importorskip("pyopencl")
    from vdsl.toolchain.opencl_device import get_context
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # PoCL's notes on vec_type_hint
        prg = cl.Program(get_context(), src).build()
    return set(prg.kernel_names.split(";"))


SCENE_C = ("-I", str(ROOT / "runtime_c"))   # march.c itself is not -Wall clean: no -Werror
SCENE_CL = ("-I", str(ROOT / "kernels"), "-I", str(ROOT / "runtime_c"))


@lru_cache(maxsize=None)
def clean():
    """The emissions of FIELDS and SCENE under a plain path, and what they compile to."""
    fields, scene = vdsl.loads(FIELDS, name="clean/f.vol"), vdsl.loads(SCENE, name="clean/s.vol")
    out = {t: fields.emit(t) for t in ("c", "opencl", "llvm", "h")}
    out["scene_c"], out["scene_cl"] = scene.emit("c"), scene.emit("opencl")
    return dict(
        src=out,
        tokens={"c": tokens(out["c"]), "opencl": tokens(out["opencl"]), "h": tokens(out["h"]),
                "scene_c": tokens(out["scene_c"], *SCENE_C),
                "scene_cl": tokens(out["scene_cl"], *SCENE_CL)},
        symbols=defined(out["c"]), scene_symbols=defined(out["scene_c"], *SCENE_C),
        kernels=kernel_names(out["opencl"]), functions=llvm_functions(out["llvm"]))


def _place(root: Path, text: str, script: str) -> str | None:
    """A script written under a directory named `text`, if the file system allows it (and the
    name stays inside root); None otherwise."""
    if "\0" in text or any(p in (".", "..") for p in text.split("/")):
        return None
    path = f"{root}/{text}/f.vol"
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        Path(path).write_text(script)
    except (OSError, ValueError, UnicodeError):
        return None
    return path


def _emit_cli(path: str, target: str, out: Path, *extra: str) -> str:
    assert main(["emit", path, "--target", target, "-o", str(out), *extra]) == 0
    return out.read_text()


def check_emissions(c: str, opencl: str, ir_text: str, header: str | None = None):
    ref = clean()
    for src in (c, opencl, ir_text):
        assert src.isascii()
    assert tokens(c) == ref["tokens"]["c"]
    assert defined(c) == ref["symbols"]
    assert tokens(opencl) == ref["tokens"]["opencl"]
    assert kernel_names(opencl) == ref["kernels"]
    assert llvm_functions(ir_text) == ref["functions"]
    if header is not None:
        assert tokens(header) == ref["tokens"]["h"]


def check_scene(c: str, opencl: str):
    ref = clean()
    assert c.isascii() and opencl.isascii()
    assert tokens(c, *SCENE_C) == ref["tokens"]["scene_c"]
    assert tokens(opencl, *SCENE_CL) == ref["tokens"]["scene_cl"]


@SOME
@given(user_text)
def test_any_path_stays_in_its_comment(text):
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        path = _place(root, text, FIELDS)
        if path is not None:    # the real command line, as the issue ran it
            out = root / "out"
            out.mkdir()
            c = _emit_cli(path, "c", out / "f.c")
            check_emissions(c, _emit_cli(path, "opencl", out / "f.cl"),
                            _emit_cli(path, "llvm", out / "f.ll"), (out / "f.h").read_text())
            banner = c.splitlines()[0]     # the path is still there, recoverable, as a comment
            assert banner.startswith("/* Generated by vdsl: ") and banner.endswith(". Do not edit. */")
            assert urllib.parse.unquote(banner[22:-17], errors="surrogatepass") == path
        prog = vdsl.loads(FIELDS, name=text)
        check_emissions(prog.emit("c"), prog.emit("opencl"), prog.emit("llvm"), prog.emit("h"))
        scene = vdsl.loads(SCENE, name=text)
        check_scene(scene.emit("c"), scene.emit("opencl"))
        assert llvm_functions(str(emit_module([prog.ir("ball")], name=text))) == {
            "vdsl_ball", "vdsl_ball_batch", "vdsl_ball_grid",
            "vdsl_ball_grad", "vdsl_ball_grad_batch", "vdsl_ball_grad_grid"}


def test_the_issues_path_defines_nothing_more(tmp_path):
    d = tmp_path / ISSUE_DIR
    d.mkdir(parents=True)
    (d / "f.vol").write_text(FIELDS)
    (d / "s.vol").write_text(SCENE)
    ref = clean()
    for target in ("c", "opencl", "llvm"):   # the installed command, as in the issue
        r = subprocess.run([ROOT / ".venv" / "bin" / "python", "-m", "vdsl.cli", "emit", str(d / "f.vol"),
                            "--target", target, "-o", str(tmp_path / f"f.{target}")],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    c = (tmp_path / "f.c").read_text()
    assert "injected_by_path" in c            # still named, inside the comment
    syms = defined(c)
    assert not any("injected" in name for _, name in syms)
    assert syms == ref["symbols"]
    check_emissions(c, (tmp_path / "f.opencl").read_text(), (tmp_path / "f.llvm").read_text(),
                    (tmp_path / "f.h").read_text())
    scene_c = _emit_cli(str(d / "s.vol"), "c", tmp_path / "s.c")
    assert defined(scene_c, *SCENE_C) == ref["scene_symbols"]
    check_scene(scene_c, _emit_cli(str(d / "s.vol"), "opencl", tmp_path / "s.cl"))


# ---- the text functions, against what the tools read back ----

@settings(max_examples=200, deadline=None)
@given(st.text(max_size=40) | user_text)
def test_comment_text_is_inert_and_reversible(text):
    out = T.comment_text(text)
    assert out.isascii() and out.isprintable()
    assert not set(out) & set("*?\\\n")
    assert urllib.parse.unquote(out, errors="surrogatepass") == text


def test_comment_text_leaves_ordinary_paths_alone():
    for p in ("examples/csg.vol", "/srv/a b/scene_2-final.vol", "C:/x/(old) [v2], y+z=1.vol"):
        assert T.comment_text(p) == p


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(user_text.filter(lambda s: "\0" not in s), min_size=1, max_size=30))
def test_c_string_gives_the_texts_bytes(texts):
    """One C program prints each literal's bytes; they must be the UTF-8 of the text."""
    body = "\n".join(f"  dump({T.c_string(s)}, sizeof {T.c_string(s)} - 1);" for s in texts)
    prog = ("#include <stdio.h>\nstatic void dump(const char *s, size_t n) {\n"
            "  for (size_t i = 0; i < n; ++i) printf(\"%02x\", (unsigned char)s[i]);\n"
            "  printf(\"\\n\");\n}\nint main(void) {\n" + body + "\n  return 0;\n}\n")
    with tempfile.TemporaryDirectory() as d:
        c, exe = Path(d) / "s.c", Path(d) / "s"
        c.write_text(prog)
        _run([CC, "-std=c99", "-Wall", "-Werror", str(c), "-o", str(exe)])
        lines = _run([str(exe)], text=True).stdout.splitlines()
    assert lines == [s.encode("utf-8", "surrogatepass").hex() for s in texts]


def test_c_string_refuses_nul():
    with pytest.raises(ValueError, match="NUL"):
        T.c_string("a\0b")


@settings(max_examples=100, deadline=None)
@given(st.text(alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\0"))
       | user_text.filter(lambda s: "\0" not in s and not any(0xD800 <= ord(c) < 0xE000 for c in s)))
def test_llvm_string_reads_back(text):
    mod = llvm.parse_assembly(f'; ModuleID = "{T.llvm_string(text)}"\n'
                              f'source_filename = "{T.llvm_string(text)}"\n'
                              'define void @f() {\n  ret void\n}\n')
    assert mod.source_file == text
    assert {f.name for f in mod.functions} == {"f"}


@given(user_text)
def test_field_name_is_an_identifier(text):
    name = T.field_name(text)
    assert T.is_c_identifier(name) and T.is_c_identifier("vdsl_" + name)
    assert T.field_name(name) == name


def test_symbol_refuses_what_is_not_an_identifier():
    for bad in ("vdsl_my-file", "vdsl_a b", "vdsl_x*/", "1abc", "", "vdsl_größe"):
        with pytest.raises(T.SymbolError):
            T.symbol(bad)
    with pytest.raises(T.SymbolError):
        emit_module([FieldIR("a-b", "scalar", vdsl.loads(FIELDS).ir("ball").value, None)])


# ---- names from file stems (import_vm) ----

VM = "# f = 2 x - 3\n_0 var-x\n_1 const 2\n_2 mul _0 _1\n_3 const 3\n_4 sub _2 _3\n"


@pytest.mark.parametrize("rel", ["my-file*/.vm", "my-file*.vm", "1 two-três.vm", "a*/ int x; /*.vm"])
def test_vm_stems_become_identifiers(tmp_path, rel):
    path = tmp_path / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(VM)
    prog = vdsl.import_vm(str(path))
    (name,) = prog.kinds
    assert T.is_c_identifier(name) and name == T.field_name(Path(rel).stem)
    pts = np.array([[0.5, 0.0, 0.0], [2.0, 1.0, -1.0]])
    for backend in ("c", "llvm"):   # imported fields are positive inside: -(2x - 3)
        assert np.allclose(prog.field(name, backend=backend, precision="float64")(pts).ravel(),
                           3 - 2 * pts[:, 0])
    ref = vdsl.Program.from_fields({"ref": prog.lowered(name)}).emit("c")
    expect = {(t, s.replace("vdsl_ref", f"vdsl_{name}", 1)) for t, s in defined(ref)}
    assert defined(prog.emit("c")) == expect
    assert tokens(prog.emit("c")).replace(f"vdsl_{name}".encode(), b"vdsl_ref") == tokens(ref)


def test_names_that_are_not_identifiers_are_clear_errors(tmp_path):
    (tmp_path / "ok.vm").write_text(VM)
    with pytest.raises(vdsl.VolNameError, match="cannot name a field.*'bad_name'"):
        import_vm(str(tmp_path / "ok.vm"), name="bad name")
    field = vdsl.import_vm(str(tmp_path / "ok.vm")).lowered("ok")
    with pytest.raises(vdsl.VolNameError, match="cannot name a field"):
        vdsl.Program.from_fields({"x*/y": field})


# ---- names the generated code already uses, or that two fields share ----

def test_a_field_named_like_the_prelude_is_an_error_at_its_declaration():
    prog = vdsl.loads("scalar real = sphere(radius = 1)\n", name="r.vol")
    for target in ("c", "opencl"):   # vdsl_real is the file's typedef
        with pytest.raises(vdsl.VolNameError, match="vdsl_real") as e:
            prog.emit(target)
        assert (e.value.filename, e.value.line, e.value.column) == ("r.vol", 1, 8)
    with pytest.raises(vdsl.VolNameError, match="vdsl_real"):
        prog.field("real", backend="c")(np.zeros((1, 3)))
    # LLVM has no prelude: the field still compiles there, as before
    pts = np.array([[0.2, 0.3, 0.1], [1.5, 0.0, 0.0]])
    ref = prog.field("real", backend="numpy", precision="float64")(pts)
    assert np.allclose(prog.field("real", backend="llvm", precision="float64")(pts), ref)


@pytest.mark.parametrize("second", ["a_grad", "a_batch", "a_grid", "a_eval"])
def test_fields_whose_entries_clash_are_an_error(second):
    kind = "vector" if second == "a_grad" else "scalar"
    value = "grad(a)" if second == "a_grad" else "sphere(radius = 2)"
    prog = vdsl.loads(f"scalar a = sphere(radius = 1)\n{kind} {second} = {value}\n", name="t.vol")
    targets = ("c", "opencl", "llvm") if second != "a_eval" else ("c", "opencl")  # LLVM has no _eval
    for target in targets:
        with pytest.raises(vdsl.VolNameError, match=f"'a' and '{second}'") as e:
            prog.emit(target)
        assert (e.value.line, e.value.column) == (2, len(kind) + 2)
    if second == "a_eval":
        assert llvm_functions(prog.emit("llvm")) >= {"vdsl_a", "vdsl_a_eval"}
