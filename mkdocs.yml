site_name: SLASS
site_description: Multi-robot RF simultaneous localization and source seeking
repo_name: slass
docs_dir: docs
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocs-jupyter:
      include: ["tutorial.ipynb"]
      execute: true  # the notebook is stored without outputs: every build runs it (about 20 s)
      cache: false
      allow_errors: false
      include_source: true
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
not_in_nav: |
  /*/**
  /decentralised.md
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - "Tutorial: MI vs a learned agent": tutorial.ipynb
  - The model: model.md
  - Environments: envs.md
  - Training: training.md
  - Learned agents: learned-agents.md
  - Other RL libraries: integrations.md
  - MAPPO and IPPO vs MI: benchmarl.md
  - Studies:
      - The paper's grid: study-paper.md
      - Random sources: study-random-source.md
      - NLOS ranges: study-nlos.md
      - Recovery: study-recovery.md
      - Team size: study-team-size.md
      - Decentralised: study-decentralised.md
      - Safety (true separation): study-safety.md
  - Performance: performance.md
  - Robustness and security: robustness.md
  - How it is built: architecture.md
  - API reference: api.md
  - Changelog: changelog.md
