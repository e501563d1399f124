"""The book's accuracy maps (:mod:`vsensor._book.mapcache`): computed one working point at a
time in worker processes, in the order of the paths, kept on disk and read back while
nothing they depend on changes, recomputed when an option does; a progress line per point."""

from __future__ import annotations

import os
from pathlib import Path

from vsensor._book import mapcache


def fake_map(paths, progress=False, scale=1.0):
    """A map function: one row per path, and the process that computed it."""
    return [{"name": Path(p).name, "value": scale * len(Path(p).name), "pid": os.getpid()} for p in paths]


def test_cached_map_computes_in_workers_and_reads_back(tmp_path, monkeypatch):
    monkeypatch.setenv("VSENSOR_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("VSENSOR_BOOK_MAP_WORKERS", "2")
    lines = []
    monkeypatch.setattr(mapcache, "say", lines.append)
    paths = []
    for name in ("a.npz", "bb.npz", "ccc.npz"):
        (tmp_path / name).write_bytes(b"bench")
        paths.append(tmp_path / name)
    rows = mapcache.cached_map(fake_map, paths, name="fake", scale=2.0)
    assert [r["name"] for r in rows] == ["a.npz", "bb.npz", "ccc.npz"]  # the order of the paths
    assert [r["value"] for r in rows] == [10.0, 12.0, 14.0]
    assert all(r["pid"] != os.getpid() for r in rows)  # computed in the worker processes
    assert sum("computed" in line for line in lines) == 3 and "0 from the cache" in lines[-1]
    lines.clear()
    again = mapcache.cached_map(fake_map, paths, name="fake", scale=2.0)
    assert again == rows and "3 from the cache" in lines[-1]
    other = mapcache.cached_map(fake_map, paths[:1], name="fake", scale=3.0)  # another option: computed
    assert other[0]["value"] == 15.0 and "0 from the cache" in lines[-1]
    monkeypatch.setenv("VSENSOR_BOOK_MAP_WORKERS", "1")
    (tmp_path / "dddd.npz").write_bytes(b"bench")
    serial = mapcache.cached_map(fake_map, [tmp_path / "dddd.npz"], name="fake", scale=2.0)
    assert serial[0]["pid"] == os.getpid()  # one worker: in this process


def test_progress_lines_reach_the_terminal_not_the_notebook():
    """In a Jupyter kernel a progress line goes to the builder's terminal (the kernel's
    inherited standard error, here a pipe as under jupyter-book) and is not one of the
    cell's outputs, so the book never shows it (a plain write to ``sys.__stderr__`` is)."""
    import json
    import subprocess
    import sys

    from vsensor._book.toc import repo_root

    cell = (f"import sys; sys.path.insert(0, {str(repo_root())!r})\n"
            "from vsensor._book import progress\n"
            "for k in progress.each([(800, 0.5), (1900, 1.0)], 'ch0 test step'): pass\n"
            "import time; time.sleep(1.0)  # what reaches descriptor 2 is forwarded to the notebook meanwhile\n"
            "print('cell done')")
    builder = ("import json, sys, nbformat\nfrom nbclient import NotebookClient\n"
               "nb = nbformat.v4.new_notebook(); nb.cells.append(nbformat.v4.new_code_cell(sys.argv[1]))\n"
               "NotebookClient(nb, timeout=120, kernel_name='python3').execute()\n"
               "print(json.dumps([o.get('text', '') for o in nb.cells[0].outputs]))")
    # (ipykernel watches descriptor 2 only outside pytest: the kernel must not see the test's marker)
    env = {k: v for k, v in os.environ.items() if k != "PYTEST_CURRENT_TEST"}
    r = subprocess.run([sys.executable, "-c", builder, cell], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1]) == ["cell done\n"]
    assert "ch0 test step: point 2/2, 1900 RPM 100 %" in r.stderr and "ch0 test step: 2 points" in r.stderr
