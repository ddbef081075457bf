"""Every script in examples/ checks clean, and the contract's example has the contract's kinds."""
from pathlib import Path

import pytest

from vdsl.lang.check import check
from vdsl.lang.parse import parse

EXAMPLES = sorted((Path(__file__).parent.parent.parent / "examples").glob("**/*.vol"))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_checks(path):
    c = check(parse(path.read_text(), str(path)))
    assert c.kinds or c.volumes   # declarations, or a scene written inline


def test_pyro_kinds():
    path = next(p for p in EXAMPLES if p.name == "pyro.vol")
    c = check(parse(path.read_text(), str(path)))
    assert c.kinds == {"ball": "sdf", "n": "scalar", "pyro": "scalar", "g": "vector",
                       "J": "matrix", "tint": "color", "moved": "sdf", "both": "scalar"}
