"""Every code block of the book's Markdown pages runs as shown: each ```python block (in a
scratch folder, in order, a fresh namespace per block) and each command of each ```bash and
```{command-output} block and each ``$ `` line of each ```console block (in a scratch folder
shared by the page's blocks, as from the repository root: :mod:`vsensor._book.commands`), and
no example's output reports a warning or an error of ours. The pages are the Markdown files
of ``_toc.yml``."""

from __future__ import annotations

import re
import sys
import types

import pytest

from vsensor._book.commands import command_lines, output_warnings, run_command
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
        warned = output_warnings(r.stdout + "\n" + r.stderr)
        assert not warned, f"{page.name}: the example `{cmd}` trips our own checks: {warned}"


PAGES_WITH_BASH = [p for p in PAGES if any(m in p.read_text() for m in ("```bash", "\n$ ", "```{command-output}"))]


@pytest.mark.slow  # runs the test cell (vsensor simulate)
@pytest.mark.parametrize("page", PAGES_WITH_BASH, ids=[p.stem for p in PAGES_WITH_BASH])
def test_page_blocks_run_in_order(page, tmp_path, monkeypatch):
    """A page's python and bash blocks in the order of the page, in one scratch folder: a
    command may use the files an earlier block wrote (as a reader following the page does)."""
    monkeypatch.chdir(tmp_path)
    blocks = r"^```(python|bash|console|\{command-output\})\n(.*?)^```"
    for lang, code in re.findall(blocks, page.read_text(), flags=re.S | re.M):
        if lang == "python":
            exec(compile(code, str(page), "exec"), {"__name__": "__book__"})
        else:
            _run_bash(page, code, tmp_path, console=lang == "console")


def test_command_output_blocks_are_run_once_and_kept(tmp_path, monkeypatch):
    """A page's {command-output} blocks run in order in one scratch folder (the second block
    reads what the first wrote), their output is cleaned as a terminal shows it, and the
    result is read back from the cache while neither the blocks nor the package change."""
    from vsensor._book.commands import clean_output, output_blocks, page_outputs

    monkeypatch.setenv("VSENSOR_CACHE", str(tmp_path / "cache"))
    text = ("prose\n```{command-output}\npython -c \"open('a.txt', 'w').write('42')\"\n```\nmore prose\n"
            "```{command-output}\npython -c \"print('read', open('a.txt').read())\"  # a comment\n```\n")
    blocks = output_blocks(text)
    assert len(blocks) == 2
    first = page_outputs(blocks, ROOT)
    assert [[r["returncode"] for r in b] for b in first] == [[0], [0]]
    assert first[1][0]["output"] == "read 42" and first[1][0]["cmd"].endswith("open('a.txt').read())\"")
    kept = list((tmp_path / "cache" / "commands").glob("*.json"))
    assert len(kept) == 1
    kept[0].write_text(kept[0].read_text().replace("read 42", "read 43"))  # served from the cache
    assert page_outputs(blocks, ROOT)[1][0]["output"] == "read 43"
    failing = page_outputs(["python -c \"raise SystemExit(3)\"\n"], ROOT)
    assert failing[0][0]["returncode"] == 3
    assert len(list((tmp_path / "cache" / "commands").glob("*.json"))) == 1  # a failed run is not kept
    assert clean_output("bar 10%\rbar 100%\r   \nwrote x.npz  \n\n") == "wrote x.npz"
    assert output_warnings("ok\nvsensor check: warning: speed drifts\nwarning: cylinder 2\nquality: fine") == [
        "vsensor check: warning: speed drifts", "warning: cylinder 2"]


def _notebook_commands():
    """The commands the chapters' prose shows inline (```papermill …``` / ```vsensor …```
    in backticks), per notebook of the book."""
    import json

    from vsensor._book.runner import toc_notebooks

    out = []
    for nb in toc_notebooks(ROOT):
        text = "\n".join("".join(c["source"]) for c in json.loads(nb.read_text())["cells"]
                         if c["cell_type"] == "markdown")
        for cmd in re.findall(r"`((?:papermill|vsensor) [^`]*\.ipynb[^`]*)`", text):
            cmd = " ".join(cmd.split())  # a command the prose wraps over two lines
            out.append(pytest.param(nb, cmd, id=f"{nb.stem}-{cmd.split()[1].split('/')[-1]}"))
    return out


def _template(cmd: str) -> bool:
    """A command with a placeholder for the reader's own files (``DIR``, ``ENGINE.json``)."""
    return bool(re.search(r"(^|\s)[A-Z][A-Z_]+(\.\w+)?(\s|$)", cmd))


def test_notebook_commands_name_the_notebook_from_the_repository_root():
    """A papermill command in a chapter's prose names its notebook as typed at the
    repository root (``notebooks/NAME.ipynb``), where the README's commands run."""
    found = _notebook_commands()
    assert found, "no papermill command in the chapters' prose"
    for p in found:
        nb, cmd = p.values
        argv = cmd.split()
        assert argv[0] == "papermill" and argv[1] == f"notebooks/{nb.name}", f"{nb.name}: `{cmd}`"


@pytest.mark.slow  # executes the notebook (the benchmarks chapter: about two minutes)
@pytest.mark.parametrize(("nb", "cmd"), [p for p in _notebook_commands() if not _template(p.values[1])])
def test_notebook_commands_run_as_written(nb, cmd, tmp_path):
    """Each such command (but a template with the reader's placeholders) runs as written from
    the repository root (a scratch folder for its output, the notebook taken from this
    checkout: :func:`vsensor._book.commands.run_command`)."""
    r = run_command(cmd, tmp_path, ROOT)
    assert r.returncode == 0, f"{nb.name}: `{cmd}` failed:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
