"""Check the rendered book in a real browser: headless Chromium driven by Playwright.

Every page is served from a throwaway HTTP server on 127.0.0.1, opened at a 1280-pixel
wide window and checked as a reader would see it:

* no console errors, uncaught page errors, failed requests or HTTP errors;
* every ``<img>`` loaded, with a non-zero natural size;
* math rendered: every Sphinx math element holds MathJax's output, no raw ``\\(…\\)``,
  ``\\[…\\]`` or ``$…$`` left in the text;
* no error or traceback output cell, no "Traceback" anywhere;
* no Markdown table left as text (``| a | b |`` or a ``|---|`` row outside code);
* nothing wider than the content column: no table, no display equation (with its
  number), no code or command block and no cell output (each element's ``scrollWidth``
  against its ``clientWidth``, and its right edge against the column's).

A full-page screenshot of each page is saved.

``python -m vsensor._book.bookcheck _build/html`` checks the README's build of the book; the
test suite's ``tests/test_browser.py`` checks the build it makes itself. Needs the
``playwright`` package (its Python driver only: no browser is downloaded) and a Chromium
executable, ``/usr/bin/chromium`` by default (Debian's ``chromium``) or ``$VSENSOR_CHROMIUM``.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import os
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from vsensor._book.toc import repo_root, toc_files

__all__ = ["CHROMIUM", "CHROMIUM_FLAGS", "WIDTH", "PageReport", "BookBrowser",
           "unavailable_reason", "serve", "main"]

CHROMIUM = os.environ.get("VSENSOR_CHROMIUM", "/usr/bin/chromium")
#: The flags this machine's Chromium needs: no sandbox as root, no GPU, and none of the
#: background connections that a closed network refuses.
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
WIDTH, HEIGHT = 1280, 900

# The in-page checks, run after the load. Returns plain data for PageReport.
_CHECK_JS = r"""
async () => {
  const sleep = ms => new Promise(r => setTimeout(r, ms));
  const out = {};
  // images: load lazy ones too, wait (bounded) until every image settled
  for (const img of document.images) img.loading = 'eager';
  await Promise.race([
    Promise.all([...document.images].map(i => i.complete ? null
        : new Promise(r => { i.addEventListener('load', r); i.addEventListener('error', r); }))),
    sleep(15000)]);
  out.images = document.images.length;
  out.badImages = [...document.images]
      .filter(i => !(i.complete && i.naturalWidth > 0 && i.naturalHeight > 0))
      .map(i => i.getAttribute('src') || '(no src)');
  // math: wait for MathJax's first typeset, then look for math it did not render
  const math = [...document.querySelectorAll('span.math, div.math')];
  out.math = math.length;
  if (math.length) {
    const t0 = Date.now();
    while (!(window.MathJax && MathJax.startup && MathJax.startup.promise) && Date.now() - t0 < 15000)
      await sleep(100);
    if (window.MathJax && MathJax.startup && MathJax.startup.promise)
      await Promise.race([MathJax.startup.promise, sleep(30000)]);
  }
  out.mathjax = (window.MathJax && MathJax.version) || null;
  out.mathRendered = document.querySelectorAll('mjx-container').length;
  out.unrenderedMath = math.filter(e => !e.querySelector('mjx-container'))
      .map(e => e.textContent.trim().slice(0, 80));
  // text outside code, math and scripts, grouped by its block element
  const skip = 'pre, code, script, style, textarea, mjx-container, .math, .highlight, .MathJax';
  const blocks = new Map();
  const root = document.querySelector('article') || document.body;
  const walker = document.createTreeWalker(root, NodeFilter.SHOW_TEXT);
  for (let n = walker.nextNode(); n; n = walker.nextNode()) {
    const el = n.parentElement;
    if (!el || el.closest(skip)) continue;
    const block = el.closest('p, li, td, th, dt, dd, h1, h2, h3, h4, h5, h6, caption, figcaption, div') || root;
    blocks.set(block, (blocks.get(block) || '') + n.textContent);
  }
  const rawMath = /\\\(|\\\)|\\\[|\\\]|\\begin\{|\$\$|\$[^\s$][^$]*?\$/;
  const pipeRow = /\|\s*:?[-\u2013\u2014]+:?\s*\||\|\s[^|\n]+\s\|\s[^|\n]+\s\|/;
  out.rawMath = [], out.pipeTables = [];
  for (const text of blocks.values()) {
    const t = text.replace(/\s+/g, ' ').trim();
    if (rawMath.test(t)) out.rawMath.push(t.slice(0, 160));
    if (pipeRow.test(t)) out.pipeTables.push(t.slice(0, 160));
  }
  // error output cells and tracebacks
  out.errorCells = [...document.querySelectorAll('.output.error, .output.traceback, .output_error')]
      .map(e => e.textContent.trim().slice(0, 200));
  const stderr = [...document.querySelectorAll('.output.stderr')].map(e => e.textContent.trim());
  out.stderrErrors = stderr.filter(t => /Traceback|Error\b|Exception\b|\bename\b/.test(t)).map(t => t.slice(0, 200));
  out.stderrNotes = stderr.filter(t => /Warning/.test(t)).map(t => t.slice(0, 200));
  out.traceback = document.body.innerText.includes('Traceback (most recent call last)');
  // widths: the content column against every table (and, as notes, output <pre>)
  const col = document.querySelector('article.bd-article') || document.querySelector('main') || document.body;
  const cs = getComputedStyle(col);
  const colWidth = col.clientWidth - parseFloat(cs.paddingLeft) - parseFloat(cs.paddingRight);
  const colRight = col.getBoundingClientRect().left + parseFloat(cs.paddingLeft) + colWidth;
  out.columnWidth = Math.round(colWidth);
  const label = el => {
    const cap = el.querySelector('caption');
    const head = el.querySelector('th, td');
    return ((cap && cap.textContent) || (head && head.textContent) || el.textContent).trim().slice(0, 60);
  };
  out.tables = document.querySelectorAll('article table').length;
  out.wideTables = [...document.querySelectorAll('article table')]
      .map(t => [t, Math.max(t.getBoundingClientRect().width, t.scrollWidth), t.getBoundingClientRect().right])
      .filter(([t, w, right]) => w > colWidth + 1 || right > colRight + 1)
      .map(([t, w]) => `${Math.round(w)} px > ${Math.round(colWidth)} px: ${label(t)}`);
  // everything else that must fit the column: display equations (MathJax's container, its
  // rendered math, the Sphinx block holding it with its number), code and command blocks,
  // cell outputs. Wider content scrolls sideways or is cut: the reader does not see it whole.
  const first = el => el.textContent.trim().split('\n')[0].slice(0, 60);
  // (scrollWidth counts overflowing descendants; their own boxes are not measured: a
  // wrapped line's hanging spaces reach past the edge without hiding anything)
  const wide = (sel, text) => [...document.querySelectorAll(sel)]
      .map(e => [e, Math.max(e.scrollWidth - e.clientWidth, 0), e.getBoundingClientRect().right - colRight])
      .filter(([e, over, right]) => over > 1 || right > 1)
      .map(([e, over, right]) => `${text(e)} (${Math.round(Math.max(over, right))} px too wide)`);
  const eqLabel = e => {
    const block = e.closest('div.math') || e;
    const no = block.querySelector('.eqno');
    const mj = block.querySelector('mjx-container') || e;
    return (no ? no.textContent.replace('#', '').trim() + ' ' : '') +
        (mj.getAttribute('aria-label') || mj.textContent).trim().slice(0, 50);
  };
  // (MathJax's display container scrolls by itself, overflow-x auto: the block around it
  // never sees the overflow, so both are measured)
  out.wideMath = [...new Set(wide('article div.math, article mjx-container[display="true"]', eqLabel))];
  out.wideCode = wide('article div.highlight pre, article pre.literal-block', first);
  out.wideOutput = wide('article .cell_output pre, article .output pre', first);
  return out;
}
"""


@dataclass
class PageReport:
    """What one page showed. ``problems`` fail the page; ``notes`` are only reported."""

    page: str
    url: str
    seconds: float = 0.0
    screenshot: Path | None = None
    facts: dict = field(default_factory=dict)
    console_errors: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    def summary(self) -> str:
        f = self.facts
        head = (f"{self.page}: {len(self.problems)} problem(s), {f.get('images', 0)} images, "
                f"{f.get('tables', 0)} tables, {f.get('math', 0)} math elements "
                f"(MathJax {f.get('mathjax')}), {self.seconds:.1f} s")
        lines = [head] + [f"  PROBLEM {p}" for p in self.problems] + [f"  note    {n}" for n in self.notes]
        return "\n".join(lines)


def unavailable_reason(executable: str = CHROMIUM) -> str | None:
    """Why the browser check cannot run here (None if it can)."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the Python package playwright is not installed (pip install -e '.[test]')"
    if not Path(executable).exists():
        return f"no Chromium at {executable} (apt-get install chromium, or set VSENSOR_CHROMIUM)"
    return None


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):  # noqa: D401 - keep the test output clean
        pass

    def do_GET(self):
        # Chromium asks every site for /favicon.ico on its own; the book has none, and a
        # 404 for it is no fault of a page.
        if self.path == "/favicon.ico" and not (Path(self.directory) / "favicon.ico").exists():
            self.send_response(204)
            self.end_headers()
            return
        super().do_GET()


@dataclass
class _Server:
    httpd: http.server.ThreadingHTTPServer
    thread: threading.Thread

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/"

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


def serve(directory: Path) -> _Server:
    """A throwaway static HTTP server for ``directory`` on 127.0.0.1 (a free port)."""
    handler = functools.partial(_QuietHandler, directory=str(directory))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, name="book-http", daemon=True)
    thread.start()
    return _Server(httpd, thread)


class BookBrowser:
    """Headless Chromium on served HTML folders. Use as a context manager::

        with BookBrowser(html_dir, screenshots=Path("_build/screenshots")) as b:
            report = b.check("notebooks/ch2_engine_torque")

    ``check(page, html_dir=...)`` checks a page of another folder (served on its own port).
    """

    def __init__(self, html_dir: Path | None = None, screenshots: Path | None = None,
                 executable: str = CHROMIUM, timeout_ms: int = 60_000):
        self.html_dir = Path(html_dir) if html_dir else None
        self.screenshots = Path(screenshots) if screenshots else None
        self.executable = executable
        self.timeout_ms = timeout_ms
        self._servers: dict[Path, _Server] = {}

    def __enter__(self) -> "BookBrowser":
        from playwright.sync_api import sync_playwright

        self._profile = tempfile.TemporaryDirectory(prefix="vsensor-chromium-")
        self._pw = sync_playwright().start()
        try:
            self._context = self._pw.chromium.launch_persistent_context(
                self._profile.name, executable_path=self.executable, headless=True,
                args=CHROMIUM_FLAGS, viewport={"width": WIDTH, "height": HEIGHT},
                service_workers="block")
        except Exception:
            self._pw.stop()
            self._profile.cleanup()
            raise
        self._context.set_default_timeout(self.timeout_ms)
        return self

    def __exit__(self, *exc) -> None:
        try:
            self._context.close()
        finally:
            self._pw.stop()
            for server in self._servers.values():
                server.close()
            self._servers.clear()
            self._profile.cleanup()

    def base_url(self, html_dir: Path | None = None) -> str:
        """The served address of ``html_dir`` (default: the book's folder)."""
        folder = Path(html_dir or self.html_dir).resolve()
        if folder not in self._servers:
            self._servers[folder] = serve(folder)
        return self._servers[folder].url

    def check(self, page: str, html_dir: Path | None = None, screenshots: Path | None = None) -> PageReport:
        """Open ``page`` (a path without ``.html``, as in ``_toc.yml``) and check it."""
        folder = Path(html_dir or self.html_dir)
        shots = Path(screenshots) if screenshots else self.screenshots
        rel = page if page.endswith(".html") else f"{page}.html"
        report = PageReport(page=page, url=self.base_url(folder) + rel)
        if not (folder / rel).exists():
            report.problems.append(f"page not built: {rel}")
            return report
        t0 = time.perf_counter()
        tab = self._context.new_page()
        errors = report.console_errors
        tab.on("console", lambda m: errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
        tab.on("pageerror", lambda e: errors.append(f"page error: {e}"))
        tab.on("requestfailed", lambda r: errors.append(f"request failed: {r.url} ({r.failure})"))
        tab.on("response", lambda r: errors.append(f"HTTP {r.status}: {r.url}") if r.status >= 400 else None)
        try:
            tab.goto(report.url, wait_until="load")
            try:
                tab.wait_for_load_state("networkidle", timeout=15_000)
            except Exception:  # noqa: BLE001 - a page that keeps loading is reported below
                report.notes.append("network not idle after 15 s")
            facts = tab.evaluate(_CHECK_JS)
            if shots:
                shots.mkdir(parents=True, exist_ok=True)
                report.screenshot = shots / f"{Path(page).name}.png"
                tab.screenshot(path=str(report.screenshot), full_page=True)
        finally:
            tab.close()
        report.seconds = time.perf_counter() - t0
        report.facts = facts
        _judge(report)
        return report


def _judge(report: PageReport) -> None:
    f, p = report.facts, report.problems
    p += report.console_errors
    p += [f"image not loaded or zero-sized: {src}" for src in f["badImages"]]
    if f["math"] and not f["mathjax"]:
        p.append(f"MathJax did not load: {f['math']} math elements stay raw")
    p += [f"math not rendered: {t}" for t in f["unrenderedMath"]]
    p += [f"raw math in the text: {t}" for t in f["rawMath"]]
    p += [f"Markdown table rendered as text: {t}" for t in f["pipeTables"]]
    p += [f"error output: {t}" for t in f["errorCells"] + f["stderrErrors"]]
    if f["traceback"] and not (f["errorCells"] or f["stderrErrors"]):
        p.append("a traceback is shown on the page")
    p += [f"table wider than the content column: {t}" for t in f["wideTables"]]
    p += [f"equation wider than the content column: {t}" for t in f["wideMath"]]
    p += [f"code block wider than the content column: {t}" for t in f["wideCode"]]
    p += [f"output wider than the content column: {t}" for t in f["wideOutput"]]
    report.notes += [f"warning output: {t}" for t in f["stderrNotes"]]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vsensor._book.bookcheck", description=__doc__.split("\n")[0])
    ap.add_argument("html_dir", nargs="?", default="_build/html", help="the built book (default _build/html)")
    ap.add_argument("--screenshots", default="_build/screenshots", help="folder for one PNG per page")
    ap.add_argument("--page", action="append", dest="pages",
                    help="a page as named in _toc.yml (repeatable; default: every page)")
    args = ap.parse_args(argv)
    reason = unavailable_reason()
    if reason:
        print(f"cannot check the book: {reason}", file=sys.stderr)
        return 2
    pages = args.pages or toc_files(repo_root())
    failed = 0
    with BookBrowser(Path(args.html_dir), Path(args.screenshots)) as browser:
        for page in pages:
            report = browser.check(page)
            failed += bool(report.problems)
            print(report.summary())
    print(f"{len(pages) - failed} of {len(pages)} pages passed; screenshots in {args.screenshots}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
