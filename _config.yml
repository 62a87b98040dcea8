# Jupyter Book 1.x configuration of the is_core book.
# The book never executes notebooks itself: `python -m is_core.book` runs them with
# papermill into book/executed/ first (see book/rerun.md), then `jupyter-book build`
# renders the stored outputs.
title: "Intention Sharing, reproduced"
author: "The is_core team"
copyright: "2026"
logo: ""
only_build_toc_files: true

exclude_patterns:
  - ".*"
  - ".*/**"
  - "**/.*"
  - ".venv"
  - ".venv/**"
  - "tests"
  - "tests/**"
  - "notebooks"
  - "notebooks/**"
  - "runs"
  - "runs/**"
  - "_build"
  - "_build/**"
  - "README.md"
  - "**/.ipynb_checkpoints"
  - "**/.ipynb_checkpoints/**"
  - "*.egg-info/**"
  - "benchmarks/**"
  - "is_core/**"
  - "scripts/**"

execute:
  execute_notebooks: "off"

parse:
  myst_enable_extensions:
    - colon_fence
    - dollarmath
    - amsmath
    - deflist
    - substitution

bibtex_bibfiles:
  - book/references.bib

html:
  use_edit_page_button: false
  use_repository_button: false
  use_issues_button: false
  use_download_button: true
  use_fullscreen_button: false
  use_multitoc_numbering: true
  home_page_in_navbar: true
  baseurl: ""
  analytics:
    plausible_analytics_domain: ""
    google_analytics_id: ""
  comments:
    hypothesis: false
    utterances: false

launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  jupyterhub_url: ""
  thebe: false
  colab_url: ""
  deepnote_url: ""

repository:
  url: ""
  path_to_book: ""
  branch: main

latex:
  latex_documents:
    targetname: is_core.tex

sphinx:
  config:
    # The full extension list replaces jupyter-book's default one, which also loads
    # sphinx_thebe (its pages then carry the address of a CDN script) and intersphinx.
    # sphinx-mathjax-offline copies a bundled MathJax 3 into _static/mathjax and points
    # mathjax_path at it: math renders with no network.
    extensions:
      - sphinx_togglebutton
      - sphinx_copybutton
      - myst_nb
      - jupyter_book
      - sphinx_comments
      - sphinx_external_toc
      - sphinx_design
      - sphinx_book_theme
      - sphinx_multitoc_numbering
      - sphinx_jupyterbook_latex
      - sphinxcontrib.bibtex
      - sphinx-mathjax-offline
      - sphinx.ext.autodoc
      - sphinx.ext.napoleon
    # Everything the pages load comes from the site itself: no CDN, no web fonts.
    html_theme_options:
      search_bar_text: "Search this book..."
      use_repository_button: false
      use_edit_page_button: false
      use_issues_button: false
      use_download_button: true
      use_fullscreen_button: false
      use_source_button: false
      launch_buttons: {}
      repository_url: ""
      navigation_with_keys: false
    nb_ipywidgets_js: {}
    html_js_files: []
    bibtex_reference_style: author_year
    myst_heading_anchors: 3
    myst_dmath_double_inline: true
    bibtex_default_style: plain
    suppress_warnings: []
