"""The README's Python quick start runs as written (from the repository root)."""

import os
import re

from conftest import ROOT


def test_readme_quick_start_runs(capsys):
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quick start: Python\n\n```python\n(.*?)```", text, re.S)
    assert block, "the README has no Python quick start"
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        exec(compile(block.group(1), "README.md", "exec"), {})
    finally:
        os.chdir(cwd)
    out = capsys.readouterr().out
    assert "picked" in out
