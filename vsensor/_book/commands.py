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

A ```` ```{command-output} ```` block (:mod:`vsensor._book.sphinxext`) is a bash block whose
commands the book's build runs and shows with what they print, so that the numbers a page
explains are computed, not typed: :func:`page_outputs` runs every such block of a page in
order in one scratch folder and keeps the result in ``$VSENSOR_CACHE/commands/``, keyed on
the blocks and the package's source (a prose-only change reruns nothing). A failing command,
or a line of ours starting ``warning:``, is reported (:func:`output_warnings`): no example
of the book may trip the package's own plausibility checks.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

from vsensor._book.toc import repo_root
from vsensor.testcell.grid import cache_dir

__all__ = ["bash_blocks", "output_blocks", "command_lines", "run_command", "clean_output", "output_warnings",
           "source_version", "page_outputs"]

_BLOCK = re.compile(r"^```bash\n(.*?)^```", flags=re.S | re.M)
_OUTPUT_BLOCK = re.compile(r"^```\{command-output\}\n(.*?)^```", flags=re.S | re.M)
#: What the package prints for a plausibility finding, a doubtful result or a failure.
_WARNING = re.compile(r"(^|: )(warning|error):", flags=re.I)


def bash_blocks(text: str) -> list[str]:
    """The bodies of the ```` ```bash ```` blocks of a Markdown text, in order."""
    return _BLOCK.findall(text)


def output_blocks(text: str) -> list[str]:
    """The bodies of the ```` ```{command-output} ```` blocks of a Markdown text, in order."""
    return _OUTPUT_BLOCK.findall(text)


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


def run_command(cmd: str, cwd: Path, root: Path | None = None, timeout: float = 1800,
                merge: bool = False, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run one documented command in ``cwd``; the finished process (output captured;
    ``merge``: standard error into standard output, in the order printed; ``env``: extra
    environment variables)."""
    root = root or repo_root()
    env = dict(os.environ, **(env or {}),
               PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))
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
    if merge:
        return subprocess.run(argv, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, timeout=timeout)
    return subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def clean_output(text: str) -> str:
    """A command's output as a terminal ends up showing it: of a line a progress bar
    rewrote (carriage returns), its last state; trailing blanks and empty lines dropped."""
    lines = []
    for line in text.replace("\r\n", "\n").split("\n"):
        line = line.rsplit("\r", 1)[-1].rstrip()
        if line.strip():
            lines.append(line)
    return "\n".join(lines)


def output_warnings(text: str) -> list[str]:
    """The lines of a command's output that report a warning or an error."""
    return [line for line in text.replace("\r", "\n").split("\n") if _WARNING.search(line)]


def source_version(root: Path | None = None) -> str:
    """A hash of the package's whole source (every ``vsensor/**/*.py`` of the checkout
    ``root``, default :func:`repo_root`): what a command's output or a notebook's may depend on."""
    root = root or repo_root()
    h = hashlib.sha256()
    for p in sorted((root / "vsensor").rglob("*.py")):
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def page_outputs(blocks: list[str], root: Path | None = None, say=None) -> list[list[dict]]:
    """Run the commands of a page's ```` ```{command-output} ```` blocks in order in one
    scratch folder (as a reader following the page from the repository root does).

    Parameters
    ----------
    blocks : list of str
        The blocks' bodies (:func:`output_blocks`), in the page's order.
    root : Path, optional
        The checkout whose package and notebooks run (default :func:`repo_root`).
    say : callable, optional
        Called with a progress line before each command runs (the build's log).

    Returns
    -------
    list of list of dict
        Per block, per command: ``{"cmd", "returncode", "output"}`` (output cleaned,
        :func:`clean_output`). Read from ``$VSENSOR_CACHE/commands/`` when neither the
        blocks nor the package's source changed; a run with a failing command is not kept.
    """
    root = root or repo_root()
    key = hashlib.sha256(json.dumps([source_version(root), blocks]).encode()).hexdigest()[:32]
    store = cache_dir() / "commands"
    store.mkdir(parents=True, exist_ok=True)
    hit = store / f"{key}.json"
    if hit.exists():
        try:
            return json.loads(hit.read_text())
        except (OSError, ValueError):
            pass
    out, ok = [], True
    with tempfile.TemporaryDirectory(prefix="vsensor-page-") as tmp:
        for block in blocks:
            shown = []
            for cmd in command_lines(block):
                if say:
                    say(f"command-output: {cmd[:100]}")
                # no progress bars on the page (tqdm's own switch): a terminal redraws them in place
                r = run_command(cmd, Path(tmp), root, merge=True, env={"TQDM_DISABLE": "1"})
                shown.append({"cmd": cmd, "returncode": r.returncode, "output": clean_output(r.stdout)})
                ok = ok and r.returncode == 0
            out.append(shown)
    if ok:
        part = hit.with_name(f"{hit.name}.{os.getpid()}.part")
        part.write_text(json.dumps(out))
        part.replace(hit)
    return out
