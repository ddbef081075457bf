"""docs/language.md shows the tables the code uses (regenerate: python -m vdsl.lang.doctables)."""
from pathlib import Path

from vdsl.lang import doctables

DOC = Path(__file__).parent.parent.parent / "docs" / "language.md"


def test_doc_tables_match_code():
    text = DOC.read_text()
    assert doctables.render(text) == text, "run: python -m vdsl.lang.doctables"
    for name in doctables.BLOCKS:
        assert f"<!-- BEGIN {name} -->" in text


def test_every_form_documented():
    from vdsl.lang.signatures import CONTEXT, FORMS
    text = DOC.read_text()
    for name in FORMS:
        assert f"`{name}`" in text
    for forms in CONTEXT.values():
        for name in forms:
            assert f"`{name}" in text


def test_doc_scripts_check():
    import re

    from vdsl.lang.check import check
    from vdsl.lang.parse import parse
    blocks = re.findall(r"```vol\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) >= 3
    for text in blocks:
        check(parse(text, "docs/language.md"))
