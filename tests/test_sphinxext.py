"""The book's Sphinx extension keys jupyter-book's execution cache on the package's source:
the cache is kept while the source is unchanged, cleared (and the pages showing the
package's results read again) when it changes."""

from __future__ import annotations

from types import SimpleNamespace

from vsensor._book import sphinxext
from vsensor._book.commands import source_version


def _app(cache, mode="cache"):
    cfg = SimpleNamespace(execution_mode=mode, execution_cache_path=str(cache))
    return SimpleNamespace(env=SimpleNamespace(mystnb_config=cfg))


def test_execution_cache_is_cleared_when_the_package_changes(tmp_path):
    cache = tmp_path / ".jupyter_cache"
    app = _app(cache)
    sphinxext.key_execution_cache(app)  # a first build: nothing to clear, the stamp written
    assert not app.env.vsensor_source_changed
    assert (cache / sphinxext.STAMP).read_text().strip() == source_version()
    (cache / "global.db").write_text("cached outputs")
    sphinxext.key_execution_cache(app)  # the same source: kept
    assert not app.env.vsensor_source_changed and (cache / "global.db").exists()
    (cache / sphinxext.STAMP).write_text("an older package\n")
    sphinxext.key_execution_cache(app)  # another source: cleared, stamped anew
    assert app.env.vsensor_source_changed and not (cache / "global.db").exists()
    assert (cache / sphinxext.STAMP).read_text().strip() == source_version()
    off = _app(tmp_path / "other", mode="off")
    sphinxext.key_execution_cache(off)  # no execution cache: nothing done
    assert not (tmp_path / "other").exists()


def test_pages_with_the_package_results_are_read_again(tmp_path):
    (tmp_path / "ch2.ipynb").write_text("{}")
    (tmp_path / "rerun.md").write_text("text\n```{command-output}\nvsensor spec\n```\n")
    (tmp_path / "intro.md").write_text("prose only\n")
    env = SimpleNamespace(found_docs={"ch2", "rerun", "intro"}, vsensor_source_changed=True,
                          doc2path=lambda d: str(tmp_path / (d + (".ipynb" if d == "ch2" else ".md"))))
    assert sphinxext.reread_on_source_change(None, env, set(), set(), set()) == ["ch2", "rerun"]
    env.vsensor_source_changed = False
    assert sphinxext.reread_on_source_change(None, env, set(), set(), set()) == []
