site_name: cobl
site_description: CoBL-Diffusion — safe, human-like robot navigation among moving people with CBF/CLF-guided control diffusion
docs_dir: docs
# reference/cli.md (from the argparse parser) and reference/scenario.schema.json are generated
# at build time by this hook; it imports cobl, so build in an environment where cobl is
# installed (pip install -e ".[docs]").
hooks:
  - docs/hooks/generated_pages.py
exclude_docs: |
  hooks/
copyright: MIT License — the cobl developers

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

markdown_extensions:
  - admonition
  - attr_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            allow_inspection: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            filters: ["!^_"]
            heading_level: 2

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Command line: guide/cli.md
      - Scenario files: guide/scenarios.md
      - Robots: guide/robots.md
      - Python API: guide/python-api.md
      - Closed-loop simulator: guide/simulator.md
      - Gymnasium environment: guide/gym.md
      - Running beside a ROS 2 robot: guide/ros2.md
      - Training: guide/training.md
      - Data: guide/data.md
      - Metrics: guide/metrics.md
      - Errors and guarantees: guide/errors.md
  - Results:
      - results/index.md
      - Table I: results/table1.md
      - Table II (partial knowledge): results/table2.md
      - Held-out crowd windows: results/held-out-crowds.md
      - Held-out random scenes: results/random-scenes.md
      - Planning time: results/planning-time.md
      - Human-likeness: results/realism.md
      - Shipped checkpoints: results/checkpoints.md
      - Robots: results/robots.md
      - Closed loop: results/closed-loop.md
  - Design notes:
      - Model and training choices: design/model.md
      - Guidance defaults: design/guidance-defaults.md
      - Gradient through the dynamics: design/dynamics-gradient.md
      - Summing over all present obstacles: design/all-obstacles.md
      - Choosing among samples: design/choosing-samples.md
      - A deviation model for partial knowledge: design/deviation-model.md
      - Held-out deviation fits and hedging candidates: design/held-out-fits.md
      - Walls, furniture and maps: design/walls.md
      - Holding plans to the speed limit: design/speed-limit.md
      - Refining among people: design/refine-people.md
  - Architecture: architecture.md
  - Reference:
      - Command-line options: reference/cli.md
      - API:
          - reference/api/index.md
          - Core types and errors: reference/api/core.md
          - Static geometry: reference/api/geometry.md
          - Planners: reference/api/planners.md
          - Scenarios: reference/api/scenarios.md
          - Simulator: reference/api/sim.md
          - Gymnasium environment: reference/api/envs.md
          - ROS 2: reference/api/ros2.md
          - Output layer: reference/api/output.md
          - Evaluation: reference/api/eval.md
