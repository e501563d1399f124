"""Execute the book's notebooks with papermill and build the book from the executed copies.

Used by the test suite (``tests/test_notebooks.py``) so that every notebook is executed
once, headlessly, with papermill (a failing cell raises), and the book is then built with
Sphinx warnings as errors from those executed copies instead of executing everything a
second time. ``jupyter-book build .`` (the README's first command) does the same build with
jupyter-book executing the notebooks itself.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import papermill as pm

from vsensor._book.toc import repo_root, toc_files, toc_notebooks

__all__ = ["repo_root", "toc_files", "toc_notebooks", "execute_notebook", "build_book", "BookRun"]


def execute_notebook(path: Path, out_dir: Path, parameters: dict | None = None,
                     timeout: int = 1200) -> Path:
    """Run one notebook with papermill (kernel ``python3``, cwd = its folder); return the
    executed copy's path under ``out_dir`` (same relative path as in the repo).

    Papermill runs in a process of its own: its ``--cwd`` is a ``chdir`` of the process that
    calls it, which — called in a thread of the test session, as :class:`BookRun` does —
    would move the working folder of every test running meanwhile. A failing cell raises
    :class:`papermill.PapermillExecutionError` (its cell and traceback in the message).

    Parameters
    ----------
    path : Path
        The notebook.
    out_dir : Path
        Folder of the executed copies.
    parameters : dict, optional
        Papermill parameters (JSON-representable values).
    timeout : int
        Per-cell execution timeout [s].

    Returns
    -------
    Path
        The executed copy.
    """
    root = repo_root()
    out = out_dir / path.resolve().relative_to(root)
    out.parent.mkdir(parents=True, exist_ok=True)
    # A kernel that inherits a non-inline MPLBACKEND (e.g. Agg from a headless shell)
    # renders no figures at all: let ipykernel choose its inline backend.
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    cmd = [sys.executable, "-m", "papermill", str(path), str(out), "--cwd", str(path.parent), "-k", "python3",
           "--no-progress-bar", "--execution-timeout", str(int(timeout))]
    for k, v in (parameters or {}).items():
        cmd += ["-y", json.dumps({k: v})]  # JSON is YAML: lists, None and numbers as they are
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise pm.PapermillExecutionError(0, 0, "", "NotebookFailed", f"{path.name}: papermill exit {r.returncode}",
                                         (r.stderr or r.stdout)[-6000:].splitlines())
    return out


def build_book(executed_dir: Path, build_dir: Path) -> subprocess.CompletedProcess:
    """Build the book with ``jupyter-book build -W -n --keep-going`` from a staging copy
    in which every notebook is replaced by its executed copy from ``executed_dir`` and
    execution is switched off. Returns the finished process (check ``returncode``)."""
    root = repo_root()
    stage = build_dir / "stage"
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    for name in ("_toc.yml",):
        shutil.copy2(root / name, stage / name)
    config = (root / "_config.yml").read_text()
    config = re.sub(r"execute_notebooks:\s*\S+", "execute_notebooks: \"off\"", config)
    (stage / "_config.yml").write_text(config)
    shutil.copytree(root / "book", stage / "book")
    shutil.copytree(root / "notebooks", stage / "notebooks",
                    ignore=shutil.ignore_patterns(".ipynb_checkpoints", "*.py"))
    for nb in toc_notebooks(root):
        rel = nb.relative_to(root)
        executed = executed_dir / rel
        if not executed.exists():
            raise FileNotFoundError(f"{rel} has not been executed (expected {executed})")
        shutil.copy2(executed, stage / rel)
    exe = Path(sys.executable).parent / "jupyter-book"
    exe = str(exe) if exe.exists() else (shutil.which("jupyter-book") or "jupyter-book")
    cmd = [exe, "build", str(stage), "-W", "-n", "--keep-going", "--path-output", str(build_dir)]
    return subprocess.run(cmd, capture_output=True, text=True)


#: what a papermill run imports on first use (measured: sys.modules before and after a run)
_LAZY_IMPORTS = ("IPython", "jupyter_client", "nbclient", "nbformat", "papermill.engines",
                 "papermill.translators", "ipykernel.kernelspec", "ipykernel.connect", "psutil",
                 "encodings.unicode_escape")


class BookRun:
    """Execute each notebook at most once and build the book at most once.

    The test suite keeps one of these per session (``tests/conftest.py``), so that the
    notebook tests, the build test and the browser test share the same executed copies and
    the same HTML build, whichever runs first. ``execute(nb)`` runs one notebook (a failure
    is remembered and raised again on every later call); ``build()`` executes whatever has
    not run yet, then builds the book from the executed copies (``html_dir`` afterwards).

    ``start(workers=1)`` executes the notebooks in the background, ``workers`` at a time, in
    threads of this process (each papermill run drives its own kernel process), while the
    caller goes on with other work, e.g. the unit tests. ``execute(nb)`` runs a notebook no
    worker has taken yet itself; while one is running elsewhere, it runs the next untaken
    notebook of the queue before it waits, so a waiting caller is never idle. ``stop()`` lets no further notebook
    start (the running ones finish).

    ``reuse_executed=True`` (a developer's shortcut, ``VSENSOR_REUSE_EXECUTED=1`` in the
    tests) keeps an executed copy that is newer than its notebook instead of running it
    again; it does not notice changes in the package itself.
    """

    def __init__(self, root: Path | None = None, executed_dir: Path | None = None,
                 build_dir: Path | None = None, reuse_executed: bool = False):
        self.root = root or repo_root()
        self.executed_dir = executed_dir or self.root / "_build" / "executed"
        self.build_dir = build_dir or self.root / "_build" / "testbook"
        self.reuse_executed = reuse_executed
        self._executed: dict[Path, Path | BaseException] = {}
        self._running: dict[Path, threading.Event] = {}
        self._lock = threading.Lock()
        self._stopped = False
        self._threads: list[threading.Thread] = []
        self._queue: list[Path] = []
        #: wall time [s] of each notebook's execution (0 for a reused copy)
        self.seconds: dict[Path, float] = {}
        self._build: subprocess.CompletedProcess | None = None

    @property
    def html_dir(self) -> Path:
        """The built HTML (``index.html`` inside) of :meth:`build`."""
        return self.build_dir / "_build" / "html"

    def _claim(self, nb: Path) -> bool:
        """Mark ``nb`` as running in the calling thread; False if it is done or running."""
        with self._lock:
            if nb in self._executed or nb in self._running:
                return False
            self._running[nb] = threading.Event()
            return True

    def _run(self, nb: Path) -> None:
        """Execute a claimed notebook and record its result (a path or the exception)."""
        t0 = time.perf_counter()
        result: Path | BaseException = RuntimeError(f"{nb.name}: not run")
        try:
            out = self.executed_dir / nb.relative_to(self.root.resolve())
            if self.reuse_executed and out.exists() and out.stat().st_mtime >= nb.stat().st_mtime:
                result = out
            else:
                result = execute_notebook(nb, self.executed_dir)
        except BaseException as exc:  # noqa: BLE001 - remembered, raised by execute()
            result = exc
        finally:  # whatever happened, nobody waits for this notebook forever
            with self._lock:
                self.seconds[nb] = time.perf_counter() - t0
                self._executed[nb] = result
                self._running.pop(nb).set()

    def start(self, workers: int = 1, notebooks: list[Path] | None = None) -> None:
        """Execute ``notebooks`` (default: the book's, in table-of-contents order) in the
        background, ``workers`` at a time; returns at once."""
        queue = [Path(nb).resolve() for nb in (notebooks or toc_notebooks(self.root))]
        self._queue = queue
        # Modules papermill imports lazily are imported here, in the calling thread: a
        # module half-imported by a worker thread is seen by the caller's code (matplotlib
        # checks sys.modules for IPython) as a partially initialised module.
        for name in _LAZY_IMPORTS:
            try:
                importlib.import_module(name)
            except ImportError:
                pass

        def worker():
            while True:
                with self._lock:
                    if self._stopped:
                        return
                nb = next((nb for nb in queue if self._claim(nb)), None)
                if nb is None:
                    return
                self._run(nb)

        for i in range(max(0, int(workers))):
            t = threading.Thread(target=worker, name=f"notebooks-{i}", daemon=True)
            t.start()
            self._threads.append(t)

    def stop(self) -> None:
        """Start no further background execution (notebooks already running finish)."""
        with self._lock:
            self._stopped = True
            self._queue = []

    def execute(self, nb: Path) -> Path:
        nb = Path(nb).resolve()
        if self._claim(nb):
            self._run(nb)
        while True:
            with self._lock:
                event = self._running.get(nb)
            if event is None:
                break
            # running elsewhere: meanwhile run a notebook that no worker has taken yet
            other = next((q for q in self._queue if self._claim(q)), None)
            if other is None:
                event.wait()
                break
            self._run(other)
        result = self._executed[nb]
        if isinstance(result, BaseException):
            raise result
        return result

    def build(self) -> subprocess.CompletedProcess:
        if self._build is None:
            failed = []
            for nb in toc_notebooks(self.root):
                try:
                    self.execute(nb)
                except Exception as exc:  # noqa: BLE001
                    failed.append(f"{nb.name}: {type(exc).__name__}: {str(exc)[:500]}")
            if failed:
                raise RuntimeError("notebooks failed to execute, no book built:\n" + "\n".join(failed))
            self._build = build_book(self.executed_dir, self.build_dir)
        return self._build
