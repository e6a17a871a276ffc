# Jupyter Book 1 configuration (jupyter-book<2). Build: python tools/build_book.py (two chapter kernels
# at a time into the execution cache, then jupyter-book build . -W --keep-going; that alone works too)
title: "Trust-Nav, executable"
author: The trustnav developers
copyright: "2026"
logo: ""

only_build_toc_files: true
exclude_patterns:
  - _build
  - .venv
  - venv
  - trustnav_core
  - tests
  - .ci
  - _ext
  - tools
  - runs
  - README.md
  - .pytest_cache
  - .git
  - .github
  - "*.egg-info"
  - "**/.ipynb_checkpoints"

execute:
  # Cached locally (re-runs only changed chapters); a failing cell fails the build.
  execute_notebooks: cache
  timeout: 1800
  allow_errors: false
  stderr_output: remove-warn

parse:
  myst_enable_extensions:
    - amsmath
    - dollarmath
    - colon_fence
    - deflist
    - substitution

# References: {cite}`key` against this file (sphinxcontrib-bibtex, installed with Jupyter Book 1);
# each chapter lists what it cites in its References section ({bibliography} filtered to the page).
bibtex_bibfiles:
  - references.bib

html:
  use_issues_button: false
  use_repository_button: false

sphinx:
  local_extensions:
    paper_equation_numbers: _ext  # equations labelled eq-N are numbered N, as in the paper
    notebook_downloads: _ext  # every chapter page links its .ipynb and its student edition (jupytext at build)
  # MathJax 3.2.2 served from the build (_static/mathjax/), not a CDN, so the math renders offline.
  # The files come from the pinned pip package sphinx-mathjax-offline (Apache-2.0, the MathJax
  # license); its extension copies them into _static/mathjax when the build finishes.
  extra_extensions:
    - sphinx-mathjax-offline
  config:
    mathjax_path: mathjax/tex-chtml.js  # relative to _static/; tex-chtml autoloads TeX extensions from beside it
    # text/markdown outputs (display(Markdown(...)), generated tables) are parsed as MyST, which has
    # tables; myst-nb's default, CommonMark, has none and prints a table as one paragraph of "| … |"
    nb_render_markdown_format: myst
    nb_execution_raise_on_error: true
    nb_execution_show_tb: true
    numfig: true
    bibtex_reference_style: author_year
    math_numfig: true
    math_eqref_format: "Eq. {number}"
    myst_heading_anchors: 3
    suppress_warnings: ["mystnb.unknown_mime_type"]
