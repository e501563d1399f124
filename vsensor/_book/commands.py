"""The shell commands the README and the book show, as a reader would type them.

A ```` ```bash ```` block of a Markdown page is a list of commands, one a line, each
optionally followed by two spaces and a ``#`` comment; a ```` ```console ```` block shows
commands after a ``$ `` prompt and their output on the other lines. :func:`run_command` runs one as
written from the repository root of a fresh clone would: ``vsensor ...`` through this
checkout's package (``python -m vsensor``, the installed entry point's equivalent),
``papermill notebooks/X.ipynb ...`` with the notebook taken from this checkout, any other
program as it stands. The working folder is a scratch folder, so the files a command writes
never land in the checkout; the tests (``tests/test_readme.py``, ``tests/test_book_pages.py``)
run every block of a page in order in one such folder, as a reader following the page does.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

from vsensor._book.toc import repo_root

__all__ = ["bash_blocks", "command_lines", "run_command"]

_BLOCK = re.compile(r"^```bash\n(.*?)^```", flags=re.S | re.M)


def bash_blocks(text: str) -> list[str]:
    """The bodies of the ```` ```bash ```` blocks of a Markdown text, in order."""
    return _BLOCK.findall(text)


def command_lines(block: str, console: bool = False) -> list[str]:
    """The commands of one block: each line without its ``  # comment``, blank lines dropped;
    ``console=True``: only the lines after a ``$ `` prompt (the others are their output)."""
    out = []
    for line in block.splitlines():
        if console:
            if not line.startswith("$ "):
                continue
            line = line[2:]
        cmd = line.split("  #")[0].strip()
        if cmd and not cmd.startswith("#"):
            out.append(cmd)
    return out


def run_command(cmd: str, cwd: Path, root: Path | None = None, timeout: float = 1800) -> subprocess.CompletedProcess:
    """Run one documented command in ``cwd``; the finished process (output captured)."""
    root = root or repo_root()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))
    env.pop("MPLBACKEND", None)  # a papermill kernel would draw no inline figure with Agg
    argv = []
    for a in shlex.split(cmd):  # a shell's glob expansion (a pattern matching nothing stays)
        hits = sorted(str(p.relative_to(cwd)) for p in Path(cwd).glob(a)) if any(c in a for c in "*?[") else []
        argv += hits or [a]
    if argv[0] == "vsensor":  # the installed entry point, or this checkout's package
        argv = [sys.executable, "-m", "vsensor", *argv[1:]]
    elif argv[0] == "papermill":  # the notebooks of this checkout, as from its root
        argv = [sys.executable, "-m", "papermill",
                *[str(root / a) if a.startswith("notebooks/") else a for a in argv[1:]]]
    elif argv[0] == "python":
        argv = [sys.executable, *argv[1:]]
    return subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
