"""tests/errors/*.vol: each names its expected diagnostics in `# expect: L:C: error: MSG` lines."""
from pathlib import Path

import pytest

from vdsl.core.errors import VolError
from vdsl.lang.check import check
from vdsl.lang.parse import parse

FILES = sorted((Path(__file__).parent.parent / "errors").glob("*.vol"))


def test_there_are_enough_error_files():
    assert len(FILES) >= 25


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_error_file(path):
    text = path.read_text()
    expects = [line[len("# expect: "):] for line in text.splitlines() if line.startswith("# expect: ")]
    assert expects, "missing '# expect:' header"
    with pytest.raises(VolError) as info:
        check(parse(text, str(path)))
    got = []
    for e in info.value.errors:
        first = e.format().splitlines()[0]
        got.append(first.split(":", 1)[1] if first.startswith(str(path)) else first)
    assert len(got) == len(expects), got
    for want, have in zip(expects, got):
        assert have.startswith(want), (want, have)
    # every diagnostic shows its source line and a caret
    for e in info.value.errors:
        lines = e.format().splitlines()
        assert len(lines) >= 3 and lines[2].lstrip().startswith("^")
