"""The rendered book in a real browser: every page of the book built by the test session
(the ``book_html`` fixture: the same build as ``test_notebooks.py``, made once) is opened in
headless Chromium at a 1280-pixel wide window and checked as a reader would see it — see
:mod:`vsensor._book.bookcheck` for the checks. A full-page screenshot of each page is saved in
``_build/screenshots/``.

Needs Playwright's Python package and Debian's ``chromium`` (``.ci/run`` installs both).
Without them the tests are skipped locally, but fail in CI (``CI=true``)."""

from __future__ import annotations

import os

import pytest

from vsensor._book.runner import repo_root, toc_files
from vsensor._book.bookcheck import WIDTH, BookBrowser, unavailable_reason

ROOT = repo_root()
PAGES = toc_files(ROOT)
SCREENSHOTS = ROOT / "_build" / "screenshots"
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def _require_browser():
    reason = unavailable_reason()
    if reason:
        if IN_CI:
            pytest.fail(f"CI must run the browser test: {reason}")
        pytest.skip(reason)


@pytest.fixture(scope="session")
def chromium():
    """One headless Chromium for the session (Playwright's sync API allows one at a time)."""
    _require_browser()
    with BookBrowser(screenshots=SCREENSHOTS) as b:
        yield b


@pytest.fixture(scope="session")
def browser(chromium, request):
    # the browser is checked first: where none exists, skip before the (long) book build
    chromium.html_dir = request.getfixturevalue("book_html")
    return chromium


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES)
def test_page_renders_cleanly(page, browser):
    report = browser.check(page)
    print(report.summary())
    assert report.screenshot and report.screenshot.stat().st_size > 0
    assert not report.problems, report.summary()


def test_checker_catches_a_broken_page(chromium, tmp_path):
    """The checks bite: a page with each fault the book has had or could have (the wide
    equation as MathJax renders one: its container scrolls, the block around it does not)."""
    (tmp_path / "bad.html").write_text(f"""<!DOCTYPE html><html><head><meta charset="utf-8">
<style>article {{ width: 600px; }}</style></head><body><article class="bd-article">
<p><strong>tab-5-1</strong> | load | cyl 1 | cyl 2 | |—|—|—| | 50% | 120 | 130 |</p>
<p>inline math left raw: <span class="math">\\(\\sqrt{{qW}}\\)</span> and $x^2$ as text</p>
<img src="missing.png" alt="broken">
<div class="cell_output"><div class="output traceback"><pre>ZeroDivisionError: division by zero</pre></div></div>
<table><tr>{'<td style="white-space: nowrap">a wide cell of a wide table</td>' * 12}</tr></table>
<pre><code>| this | is | code |</code></pre>
<div class="math"><span class="eqno" style="float: right">(2.2)</span><mjx-container display="true"
 style="display: block; overflow-x: auto"><mjx-math style="display: inline-block; width: 900px">s = r(1 - cos)</mjx-math></mjx-container></div>
<div class="highlight"><pre style="white-space: pre">vsensor import {'four_2000.tsv --pressure p1:1 ' * 8}</pre></div>
<div class="cell_output"><div class="output stream"><pre style="white-space: pre">{'cyl IMEP p_max CA50 ' * 10}</pre></div></div>
<script>console.error("boom")</script>
</article></body></html>""")
    (tmp_path / "good.html").write_text("""<!DOCTYPE html><html><head><meta charset="utf-8"></head>
<body><article class="bd-article"><p>absolute values |x| and |y| are prose, not tables</p>
<table><tr><th>load</th><th>cyl 1 [N m]</th></tr><tr><td>50 %</td><td>120</td></tr></table>
<pre><code>| a | b |\n|---|---|</code></pre>
<div class="highlight"><pre style="white-space: pre-wrap">vsensor import {'four_2000.tsv --pressure p1:1 ' * 8}</pre></div>
</article></body></html>""")
    bad = chromium.check("bad", html_dir=tmp_path, screenshots=tmp_path / "shots")
    good = chromium.check("good", html_dir=tmp_path, screenshots=tmp_path / "shots")
    found = "\n".join(bad.problems)
    for expected in ("Markdown table rendered as text", "MathJax did not load", "raw math in the text",
                     "image not loaded", "error output", "table wider than the content column",
                     "equation wider than the content column: (2.2)", "code block wider than the content column",
                     "output wider than the content column", "console.error: boom", "HTTP 404"):
        assert expected in found, f"{expected!r} not reported:\n{bad.summary()}"
    assert not good.problems, good.summary()
    assert (tmp_path / "shots" / "bad.png").stat().st_size > 0
    assert WIDTH == 1280
