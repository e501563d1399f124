"""Shared fixtures. ``synthetic_grid`` makes sure the 36 synthetic working points exist in
the cache (generated once per machine and cache key, in parallel, with a progress bar).
``book`` executes every notebook once and builds the book once per session, for the
notebook tests and the browser test alike; ``book_html`` is that build's HTML folder.

When the notebook tests are selected, the grid is made first and the notebooks are then
executed in the background (``VSENSOR_BOOK_WORKERS``, default 1, at a time; 0 = only when a
test asks) while the unit tests run: on two cores the two overlap. The tests that use the
book run after all others, the browser tests last; each waits for its notebook."""

from __future__ import annotations

import inspect
import os
from pathlib import Path

import matplotlib
import pytest

# Headless plotting in the test process only. MPLBACKEND is deliberately NOT set in the
# environment: notebook kernels inherit it and would then draw no inline figures.
matplotlib.use("Agg")


_GRID: list = []


def _ensure_grid() -> list:
    if not _GRID:
        from vsensor.testcell.grid import simulate_grid

        _GRID.extend(simulate_grid(out_dir=None, workers=2))
    return list(_GRID)


@pytest.fixture(scope="session")
def synthetic_grid():
    """Paths of the 36 cached synthetic working points (bench files), generated if needed."""
    return _ensure_grid()


#: Calls that run the synthetic test cell (or read its cached grid, generating it if needed).
_TESTCELL_CALLS = ("simulate_working_point(", "bench_path(", "simulate_grid(", "cached_working_point(")


def _runs_test_cell(item) -> bool:
    if "synthetic_grid" in getattr(item, "fixturenames", ()):
        return True
    funcs = [getattr(item, "function", None)]
    fixdefs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {}) or {}
    funcs += [d.func for defs in fixdefs.values() for d in defs if d.baseid]  # the tests' own fixtures
    for f in funcs:
        try:
            src = inspect.getsource(f)
        except (OSError, TypeError):
            continue
        if any(c in src for c in _TESTCELL_CALLS):
            return True
    return False


def pytest_collection_modifyitems(config, items):
    """Every test that runs the test cell or reads its grid (directly or through one of the
    tests' own fixtures) is marked ``slow``: ``pytest -m "not slow"`` is the quick suite.
    The browser tests of the rendered book run last: they need the book that the notebook
    tests build, and a failing notebook should be reported first."""
    for item in items:
        if _runs_test_cell(item):
            item.add_marker(pytest.mark.slow)
    items.sort(key=_order)


def _order(item) -> int:
    """0: unit tests, 1: tests of the executed notebooks and the build, 2: browser tests."""
    if Path(str(item.fspath)).name == "test_browser.py":
        return 2
    return 1 if "book" in getattr(item, "fixturenames", ()) else 0


def _book_run(config):
    from vsensor._book.runner import BookRun

    run = getattr(config, "_vsensor_book", None)
    if run is None:
        run = BookRun(reuse_executed=os.environ.get("VSENSOR_REUSE_EXECUTED") == "1")
        config._vsensor_book = run
    return run


def pytest_collection_finish(session):
    """Selected notebook tests: make the grid (once, so that no two processes simulate the
    same point), then execute the notebooks in the background during the unit tests."""
    if session.config.option.collectonly:
        return
    users = [item for item in session.items if "book" in getattr(item, "fixturenames", ())]
    if not users:
        return
    params = [getattr(getattr(item, "callspec", None), "params", {}) for item in users]
    notebooks = None if any("nb" not in p for p in params) else [p["nb"] for p in params]  # None: all
    workers = int(os.environ.get("VSENSOR_BOOK_WORKERS", "1"))
    if workers <= 0:
        return
    # the kernels run beside the unit tests on few cores: one BLAS thread each
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    _ensure_grid()
    _book_run(session.config).start(workers=workers, notebooks=notebooks)


def pytest_sessionfinish(session):
    run = getattr(session.config, "_vsensor_book", None)
    if run is not None:
        run.stop()  # e.g. after -x: start no further notebook


def pytest_terminal_summary(terminalreporter, config):
    run = getattr(config, "_vsensor_book", None)
    if run is not None and run.seconds:
        times = ", ".join(f"{nb.stem} {s:.0f} s" for nb, s in run.seconds.items())
        terminalreporter.write_line(f"notebook execution times: {times}")


@pytest.fixture(scope="session")
def book(synthetic_grid, request):
    """One :class:`vsensor._book.runner.BookRun` per session: every notebook is executed once and
    the book is built once, whichever test asks first (possibly already running in the
    background). ``VSENSOR_REUSE_EXECUTED=1`` keeps executed copies newer than their
    notebooks (a developer's shortcut, not for CI)."""
    return _book_run(request.config)


@pytest.fixture(scope="session")
def book_html(request) -> Path:
    """The HTML folder of the book built in this session (built here if no test has yet).
    ``VSENSOR_BOOK_HTML=/path/to/_build/html`` checks an existing build instead, e.g. the
    README's ``jupyter-book build .`` output."""
    given = os.environ.get("VSENSOR_BOOK_HTML")
    if given:
        path = Path(given)
        if not (path / "index.html").exists():
            pytest.fail(f"VSENSOR_BOOK_HTML={given} holds no index.html")
        return path
    run = request.getfixturevalue("book")
    try:
        proc = run.build()
    except RuntimeError as exc:
        pytest.fail(str(exc))
    if proc.returncode != 0:
        pytest.fail("the book did not build with warnings as errors:\n" + proc.stderr[-3000:])
    return run.html_dir
