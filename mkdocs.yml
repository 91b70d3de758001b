site_name: gpi-cosim
site_description: Plant FMUs (FMI 2.0/3.0) in closed loop with discrete Generalized PI controllers
docs_dir: docs
strict: true
validation:  # with strict, a broken link or anchor fails the build
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - search.suggest
    - search.highlight
    - content.code.copy

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 2

# Renders reference/scenario.md, reference/cli.md and reference/api/registries.md at
# build time from the code (config.keys, the argparse parser, the registries).
hooks:
  - docs/hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - toc:
      permalink: true
  - tables
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:  # docs/examples/*.py shown as they are (and tested as they are)
      base_path: [.]
      check_paths: true

# Tutorials first, then reference, then explanation (Diátaxis). Every task is at most
# two clicks deep: tests/test_docs_pages.py checks it.
nav:
  - Home: index.md
  - Quick start: quickstart.md
  - Tutorials:
      - tutorials/index.md
      - The paper's experiments: tutorials/paper.md
      - Write a scenario: tutorials/scenario.md
      - Bring your own FMU: tutorials/own-fmu.md
      - From an FMU to a controller: tutorials/identify.md
      - Systems of FMUs: tutorials/systems.md
      - Sweeps: tutorials/sweeps.md
      - Robustness reports: tutorials/reports.md
      - Robust gain tuning: tutorials/tuning.md
      - Export the controller: tutorials/export.md
  - Reference:
      - Scenario keys: reference/scenario.md
      - CLI: reference/cli.md
      - Python API:
          - reference/api/index.md
          - Scenarios: reference/api/scenarios.md
          - Simulation: reference/api/simulation.md
          - Registries: reference/api/registries.md
          - Extending: reference/api/extending.md
          - Errors: reference/api/errors.md
      - Result files: result-files.md
      - Metrics and verdicts: metrics.md
  - Explanation:
      - The GPI law: theory/gpi-law.md
      - The sampled loop, linearized: theory/sampled-loop.md
      - Plants of order n: theory/order-n.md
      - Observers: theory/observers.md
      - Results and findings: findings.md
      - Architecture and extending: architecture.md
      - Security: security.md
      - Benchmarks: benchmarks.md
  - Changelog: changelog.md
