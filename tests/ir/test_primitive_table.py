"""Every primitive fills every slot of the one table, and the slots agree with each other."""
import math

import numpy as np
import pytest

from vdsl.ir import build as B
from vdsl.ir.node import X, Y, Z, make
from vdsl.ir.primitives import PRIMITIVES, TOTAL_OPS, LangForm, TapeRule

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
    # the kind rule is machine-readable: one scalar or three (a vector) per argument
    assert sum({"scalar": 1, "vector": 3}[k] for k in p.arg_kinds) == p.arity, (op, p.kind)
    assert p.result_kind == "scalar", op
    # the language function, if the op is one: a name per argument, a doc and a seed reference
    if p.form is not None:
        assert isinstance(p.form, LangForm), op
        assert len(p.form.params) == len(p.arg_kinds), op
        assert all(n.isidentifier() for n in p.form.params) and len(set(p.form.params)) == len(p.form.params)
        assert p.form.doc and p.form.seed, op
    # the tape VM rule, if any: hand-written, or monotone with a range
    if p.tape is not None:
        assert isinstance(p.tape, TapeRule) and p.tape.rule in ("vm", "monotone"), op
        assert p.arity in (1, 2) and p.tape.lo <= p.tape.hi, op


def test_kind_rules_parse_and_reject_prose():
    import dataclasses
    assert PRIMITIVES["atan2"].arg_kinds == ("scalar", "scalar")
    assert PRIMITIVES["gridsample"].arg_kinds == ("vector",)
    assert PRIMITIVES["const"].arg_kinds == ()
    bad = dataclasses.replace(PRIMITIVES["exp"], kind="a scalar function")
    with pytest.raises(ValueError, match="is not 'ARG"):
        bad.arg_kinds


@pytest.mark.parametrize("op", sorted(op for op, p in PRIMITIVES.items() if p.form is not None))
def test_table_forms_are_the_language_forms(op):
    """A table `form` is a language form with those parameters, lowered to the one primitive."""
    import vdsl
    from vdsl.ir.node import topo_order
    from vdsl.lang.signatures import FORMS
    p = PRIMITIVES[op]
    f = FORMS[op]
    assert [(q.name, q.type) for q in f.params] == list(zip(p.form.params, p.arg_kinds))
    assert (f.result, f.doc, f.seed, f.group) == (p.result_kind, p.form.doc, p.form.seed, "math")
    args = ", ".join(["x.x", "x.y", "x.z"][:p.arity])
    (root,) = vdsl.loads(f"scalar f = {op}({args})").ir("f").value
    assert root.op == op and [a.op for a in root.args] == ["var"] * p.arity
    assert len(topo_order([root])) == p.arity + 1


@pytest.mark.parametrize("op", sorted(op for op, p in PRIMITIVES.items()
                                      if p.tape is not None and p.tape.rule == "monotone"))
def test_monotone_tape_rules_hold_for_the_numpy_slot(op):
    """The tape's generated interval rule assumes a non-decreasing function within [lo, hi]."""
    p = PRIMITIVES[op]
    v = np.concatenate([[-np.inf], np.sort(np.random.default_rng(1).normal(0, 30, 20000)), [np.inf]])
    f = p.numpy(v)
    assert np.all(np.diff(f) >= 0), op
    assert np.all((f >= p.tape.lo) & (f <= p.tape.hi)), op


def test_ops_that_need_helpers_have_them_for_their_vector_form():
    """An op with a vector spelling and helpers must have SIMD helpers, else it has no vector
    form in practice (the field would silently keep the scalar kernel): say so with None."""
    from vdsl.ir.primitives import C_HELPERS
    for op, per_dialect in C_HELPERS.items():
        assert PRIMITIVES[op].cvec is None or {"opencl_simd", "c_simd"} & set(per_dialect), op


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
