site_name: pushjax
site_description: Observing the pose and motion of a pushed polygon from contact, in JAX
repo_name: pushjax
strict: true

# Build:  .venv/bin/pip install -e ".[docs]" && .venv/bin/mkdocs build --strict
# Serve:  .venv/bin/mkdocs serve   (http://127.0.0.1:8000)
# Notebooks are rendered as committed (without outputs). To execute them during the
# build (a few minutes on 2 CPU cores), set PUSHJAX_DOCS_EXECUTE=true.

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

exclude_docs: |
  /_hooks/

hooks:
  - docs/_hooks/generate.py

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocs-jupyter:
      include: ["notebooks/*.ipynb"]
      cache: false
      execute: !ENV [PUSHJAX_DOCS_EXECUTE, false]
      allow_errors: false
      include_source: true
      ignore_h1_titles: false
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions: [griffe_sphinx]  # `#:` comments document constants
            docstring_style: google
            docstring_section_style: table
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_bases: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true
            show_if_no_docstring: false

nav:
  - Getting started: index.md
  - Model: model.md
  - Observability: observability.md
  - Observers and estimators: observers.md
  - Calibration: calibration.md
  - Recordings: recordings.md
  - Scaling: scaling.md
  - CLI reference: cli.md
  - API reference: api/index.md
  - Examples: examples/index.md
  - Results: results/index.md
