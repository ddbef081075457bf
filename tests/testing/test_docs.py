"""docs/testing.md's Python blocks run, in order, in one namespace; examples/testing_*.py's
tests pass."""
import importlib.util
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "testing.md"


def test_the_docs_python_blocks_run(monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) >= 4
    ns: dict = {}
    for code in blocks:
        exec(compile(code, str(DOC), "exec"), ns)
    out = capsys.readouterr().out
    assert "gradient of 'pyro' (scalar)" in out and "vector f = " in out


@pytest.mark.parametrize("path", sorted((ROOT / "examples").glob("testing_*.py")),
                         ids=lambda p: p.stem)
def test_example_test_files_pass(path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    tests = [getattr(mod, n) for n in dir(mod) if n.startswith("test_")]
    assert tests
    for t in tests:
        t()
