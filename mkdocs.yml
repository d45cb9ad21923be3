site_name: quad-attitude
site_description: A Gymnasium testbed for quadrotor attitude control, with classical and learned policies
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The environment: environment.md
  - Airframes: airframes.md
  - Controllers and tuning: controllers.md
  - Learned agents:
      - Agents: agents.md
      - Two-minute recipes and seed studies: learning.md
  - Evaluation and statistics: evaluation.md
  - Robustness and stress suites: suites.md
  - Findings: findings.md
  - Benchmarks: benchmarks.md
  - Export: export.md
  - Reliability: reliability.md
  - How to extend: extending.md
  - API:
      - quad_attitude_env: api/quad_attitude_env.md
      - quad_attitude_env.evaluation: api/evaluation.md
      - controllers: api/controllers.md
      - agents: api/agents.md

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            extensions:
              - docs/hooks/sphinx_roles.py:SphinxRoles
            show_submodules: true
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2
            filters: ["!^_"]

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
