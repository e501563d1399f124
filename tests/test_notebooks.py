"""Every notebook of the book runs headlessly with papermill (a failing cell fails), has a
papermill ``parameters`` cell, is committed without outputs; then the book builds with
Sphinx warnings as errors from the executed copies."""

from __future__ import annotations

import json

import pytest

from vsensor._book.runner import repo_root, toc_notebooks

ROOT = repo_root()
NOTEBOOKS = toc_notebooks(ROOT)


def test_toc_lists_every_notebook():
    listed = {p.resolve() for p in NOTEBOOKS}
    on_disk = {p.resolve() for p in (ROOT / "notebooks").glob("*.ipynb")}
    assert on_disk, "no notebooks found"
    assert on_disk == listed, f"notebooks not in _toc.yml: {sorted(map(str, on_disk - listed))}"


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_clean_and_parameterised(nb):
    cells = json.loads(nb.read_text())["cells"]
    code = [c for c in cells if c["cell_type"] == "code"]
    tagged = [c for c in code if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(tagged) == 1, f"{nb.name}: needs exactly one cell tagged 'parameters'"
    assert not any(c.get("outputs") for c in code), f"{nb.name}: outputs are committed"
    long = [i for i, c in enumerate(code) if len("".join(c["source"]).splitlines()) > 25]
    assert not long, f"{nb.name}: code cells {long} exceed 25 lines (move code into vsensor)"


@pytest.mark.slow
@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(nb, book):
    out = book.execute(nb)  # once per session (the ``book`` fixture), shared with the build
    executed = json.loads(out.read_text())
    outputs = [o for c in executed["cells"] if c["cell_type"] == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    source = "".join("".join(c["source"]) for c in executed["cells"] if c["cell_type"] == "code")
    if "plt." in source or "plotting." in source:
        # a chapter that plots must show its figures (an inherited Agg backend shows none)
        assert any("image/png" in o.get("data", {}) for o in outputs), f"{nb.name}: no figure rendered"


@pytest.mark.slow
def test_book_builds_without_warnings(book):
    try:
        proc = book.build()  # executes any notebook not run yet; once per session
    except RuntimeError as exc:
        pytest.fail(str(exc))
    log = proc.stdout[-6000:] + proc.stderr[-6000:]
    assert proc.returncode == 0, log
    assert (book.html_dir / "index.html").exists(), log


def test_book_run_executes_each_notebook_once_in_the_background(tmp_path, monkeypatch):
    """BookRun.start: background workers and a waiting caller share the notebooks, each runs
    exactly once, a failure is raised to every caller, and results are the executed copies."""
    import threading
    import time

    from vsensor._book import runner

    calls, lock = [], threading.Lock()

    def fake_execute(nb, out_dir, parameters=None, timeout=1200):
        with lock:
            calls.append((nb.name, threading.current_thread().name))
        time.sleep(0.05)
        if nb.stem == "bad":
            raise ValueError("cell failed")
        out = out_dir / nb.name
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("{}")
        return out

    monkeypatch.setattr(runner, "execute_notebook", fake_execute)
    nbs = []
    for name in ("a", "b", "bad", "c", "d"):
        (tmp_path / f"{name}.ipynb").write_text("{}")
        nbs.append(tmp_path / f"{name}.ipynb")
    run = runner.BookRun(root=tmp_path, executed_dir=tmp_path / "out", build_dir=tmp_path / "build")
    run.start(workers=1, notebooks=nbs)
    assert run.execute(nbs[-1]) == tmp_path / "out" / "d.ipynb"  # taken by the caller if not yet started
    for nb in nbs:
        if nb.stem == "bad":
            for _ in range(2):  # remembered, raised again
                with pytest.raises(ValueError, match="cell failed"):
                    run.execute(nb)
        else:
            assert run.execute(nb).read_text() == "{}"
    names = sorted(n for n, _ in calls)
    assert names == sorted(nb.name for nb in nbs), calls  # each exactly once
    assert any(t.startswith("notebooks-") for _, t in calls), calls  # the worker ran some
    assert set(run.seconds) == {nb.resolve() for nb in nbs}
