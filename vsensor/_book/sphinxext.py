"""A small Sphinx extension for the book (``sphinx.extra_extensions`` in ``_config.yml``).

* Every page loads each script once: sphinx-thebe (which Jupyter Book always loads)
  registers its inline configuration script twice under Sphinx 7, so every page declared
  ``const THEBE_JS_URL`` twice and threw a SyntaxError in the reader's console.
* Pages read whole (``_static/vsensor-book.css``): commands, code and outputs wrap at the
  column (a display equation too wide for it is written over several lines instead).
* Tables fit the content column: inline code in a table cell (long channel names such as
  ``optical_first_edge_deg``) may wrap after an underscore, a dot or a slash (``<wbr>``
  inserted there, and ``_static/vsensor-book.css``, written by this extension, lets the
  code wrap), so that a table is never wider than the page.
* ```` ```{command-output} ```` blocks: the commands are run when the page is read and
  shown with what they print (:func:`vsensor._book.commands.page_outputs`, cached on disk);
  a failing command or a ``warning:`` line in an example is a build warning (``-W``: an error).
* The execution cache is keyed on the package too: jupyter-book's cache
  (``execute_notebooks: cache``) executes a notebook again only when its code cells
  change; :func:`key_execution_cache` clears it when the package's source changed since
  the cached outputs were made (a stamp beside the cache), and :func:`reread_on_source_change`
  has Sphinx read those pages again, so no chapter shows outputs of an older ``vsensor``.
* The intro page's overview figure (the data path, :func:`vsensor.plotting.data_path_diagram`)
  is drawn when the build starts, into ``book/_generated/data_path.svg`` of the source.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from docutils import nodes
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

from vsensor._book.commands import command_lines, output_blocks, output_warnings, page_outputs, source_version
from vsensor.plotting import data_path_diagram

__all__ = ["setup", "BOOK_CSS", "CommandOutput", "key_execution_cache", "reread_on_source_change", "STAMP"]

#: The file beside jupyter-book's execution cache that names the package source its outputs came from.
STAMP = "vsensor-source.sha256"

LOG = logging.getLogger(__name__)

#: The book's own style sheet, added to every page.
BOOK_CSS = """\
/* vsensor book (vsensor/_book/sphinxext.py) */
/* tables fit the column: inline code in a cell wraps at the <wbr> after _ . / */
article table code, article table code span.pre {
  white-space: normal;
}
/* a long word in a cell (a parameter name, a tuple of values) breaks rather than widen the
   table past the column */
article table td, article table th {
  overflow-wrap: anywhere;
}
/* commands, code and cell outputs wrap at the column instead of running past it (a copied
   command is still one line: the wrap is only how it is shown) */
article div.highlight pre, article .cell_output pre, article .output pre, article pre.literal-block {
  white-space: pre-wrap;
  overflow-wrap: anywhere;
}
/* a command's printed tables (about 100 characters wide) keep their columns in the column */
article div.command-output pre {
  font-size: 0.8em;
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


def key_execution_cache(app) -> None:
    """Clear myst-nb's execution cache when the package's source differs from the one its
    outputs were made with (:data:`STAMP` in the cache folder; no stamp: cleared too), and
    stamp it with the current source (:func:`vsensor._book.commands.source_version`)."""
    cfg = getattr(app.env, "mystnb_config", None)
    if cfg is None or cfg.execution_mode != "cache" or not cfg.execution_cache_path:
        return
    cache = Path(cfg.execution_cache_path)
    now = source_version()
    stamp = cache / STAMP
    old = stamp.read_text().strip() if stamp.exists() else None
    app.env.vsensor_source_changed = cache.exists() and old != now
    if app.env.vsensor_source_changed:
        LOG.info("vsensor's source changed since the notebooks' outputs were cached (%s -> %s): "
                 "every notebook is executed again", (old or "unstamped")[:12], now[:12])
        shutil.rmtree(cache)
    cache.mkdir(parents=True, exist_ok=True)
    stamp.write_text(now + "\n")


def reread_on_source_change(app, env, added, changed, removed) -> list[str]:
    """After :func:`key_execution_cache` cleared the cache, the pages that show the
    package's results are read again although their files did not change: every notebook
    and every page with a ``{command-output}`` block (Sphinx would otherwise keep their
    pages from its own saved environment)."""
    if not getattr(env, "vsensor_source_changed", False):
        return []
    pages = []
    for doc in sorted(env.found_docs):
        path = Path(env.doc2path(doc))
        if path.suffix == ".ipynb" or (path.suffix == ".md" and "```{command-output}" in path.read_text("utf-8")):
            pages.append(doc)
    return pages


class CommandOutput(SphinxDirective):
    """```` ```{command-output} ````: shell commands, one a line, shown after a ``$`` prompt
    with the output they print (run in the page's scratch folder, in the page's order)."""

    has_content = True

    def run(self):
        data = self.env.temp_data  # per page being read
        docname = self.env.docname
        if "vsensor_outputs" not in data:
            text = Path(self.env.doc2path(docname)).read_text(encoding="utf-8")
            data["vsensor_outputs"] = page_outputs(output_blocks(text), say=lambda line: LOG.info(line))
            data["vsensor_output_index"] = 0
        i = data["vsensor_output_index"]
        data["vsensor_output_index"] = i + 1
        runs = data["vsensor_outputs"][i] if i < len(data["vsensor_outputs"]) else []
        where = (docname, self.lineno)
        if [r["cmd"] for r in runs] != command_lines("\n".join(self.content)):
            LOG.warning("command-output block %d: its commands were not run (block not found in the page)", i + 1,
                        location=where)
        shown = []
        for r in runs:
            shown += [f"$ {r['cmd']}", r["output"]] if r["output"] else [f"$ {r['cmd']}"]
            if r["returncode"]:
                LOG.warning("`%s` failed (exit status %d): %s", r["cmd"], r["returncode"], r["output"][-500:],
                            location=where)
            for line in output_warnings(r["output"]):
                LOG.warning("the example `%s` warns: %s", r["cmd"][:80], line[:300], location=where)
        text = "\n".join(shown)
        block = nodes.literal_block(text, text, language="console")
        block["classes"].append("command-output")
        return [block]


def setup(app):
    app.add_directive("command-output", CommandOutput)
    app.connect("builder-inited", draw_overview)
    app.connect("builder-inited", key_execution_cache, priority=900)  # after myst-nb set its cache path
    app.connect("env-get-outdated", reread_on_source_change)
    app.connect("html-page-context", dedupe_scripts, priority=900)
    app.connect("html-page-context", table_code_breaks, priority=900)
    app.add_css_file(CSS_NAME)
    app.connect("build-finished", write_css)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
