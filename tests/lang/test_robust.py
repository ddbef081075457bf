"""Robustness: random text and random mutations of every example either check or raise
VolError -- never another exception, never a hang (a hang stalls the suite; no wall-clock
deadline decides it)."""
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vdsl.core.errors import VolError
from vdsl.lang.check import check
from vdsl.lang.parse import parse

EXAMPLES = [p.read_text() for p in sorted((Path(__file__).parent.parent.parent / "examples")
                                          .glob("**/*.vol"))]
TOKENS = ["(", ")", ",", "=", ";", "\n", "{", "}", "[", "]", ".", "deg", "x", "identity", "sdf ",
          "scalar ", "param ", "volume v ", "render ", "camera c ", "light l ", "sphere(", "grad(",
          "cpt(", "stamp(", "rgb(", "mat(", "hg(", "aabb(", "@", "^", "-", "*", "/", "+", ".x",
          "[0]", "0", "1e400", "-1", "true", "frame", "#", " ", "redistance(", "scale(", "union("]

SETTINGS = settings(max_examples=200, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _run(text: str) -> None:
    try:
        check(parse(text, "fuzz.vol"))
    except VolError as e:
        e.format_all()


@SETTINGS
@given(st.lists(st.sampled_from(list("()[]{},;=+-*/^@.#\n abcxyz019_") + TOKENS), max_size=80)
       .map("".join))
def test_random_text(text):
    _run(text)


@SETTINGS
@given(st.text(max_size=300))
def test_random_unicode(text):
    _run(text)


@st.composite
def mutated(draw):
    s = draw(st.sampled_from(EXAMPLES))
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["delete", "insert", "duplicate", "swap", "token"]))
        i = draw(st.integers(0, len(s)))
        j = min(len(s), i + draw(st.integers(1, 12)))
        if op == "delete":
            s = s[:i] + s[j:]
        elif op == "insert":
            s = s[:i] + draw(st.characters(min_codepoint=32, max_codepoint=126)) + s[i:]
        elif op == "duplicate":
            s = s[:i] + s[i:j] + s[i:]
        elif op == "swap":
            k = draw(st.integers(0, len(s)))
            a, b = sorted((i, k))
            s = s[:a] + s[b:b + 6] + s[a + 6:b] + s[a:a + 6] + s[b + 6:] if b - a >= 6 else s
        else:
            s = s[:i] + draw(st.sampled_from(TOKENS)) + s[i:]
    return s


@SETTINGS
@given(mutated())
def test_mutated_examples(text):
    _run(text)


def test_deep_nesting_is_a_vol_error():
    for text in ["scalar a = " + "(" * 5000 + "1" + ")" * 5000,
                 "scalar a = " + "-" * 5000 + "1",
                 "scalar a = " + "sin(" * 3000 + "1" + ")" * 3000,
                 "scalar a = " + "1 + " * 3000 + "1",
                 "scalar a = " + "(" * 3000]:
        _run(text)
