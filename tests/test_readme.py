"""The README's Python examples run as written, so they cannot rot."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"^```python\n(.*?)^```", README.read_text(encoding="utf-8"), re.M | re.S)


def test_the_readme_has_python_examples():
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i + 1}" for i in range(len(BLOCKS))])
def test_readme_block_runs(code, tmp_path, monkeypatch, capsys):
    # Each block on its own (imports included), in a fresh namespace and an empty directory:
    # the files it writes (run/) go there.
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"{README.name} python block", "exec"), {"__name__": "__readme__"})
    capsys.readouterr()
