"""A user's own property tests for examples/pyro.vol with vdsl.testing (docs/testing.md).

Run with pytest (`pytest examples/testing_pyro.py`); vdsl's suite runs it too
(tests/testing/test_docs.py).
"""
from pathlib import Path

import numpy as np
from hypothesis import given, settings

import vdsl
import vdsl.testing as vt

PROG = vdsl.load(Path(__file__).with_name("pyro.vol"))
BOX = vt.field_bounds(PROG, "pyro")             # the volume's bounds from the script


@settings(max_examples=20, deadline=None)
@given(p=vt.points(BOX, field=PROG.ir("pyro"), margin=1e-4))
def test_pyro_gradient_matches_its_values(p):
    f = PROG.field("pyro", backend="c", precision="float64")
    vt.assert_gradient(f, p)


def test_the_ball_is_a_signed_distance():
    vt.assert_sdf(PROG.field("ball", backend="c", precision="float64"),
                  vt.uniform_points(BOX, 200, seed=1))


def test_the_jacobian_of_g_and_the_hessian_of_the_ball():
    pts = vt.uniform_points(BOX, 50, seed=2)
    vt.assert_gradient(PROG.field("g", backend="c", precision="float64"), pts)
    vt.assert_gradient(PROG.field("ball", backend="c", precision="float64"), pts, hessian=True)


def test_backends_agree_with_the_reference():
    vt.assert_backends_agree(PROG, "pyro", vt.uniform_points(BOX, 100, seed=3),
                             backends=("c", "llvm"))
