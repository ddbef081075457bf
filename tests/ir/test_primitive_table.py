"""Every primitive fills every slot of the one table, and the slots agree with each other."""
import math

import numpy as np
import pytest

from vdsl.ir import build as B
from vdsl.ir.node import X, Y, Z, make
from vdsl.ir.primitives import PRIMITIVES, TOTAL_OPS

from .strategies import KINKS, SMOOTH

OPS = sorted(op for op in PRIMITIVES if op not in ("const", "var"))


@pytest.mark.parametrize("op", OPS)
def test_every_slot_is_filled(op):
    p = PRIMITIVES[op]
    assert p.arity in (1, 2, 3)
    assert p.kind and "->" in p.kind
    for slot in ("numpy", "vjp", "interval", "llvm"):
        assert callable(getattr(p, slot)), (op, slot)
    assert isinstance(p.c, str) and all(f"{{{i}}}" in p.c for i in range(p.arity)), op
    # the SIMD OpenCL spelling: a template naming each argument, or None (no vector form)
    assert p.cvec is None or (isinstance(p.cvec, str) and all(f"{{{i}}}" in p.cvec for i in range(p.arity))), op


def test_ops_that_need_helpers_have_them_for_their_vector_form():
    """An op with a vector spelling and helpers must have SIMD helpers, else it has no vector
    form in practice (the field would silently keep the scalar kernel): say so with None."""
    from vdsl.ir.primitives import C_HELPERS
    for op, per_dialect in C_HELPERS.items():
        assert PRIMITIVES[op].cvec is None or "opencl_simd" in per_dialect, op


@pytest.mark.parametrize("op", OPS)
def test_every_op_is_classified_for_the_gradient_tests(op):
    assert (op in SMOOTH) != (op in KINKS), op


GRIDDED = {"gridsample", "gridgrad"}  # need a stamped grid: tests/ir/test_gridded.py


@pytest.mark.parametrize("op", sorted(set(OPS) - GRIDDED))
def test_interval_rule_contains_samples(op):
    """The interval slot bounds the numpy slot on random boxes (soundness)."""
    p = PRIMITIVES[op]
    rng = np.random.default_rng(len(op))
    attr = {"hashgrad": (3, 1), "assume": (-1.0, 1.0)}.get(op)
    for _ in range(50):
        c = rng.uniform(-3, 3, size=p.arity)
        w = rng.uniform(0, 2, size=p.arity)
        if op in ("sqrt", "log", "pow"):
            c[0] = abs(c[0]) + w[0]
        if op == "assume":  # sound when the value lies in the assumed range, as it must
            c, w = c / 8, w / 8
        lo, hi = c - w, c + w
        ivs = [(np.array([l]), np.array([h])) for l, h in zip(lo, hi)]
        if op == "select":
            ivs[0] = (np.array([0.0]), np.array([1.0]))
        ilo, ihi = p.interval(*ivs, attr=attr)
        s = rng.uniform(lo, hi, size=(400, p.arity))
        if op == "select":
            s[:, 0] = rng.integers(0, 2, 400)
        vals = p.numpy(*[s[:, i] for i in range(p.arity)], attr=attr)
        vals = vals[np.isfinite(vals)]
        assert np.all(vals >= ilo[0] - 1e-12) and np.all(vals <= ihi[0] + 1e-12), (op, lo, hi)


def test_total_ops_are_total():
    """Ops the simplifier trusts to stay finite do so on finite arguments."""
    rng = np.random.default_rng(0)
    for op in TOTAL_OPS - {"const", "var"}:
        p = PRIMITIVES[op]
        args = [rng.uniform(-1e3, 1e3, 1000) for _ in range(p.arity)]
        attr = {"hashgrad": (1, 0), "assume": (-1e3, 1e3)}.get(op)
        assert np.all(np.isfinite(p.numpy(*args, attr=attr))), op


def test_hash_consing_makes_equal_structures_identical():
    a = B.add(B.mul(X, Y), B.sin(Z))
    b = B.add(B.mul(X, Y), B.sin(Z))
    assert a is b
    assert B.const(0.0) is not B.const(-0.0)
    nan1, nan2 = B.const(float("nan")), B.const(math.nan)   # NaN != NaN: keyed by its bits
    assert nan1 is nan2
    assert make("hashgrad", (X, Y, Z), (1, 0)) is not make("hashgrad", (X, Y, Z), (1, 1))


def test_every_language_form_has_a_lowering_rule():
    """One signature (vdsl/lang/signatures.py) and one builder (vdsl/lowering/library.py) per form."""
    from vdsl.lowering.library import BUILDERS
    from vdsl.lang.signatures import FORMS
    assert set(FORMS) == set(BUILDERS)
