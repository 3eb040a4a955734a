"""The Python examples of the README and of docs/python.md run as written (blocks that
need torch are left out: CI installs no torch)."""

import re

import pytest

from conftest import ROOT

PAGES = ["README.md", "docs/python.md"]


def blocks(page):
    text = (ROOT / page).read_text(encoding="utf-8")
    found = re.findall(r"```python\n(.*?)```", text, re.S)
    return [b for b in found if "torch" not in b and "stable_baselines3" not in b]


EXAMPLES = [(page, i) for page in PAGES for i in range(len(blocks(page)))]


def test_the_readme_and_the_python_page_have_examples():
    assert len(blocks("README.md")) >= 1
    assert len(blocks("docs/python.md")) >= 2


@pytest.mark.parametrize("page,i", EXAMPLES)
def test_example_runs(page, i, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    exec(compile(blocks(page)[i], f"{page} python block {i}", "exec"), {})
