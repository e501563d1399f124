"""Every code block of the book's Markdown pages runs as shown: each ```python block (in a
scratch folder, in order, a fresh namespace per block) and each command of each ```bash block and
each ``$ `` line of each ```console block (in a scratch folder shared by the page's blocks, as
from the repository root: :mod:`vsensor._book.commands`). The pages are the Markdown files of ``_toc.yml``."""

from __future__ import annotations

import re
import sys
import types

import pytest

from vsensor._book.commands import command_lines, run_command
from vsensor._book.runner import repo_root, toc_files

ROOT = repo_root()
PAGES = [ROOT / f"{f}.md" for f in toc_files(ROOT) if (ROOT / f"{f}.md").exists()]


def _blocks(lang):
    out = []
    for page in PAGES:
        for i, code in enumerate(re.findall(rf"^```{lang}\n(.*?)^```", page.read_text(), flags=re.S | re.M)):
            out.append(pytest.param(page, code, id=f"{page.stem}-{lang}{i + 1}"))
    return out


@pytest.mark.parametrize(("page", "code"), _blocks("python"))
def test_page_python_block_runs(page, code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # run as a module of its own, as a reader's script would be (a dataclass in the block
    # looks its module up), without this test file's __future__ flags
    module = types.ModuleType("__book__")
    monkeypatch.setitem(sys.modules, "__book__", module)
    exec(compile(code, str(page), "exec", dont_inherit=True), module.__dict__)


def _run_bash(page, code, cwd, console=False):
    for cmd in command_lines(code, console=console):
        r = run_command(cmd, cwd, ROOT)
        assert r.returncode == 0, f"{page.name}: `{cmd}` failed:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"


PAGES_WITH_BASH = [p for p in PAGES if "```bash" in p.read_text() or "\n$ " in p.read_text()]


@pytest.mark.slow  # runs the test cell (vsensor simulate)
@pytest.mark.parametrize("page", PAGES_WITH_BASH, ids=[p.stem for p in PAGES_WITH_BASH])
def test_page_blocks_run_in_order(page, tmp_path, monkeypatch):
    """A page's python and bash blocks in the order of the page, in one scratch folder: a
    command may use the files an earlier block wrote (as a reader following the page does)."""
    monkeypatch.chdir(tmp_path)
    for lang, code in re.findall(r"^```(python|bash|console)\n(.*?)^```", page.read_text(), flags=re.S | re.M):
        if lang == "python":
            exec(compile(code, str(page), "exec"), {"__name__": "__book__"})
        else:
            _run_bash(page, code, tmp_path, console=lang == "console")
