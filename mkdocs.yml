site_name: ehps-rig
site_description: Software for hardware-in-the-loop test rigs of hydraulic power steering
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The command line: cli.md
  - Config files: config.md
  - The bench: bench.md
  - Bench tests: bench-tests.md
  - The results store: results.md
  - The operator's station: station.md
  - Logs and exports: logs.md
  - Sweeps: sweeps.md
  - Test articles:
      - Articles and writing one: articles.md
      - The closed-centre EHPS rig: closed-centre-ehps.md
      - Wheel loader, orbital steering unit: wheel-loader-osp.md
      - Steering unit at its end stop: steering-unit-end-stop.md
      - Power steering, variable-ratio rack: hps-variable-ratio.md
  - Development: development.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
