site_name: gpijax
site_description: >-
  Stochastic optimal tracking control on a grid: generalized policy iteration in JAX,
  compared with a CasADi NMPC (CEC).
docs_dir: docs
site_dir: site
strict: true
# the symlinks docs/notebooks and docs/results bring notebooks/ and benchmarks/results/ in;
# of the results only the plot is published
exclude_docs: |
  results/*
  !results/pareto.png
  *.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            # the docstrings' Sphinx roles and directives rendered as Markdown (docs/griffe_rst.py)
            extensions:
              - docs/griffe_rst.py:RstMarkup
            docstring_style: google
            docstring_options:
              # types live in the signatures (the project's rule for public functions); the
              # docstrings describe the arguments in words
              warn_missing_types: false
              # off until gpijax/multilevel.py's solve_multilevel documents `verbose, progress`
              # and `max_memory_gib, devices` as one entry per argument
              warn_unknown_params: true
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_if_no_docstring: false
            merge_init_into_class: true
            show_signature_annotations: true
            members_order: source
            heading_level: 2
            filters: ["!^_[^_]"]
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false
      include_source: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Command line: cli.md
  - The problem and the suite: scenario.md
  - Method:
      - How GPI works: method.md
      - Scaling out: scaling.md
      - "Safety: the risk budget": safety.md
      - The CEC: cec.md
  - Results:
      - Benchmarks and results: benchmarks.md
      - Choosing the defaults: defaults.md
      - How low can tracking go: budget.md
      - Benchmark tables: results-tables.md
  - Policy file format: policy-format.md
  - Notebooks:
      - Quick start: notebooks/01_quickstart.ipynb
      - Inside GPI: notebooks/02_inside_gpi.ipynb
      - CEC against GPI: notebooks/03_cec_vs_gpi.ipynb
  - API reference:
      - Overview: api/index.md
      - Problem: api/problem.md
      - Solving: api/solving.md
      - Policy files: api/policy-files.md
      - Control and simulation: api/control.md
      - Errors, logging, plots, CLI: api/tools.md
      - CEC: api/cec.md
  - Development: development.md
  - Changelog: changelog.md
