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
  - Tutorials:
      - The first episode: tutorials/first-episode.md
  - How-to guides:
      - Seed studies: how-to/seed-studies.md
      - Extend the package: how-to/extend.md
  - Reference:
      - The environment: reference/environment.md
      - Airframes: reference/airframes.md
      - Controllers and tuning: reference/controllers.md
      - Learned agents: reference/agents.md
      - Evaluation and statistics: reference/evaluation.md
      - Robustness and stress suites: reference/suites.md
      - Export: reference/export.md
      - Reliability: reference/reliability.md
      - API:
          - quad_attitude_env: reference/api/quad_attitude_env.md
          - quad_attitude_env.evaluation: reference/api/evaluation.md
          - controllers: reference/api/controllers.md
          - agents: reference/api/agents.md
  - Explanation:
      - Findings: explanation/findings.md
      - Benchmarks: explanation/benchmarks.md
      - "Learning under delay: the trade-off": explanation/learning-under-delay.md
      - History: explanation/history.md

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
