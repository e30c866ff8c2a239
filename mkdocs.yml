# The docs site: `pip install -e ".[docs]"`, then `mkdocs serve`, or
# `mkdocs build --strict --site-dir DIR` (CI builds it so, into a scratch folder).
site_name: bicycle-env
site_description: Gymnasium environments for planar single-track (bicycle) vehicle dynamics
docs_dir: docs
# The measured tables the benchmarks write (docs/results/*.md, each with the date,
# CPU, load and command in its header line) are included into the pages, not pages
# of their own; so are the tables a training run wrote (docs/training_runs/*.md,
# beside the run's JSON that tests/test_docs.py checks them against).
exclude_docs: |
  results/
  training_runs/*.md
theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
nav:
  - Home: index.md
  - The environments: environments.md
  - Vehicles and contexts: vehicles.md
  - Real roads: roads.md
  - The report and ISO tests: report.md
  - Many vehicles at once: vector.md
  - Training: training.md
  - Robustness study: robustness.md
  - Use with RL libraries: clients.md
  - Reliability: reliability.md
  - Performance: performance.md
  - Package layout: layout.md
  - Extending: extending.md
  - Physics: physics.md
  - API reference: api.md
  - Changes: changes.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  # `--8<-- "docs/results/x.md"` includes a table file a benchmark wrote (paths from
  # the repository root; a missing file fails the build).
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # The docstrings are prose with Sphinx-style roles and field names.
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            heading_level: 3
            members_order: source
            filters: ["!^_"]
# Strict builds fail on a broken link or anchor between the pages, too.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
