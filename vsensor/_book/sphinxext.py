"""A small Sphinx extension for the book (``sphinx.extra_extensions`` in ``_config.yml``).

* Every page loads each script once: sphinx-thebe (which Jupyter Book always loads)
  registers its inline configuration script twice under Sphinx 7, so every page declared
  ``const THEBE_JS_URL`` twice and threw a SyntaxError in the reader's console.
* Tables fit the content column: inline code in a table cell (long channel names such as
  ``optical_first_edge_deg``) may wrap after an underscore, a dot or a slash (``<wbr>``
  inserted there, and ``_static/vsensor-book.css``, written by this extension, lets the
  code wrap), so that a table is never wider than the page.
* The intro page's overview figure (the data path, :func:`vsensor.plotting.data_path_diagram`)
  is drawn when the build starts, into ``book/_generated/data_path.svg`` of the source.
"""

from __future__ import annotations

import re
from pathlib import Path

from vsensor.plotting import data_path_diagram

__all__ = ["setup", "BOOK_CSS"]

#: The book's own style sheet, added to every page.
BOOK_CSS = """\
/* vsensor book (vsensor/_book/sphinxext.py) */
/* tables fit the column: inline code in a cell wraps at the <wbr> after _ . / */
article table code, article table code span.pre {
  white-space: normal;
}
"""
CSS_NAME = "vsensor-book.css"


def _script_key(js) -> tuple:
    attributes = getattr(js, "attributes", None) or {}
    return (str(getattr(js, "filename", js) or ""), tuple(sorted((k, str(v)) for k, v in attributes.items())))


def dedupe_scripts(app, pagename, templatename, context, doctree) -> None:
    """Drop repeated entries (same file, or same inline body, same attributes) from the
    page's ``script_files``, keeping the first."""
    files = context.get("script_files")
    if not files:
        return
    seen, kept = set(), []
    for js in files:
        key = _script_key(js)
        if key not in seen:
            seen.add(key)
            kept.append(js)
    context["script_files"] = kept


_TABLE = re.compile(r"<table\b.*?</table>", re.S)
_PRE = re.compile(r'(<span class="pre">)([^<]*)(</span>)')


def _breakable(match: re.Match) -> str:
    text = re.sub(r"([_./])(?=[^_./])", r"\1<wbr>", match.group(2))
    return match.group(1) + text + match.group(3)


def table_code_breaks(app, pagename, templatename, context, doctree) -> None:
    """Let inline code inside tables wrap after ``_``, ``.`` and ``/``."""
    body = context.get("body")
    if body and "<table" in body:
        context["body"] = _TABLE.sub(lambda t: _PRE.sub(_breakable, t.group(0)), body)


def write_css(app, exc) -> None:
    if exc is None and app.builder.format == "html":
        static = Path(app.outdir) / "_static"
        static.mkdir(parents=True, exist_ok=True)
        (static / CSS_NAME).write_text(BOOK_CSS)


def draw_overview(app) -> None:
    """Draw the intro page's data-path figure into ``<srcdir>/book/_generated/``."""
    out = Path(app.srcdir) / "book" / "_generated" / "data_path.svg"
    out.parent.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.rc_context({"svg.hashsalt": "vsensor", "font.size": 12}):
        fig, ax = plt.subplots(figsize=(11, 4.6))
        data_path_diagram(ax)
        fig.tight_layout()
        fig.savefig(out, format="svg", metadata={"Date": None})
        plt.close(fig)


def setup(app):
    app.connect("builder-inited", draw_overview)
    app.connect("html-page-context", dedupe_scripts, priority=900)
    app.connect("html-page-context", table_code_breaks, priority=900)
    app.add_css_file(CSS_NAME)
    app.connect("build-finished", write_css)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
