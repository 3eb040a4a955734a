"""The README's Python examples run as written (blocks that need torch are left out:
CI installs no torch)."""

import re

import pytest

from conftest import ROOT


def readme_blocks():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    return [b for b in blocks if "torch" not in b and "stable_baselines3" not in b]


def test_the_readme_has_python_examples():
    assert len(readme_blocks()) >= 2


@pytest.mark.parametrize("i", range(len(readme_blocks())))
def test_readme_example_runs(i, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    exec(compile(readme_blocks()[i], f"README.md python block {i}", "exec"), {})
