"""The tables of docs/language.md, generated from the code's own tables.

`python -m vdsl.lang.doctables [docs/language.md]` rewrites the blocks between
`<!-- BEGIN name -->` and `<!-- END name -->`; tests check the file is up to date.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

from vdsl.lang.kinds import table_markdown
from vdsl.lang.scene import settings_markdown
from vdsl.lang.signatures import context_markdown, forms_markdown

BLOCKS = {"algebra": table_markdown, "forms": forms_markdown, "context": context_markdown,
          "settings": settings_markdown}


def render(text: str) -> str:
    for name, make in BLOCKS.items():
        pattern = re.compile(rf"(<!-- BEGIN {name} -->\n).*?(<!-- END {name} -->)", re.S)
        text = pattern.sub(lambda m: m.group(1) + make() + "\n" + m.group(2), text)
    return text


def main(argv: list[str]) -> int:
    path = Path(argv[0]) if argv else Path(__file__).resolve().parents[2] / "docs" / "language.md"
    path.write_text(render(path.read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
