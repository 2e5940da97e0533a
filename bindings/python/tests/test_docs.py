"""Every ```python snippet of docs/python.md runs as written, from a folder laid out like
the checkout's root after the Swimmer run the page names (`runs/swimmer-quick-seed0`, here a
tiny ConTraIRL run, and `assets/`), with a Minari store of its own."""

import os
import re

import pytest

from conftest import REPO

DOC = REPO / "docs/python.md"


def snippets():
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_the_page_has_snippets():
    assert len(snippets()) >= 4


@pytest.mark.parametrize("index", range(len(snippets())))
def test_snippet_runs(index, tiny_runs, tmp_path, monkeypatch):
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs/swimmer-quick-seed0").symlink_to(tiny_runs["contrairl"])
    (tmp_path / "assets").symlink_to(REPO / "assets")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    code = snippets()[index]
    exec(compile(code, f"{DOC.name} snippet {index + 1}", "exec"), {"__name__": "__main__"})
    assert os.getcwd() == str(tmp_path)
