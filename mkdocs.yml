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
      - Your own controller against the PID: tutorials/your-controller.md
      - Make a scenario: tutorials/scenario.md
      - Train an agent in 30 s: tutorials/train-in-30-s.md
      - Run the suites: tutorials/suites.md
      - Export to C and run it: tutorials/export-to-c.md
  - How-to guides:
      - Install, test, build the docs: how-to/install.md
      - Evaluate policies: how-to/evaluate.md
      - Tune a controller: how-to/tune-a-controller.md
      - Tune on many machines: how-to/multi-machine-tuning.md
      - Margins of a policy: how-to/margins.md
      - Train an agent: how-to/train-an-agent.md
      - A residual on a classical base: how-to/residual.md
      - Run a seed study: how-to/seed-studies.md
      - Fly your own airframe: how-to/your-airframe.md
      - Export a policy: how-to/export.md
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
      - CLI commands: reference/cli.md
      - API:
          - quad_attitude_env: reference/api/quad_attitude_env.md
          - quad_attitude_env.evaluation: reference/api/evaluation.md
          - controllers: reference/api/controllers.md
          - agents: reference/api/agents.md
  - Explanation:
      - Findings: explanation/findings.md
      - "Learning under delay: the trade-off": explanation/learning-under-delay.md
      - Benchmarks: explanation/benchmarks.md
      - History: explanation/history.md
      - Design: explanation/design.md
      - Tuning, measured: explanation/tuning.md
      - Learning recipes, measured: explanation/learning-recipes.md
      - Suite leaderboards: explanation/suite-leaderboards.md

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
