"""The algebra rule table (seed 1.3), over every pair of kinds and every operator."""
import itertools

import pytest

from vdsl.core.errors import VolKindError
from vdsl.lang.kinds import KINDS, RULES, SDF_IF_CONST

from .conftest import kind_of

# a non-constant example of each kind
SAMPLE = {"scalar": "x.x", "vector": "x", "matrix": "identity", "color": "rgb(x.x, 0, 1)",
          "sdf": "d"}
DECLS = {"d": "sdf"}
OPS = ["+", "-", "*", "/", "@", "^"]


@pytest.mark.parametrize("op,a,b", list(itertools.product(OPS, KINDS, KINDS)))
def test_binary_rule(op, a, b):
    text = f"({SAMPLE[a]}) {op} ({SAMPLE[b]})"
    rule = RULES.get((op, a, b))
    if rule is None:
        with pytest.raises(VolKindError) as info:
            kind_of(text, DECLS)
        msg = info.value.message
        assert f"{a} and {b}" in msg and f"'{op}'" in msg
    else:
        want = "scalar" if rule == SDF_IF_CONST else rule
        assert kind_of(text, DECLS) == want


@pytest.mark.parametrize("k", KINDS)
def test_negation_keeps_kind(k):
    assert kind_of(f"-({SAMPLE[k]})", DECLS) == k


@pytest.mark.parametrize("text, want", [
    ("d + 1", "sdf"), ("d - 0.5", "sdf"), ("1 - d", "sdf"), ("2 + d", "sdf"),
    ("d + g", "sdf"), ("d + 30 deg", "sdf"), ("d + sqrt(2)", "sdf"),
    ("d + x.x", "scalar"), ("d + d", "scalar"), ("d * 2", "scalar"), ("2 * d", "scalar"),
    ("d / 2", "scalar"), ("-d", "sdf"), ("-(d + 1)", "sdf"), ("d ^ 2", "scalar"),
])
def test_sdf_preservation_under_arithmetic(text, want):
    assert kind_of(text, DECLS, {"g": 0.5}) == want


def test_rule_table_shape():
    # every key names known kinds; unary rules cover every kind
    for (op, a, b), res in RULES.items():
        assert a in KINDS and (b in KINDS or (op == "neg" and b is None))
        assert res in KINDS or res == SDF_IF_CONST
    assert {a for (op, a, b) in RULES if op == "neg"} == set(KINDS)
    # a scalar is never accepted as an sdf: no rule turns scalar-only operands into an sdf
    assert all(res != "sdf" for (op, a, b), res in RULES.items() if "sdf" not in (a, b))


@pytest.mark.parametrize("text, want", [
    ("dot(x, x)", "scalar"), ("cross(x, x)", "vector"), ("outer(x, x)", "matrix"),
    ("length(x)", "scalar"), ("normalize(x)", "vector"), ("transpose(identity)", "matrix"),
    ("identity @ x", "vector"), ("x @ identity", "vector"), ("identity @ identity", "matrix"),
    ("rgb(1, 0, 0) * rgb(x.x, 1, 1)", "color"), ("mat(x, x, x)", "matrix"),
    ("(sin(x.y), 0, x.x)", "vector"), ("x.x", "scalar"), ("x[2]", "scalar"),
    ("identity[0]", "vector"), ("identity[0][1]", "scalar"), ("rgb(1,2,3).g", "scalar"),
    ("rgb(1,2,3)[0]", "scalar"), ("30 deg", "scalar"), ("exp(d)", "scalar"),
])
def test_linear_algebra_and_literals(text, want):
    assert kind_of(text, DECLS) == want


@pytest.mark.parametrize("text, words", [
    ("dot(x, x.x)", ["dot()", "vector", "scalar"]),
    ("transpose(x)", ["matrix", "vector"]),
    ("(1, 2)", ["3 components"]),
    ("(x, 1, 2)", ["components", "vector"]),
    ("identity.x", ["matrix"]),
    ("x.r", [".x .y .z"]),
    ("x[3]", ["out of range"]),
    ("sin(x)", ["sin()", "scalar", "vector"]),
])
def test_kind_errors(text, words):
    with pytest.raises(Exception) as info:
        kind_of(text, DECLS)
    for w in words:
        assert w in info.value.message
