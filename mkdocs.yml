# `make docs` builds this site into site/ (--strict: a broken link or reference fails); `make docs-serve` serves it
# on 127.0.0.1. The report pages and pictures come from training/reports/, the trained-policies page from
# training/checkpoints/README.md and the command-line reference from the argparse parsers (docs/hooks.py), so
# none of them can go stale.
site_name: comocavs-sumo
site_description: Lane-change decisions and motion control for CAVs (CoMoCAVs / CDGMP) on a SUMO co-simulation
docs_dir: docs
site_dir: site
strict: true
validation:  # a link to a missing page, file or heading fails the build
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy]
exclude_docs: |
  hooks.py
hooks:
  - docs/hooks.py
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
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            show_source: false
            show_root_heading: true
            members_order: source
            docstring_style: sphinx
nav:
  - Home: index.md
  - Tutorials:
      - Your first evaluation: first-evaluation.md
      - Train an expert: train-expert.md
      - Teach a CDGMP stack: teach-stack.md
      - SB3, PettingZoo and TorchRL: learn-with-envs.md
      - Your own controller: own-controller.md
  - How-to guides:
      - Use your own traffic mix: own-traffic.md
      - Resume a stopped training: resume-training.md
      - Reproduce the paper's tables: paper.md
      - Scale out with Ray: ray.md
      - Watch in sumo-gui: gui.md
      - Commands at a glance: commands.md
  - Explanation:
      - The co-simulation: cosim.md
      - Controllers and the shield: controllers.md
      - Experts: experts.md
      - Environments: environments.md
      - Training: training.md
      - Evaluation and statistics: evaluation.md
      - The scenario suite: suite.md
      - Reliability: reliability.md
  - Results:
      - Trained policies: trained-policies.md
      - Paper tables: reports/tables.md
      - Suite: reports/suite.md
      - Baselines: reports/baselines.md
      - Benchmark: benchmark.md
  - Reference:
      - Command line: cli.md
      - Environment reference: env-reference.md
      - Result JSON reference: results-reference.md
      - Python API: api.md
  - Project:
      - Architecture: architecture.md
      - Contributing: contributing.md
      - Changelog: changelog.md
