# The docs site: `pip install -e ".[docs]" && mkdocs build --strict` (CI builds it) or
# `mkdocs serve`. The CLI reference and the shift catalogue are generated from the code at build
# time (docs/_hooks/generate.py).
site_name: dynshift
site_description: Cross-domain offline RL data with verified dynamics shifts and IGDF curation
docs_dir: docs
exclude_docs: |
  _hooks/
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo
hooks:
  - docs/_hooks/generate.py
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
validation:
  links:
    not_found: warn
    anchors: warn
nav:
  - Home: index.md
  - Shift catalogue: shifts.md
  - Datasets: collect.md
  - Filtering: filter.md
  - Scorer leaderboard: leaderboard.md
  - Offline RL: offline.md
  - Pipelines and Ray: pipelines.md
  - Publishing: publish.md
  - Other libraries: loaders.md
  - Results: results.md
  - Benchmarks: benchmarks.md
  - CLI reference: cli.md
  - Bad input: bad-input.md
  - Architecture: architecture.md
  - Extending: extending.md
