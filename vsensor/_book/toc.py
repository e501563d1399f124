"""Where the book's sources are: the repository root and the table of contents.

:func:`repo_root` finds the checkout (the folder holding ``_toc.yml``), :func:`toc_files`
lists the files ``_toc.yml`` names and :func:`toc_notebooks` the notebooks among them, in
the book's order. Standard library only, so the page checker
(:mod:`vsensor._book.bookcheck`) and the tests can use it without papermill;
:mod:`vsensor._book.runner` re-exports these names.
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["repo_root", "toc_files", "toc_notebooks"]


def repo_root() -> Path:
    """The repository root (the folder holding ``_toc.yml``)."""
    here = Path(__file__).resolve().parents[2]
    if not (here / "_toc.yml").exists():
        raise FileNotFoundError(f"no _toc.yml above {Path(__file__).resolve()}: not a source checkout")
    return here


def toc_files(root: Path | None = None) -> list[str]:
    """Every file named in ``_toc.yml`` (without extension), in order."""
    root = root or repo_root()
    text = (root / "_toc.yml").read_text()
    files = re.findall(r"^\s*(?:-\s*)?(?:file|root):\s*(\S+)", text, flags=re.M)
    return files


def toc_notebooks(root: Path | None = None) -> list[Path]:
    """The notebooks of the book, in table-of-contents order."""
    root = root or repo_root()
    return [root / f"{f}.ipynb" for f in toc_files(root) if (root / f"{f}.ipynb").exists()]
