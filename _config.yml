# Jupyter Book 1.x configuration (Sphinx-based). Build: jupyter-book build . -W -n --keep-going
title: "vsensor — a crank-angle based virtual cylinder-pressure sensor"
author: "the vsensor developers"
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns: ["_build", "**.ipynb_checkpoints", ".pytest_cache", "tests", "benchmarks", "vsensor", ".ci", "README.md"]

execute:
  execute_notebooks: cache      # every notebook is run on the built-in synthetic test cell, once: its outputs
                                # are kept in _build/.jupyter_cache until its code cells or the package's
                                # source change (vsensor/_book/sphinxext.py clears it then; README)
  timeout: 1200
  allow_errors: false           # a failing cell fails the build
  exclude_patterns: []

parse:
  myst_enable_extensions:
    - dollarmath
    - amsmath
    - colon_fence
    - deflist

bibtex_bibfiles:
  - book/references.bib

html:
  use_repository_button: false
  home_page_in_navbar: true

latex:
  latex_documents:
    targetname: vsensor.tex

sphinx:
  extra_extensions:
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
    # MathJax 3 copied into _static/mathjax: math renders offline (README: CDN fallback)
    - sphinx-mathjax-offline
    # each page loads each script once (sphinx-thebe declared its config twice)
    - vsensor._book.sphinxext
  config:
    # API reference (book/api.md): numpydoc docstrings, no signatures' type hints repeated,
    # members in source order; references to numpy/stdlib types are not resolved (no
    # intersphinx offline), every reference into vsensor must resolve.
    napoleon_numpy_docstring: true
    napoleon_google_docstring: false
    autodoc_typehints: none
    autodoc_member_order: bysource
    nitpick_ignore_regex:
      - ["py:class", "(?!vsensor\\.).*"]
      - ["py:obj", "(?!vsensor\\.).*"]
      - ["py:func", "(?!vsensor\\.).*"]
      - ["py:meth", "(?!vsensor\\.).*"]
    suppress_warnings: ["mystnb.unknown_mime_type"]
    # Markdown outputs (display(Markdown(...)): the thesis tables) are parsed as MyST, so
    # their tables become HTML tables (CommonMark, the default, has no tables)
    nb_render_markdown_format: myst
    # no ipywidgets JavaScript: the notebooks' tqdm progress bars are widgets, which would
    # need require.js and the widget manager from a CDN; the book shows no progress bars
    nb_ipywidgets_js: {}
    nb_execution_show_tb: true
    nb_execution_raise_on_error: true
    nb_merge_streams: true
    html_show_copyright: false
    # numbered figures, tables and equations ({numref}, {eq}); the labels keep the thesis's
    # IDs (fig-5-9, tab-5-1, eq-2-13) so that a reader can compare
    numfig: true
    math_numfig: true
    # per chapter: "Figure 6.2", "(6.3)" (the chapters are numbered in _toc.yml)
    numfig_secnum_depth: 1
    math_numsep: "."
    numfig_format:
      figure: "Figure %s"
      table: "Table %s"
      code-block: "Listing %s"
      section: "Section %s"
    # light by default: the pydata theme logged "invalid theme mode" on a reader's first
    # visit without it, and the figures are drawn on white
    html_context:
      default_mode: light
