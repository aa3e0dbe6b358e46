# API documentation and guides: `make docs` builds them into build/docs (strict: every
# warning is an error). Sources: docs/ (guides; docs/api/ pages render the docstrings with
# mkdocstrings). docs/_hooks.py makes guides optional and Sphinx roles readable.
site_name: pdrbf-pin
site_description: Adaptive PD+G and RBF-network control of robot manipulators, on Pinocchio
site_dir: build/docs
docs_dir: docs
use_directory_urls: false
theme:
  name: readthedocs
  navigation_depth: 3
extra_css:
  - css/extra.css
exclude_docs: |
  *.py
hooks:
  - docs/_hooks.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - admonition
  - tables
  - fenced_code
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              ignore_init_summary: true
            extensions:
              - docs/_hooks.py:SphinxRoles
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            heading_level: 2
nav:
  - Home: index.md
  - Experiment files: experiment-files.md
  - Controllers: controllers.md
  - Paper notes: paper-notes.md
  - API:
      - Experiments: api/experiments.md
      - Simulation: api/simulation.md
      - Models: api/model.md
      - Controllers: api/controllers.md
      - References and metrics: api/references-metrics.md
      - Sweeps and tuning: api/sweeps.md
      - Checks: api/checks.md
      - Results, figures, comparison: api/results.md
      - Reproduction: api/reproduction.md
      - Viewer: api/viewer.md
      - Errors: api/errors.md
