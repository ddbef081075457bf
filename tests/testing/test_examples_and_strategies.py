"""Every example passes `vdslc test` (C backend against the NumPy reference, 12 points a
field: the suite's budget; benchmarks/testing_table.py runs every backend), and the
strategies draw what they promise."""
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

import vdsl
import vdsl.testing as vt
from vdsl.cli.main import main

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples").glob("*.vol"))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_passes_vdslc_test(path, capsys):
    rc = main(["test", str(path), "--examples", "12", "--backend", "c"])
    out = capsys.readouterr().out
    assert rc == 0, out
    rows = [line.split()[0] for line in out.splitlines()[1:] if line and not line.startswith("note")]
    assert rows == list(vdsl.load(path).kinds)      # one row per declared field, in order


def _program_check(kind):
    @settings(max_examples=8, database=None, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(src=vt.programs(kind, depth=3), p=vt.point_arrays(((-1, -1, -1), (1, 1, 1)), 16))
    def prop(src, p):
        prog = vdsl.loads(src)                      # well-typed by construction
        assert prog.kinds["f"] == kind
        f = prog.field("f", backend="numpy", precision="float64")
        vt.assert_gradient(f, p)                    # the reference's symbolic gradient holds
        if kind == "sdf":
            vt.assert_sdf(f, p)
    return prop


@pytest.mark.parametrize("kind", ["scalar", "sdf", "vector"])
def test_random_programs_of_each_kind_check_and_differentiate(kind):
    _program_check(kind)()


@pytest.mark.parametrize("kind", ["color", "matrix"])
def test_random_programs_without_a_gradient_still_check(kind):
    @settings(max_examples=6, database=None, deadline=None, derandomize=True)
    @given(src=vt.programs(kind, depth=3))
    def prop(src):
        prog = vdsl.loads(src)
        assert prog.kinds["f"] == kind
        out = prog.field("f", backend="numpy")(np.zeros((2, 3)))
        assert out.shape[0] == 2
    prop()


@settings(max_examples=10, database=None, deadline=None, derandomize=True)
@given(e=vt.ir_expressions(max_ops=8))
def test_ir_expressions_have_kinks_the_checker_respects(e):
    """Random IR from the primitive table: with kinks skipped, the symbolic gradient matches."""
    from vdsl.backends.field import Field
    from vdsl.backends import compile_fields
    from vdsl.codegen.emit import FieldIR
    from vdsl.ir.diff import gradient
    from vdsl.ir.simplify import simplify
    v = simplify([e])[0]
    fir = FieldIR("e", "scalar", (v,), tuple(simplify(list(gradient(v)))))
    exe = compile_fields([FieldIR("e", "scalar", fir.value, None),
                          FieldIR("e_grad", "vector", fir.grad, None)], "numpy")
    f = Field(fir, lambda which: exe, "float64")
    vt.assert_gradient(f, vt.uniform_points(((-1.5,) * 3, (1.5,) * 3), 64, seed=1))


@given(p=vt.points(((0, 1, 2), (0.5, 1.5, 2.5))))
@settings(max_examples=30, database=None, derandomize=True)
def test_points_stay_in_their_box(p):
    assert p.shape == (3,) and np.all(p >= (0, 1, 2)) and np.all(p <= (0.5, 1.5, 2.5))


def test_bounds_come_from_the_script():
    prog = vdsl.load(ROOT / "examples" / "sphere.vol")
    assert vt.field_bounds(prog, "ball", bounds=((0, 0, 0), (1, 1, 1))) == ((0, 0, 0), (1, 1, 1))
    lo, hi = vt.field_bounds(vdsl.loads("sdf b = sphere(radius = 0.5)"), "b")
    # where f > -0.25: the ball of radius 0.75, to interval analysis's cell
    assert np.allclose(lo, -0.75, atol=0.02) and np.allclose(hi, 0.75, atol=0.02)


def test_vdslc_test_reports_a_bad_field_name_without_a_traceback(capsys):
    rc = main(["test", str(ROOT / "examples" / "sphere.vol"), "--field", "bal"])
    err = capsys.readouterr().err
    assert rc == 1 and "no field named 'bal'; did you mean 'ball'?" in err and "Traceback" not in err
