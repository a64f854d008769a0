site_name: cellgrip
site_description: Planning and closed-loop control of indirect optical-tweezers cell transport with bead gripper formations
docs_dir: docs
theme:
  name: readthedocs
  navigation_depth: 3
strict: true
extra_css:
  - stylesheets/extra.css
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - attr_list
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            show_if_no_docstring: false
            filters: ["!^_"]
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Scenarios: scenarios.md
  - Formations: formations.md
  - Non-round cells: shapes.md
  - Several cells at once: multicell.md
  - Planners: planners.md
  - Closed loop: closed-loop.md
  - Controllers:
      - Rules and MPC: controllers.md
      - The MPC controller: mpc.md
  - Studies: studies.md
  - Formation selection: selection.md
  - Reproducing the paper:
      - Figures and Table II: paper.md
      - Table II physics: table2.md
  - Hardware and plug-ins:
      - Hardware: hardware.md
      - Holography: holography.md
      - Calibration: calibration.md
      - Failing safe: safety.md
      - Plug-ins: plugins.md
  - Physics: physics.md
  - Vision: vision.md
  - Recording and replay: recording.md
  - Benchmarks: benchmarks.md
  - Design: design.md
  - API reference:
      - cellgrip: api/cellgrip.md
      - Simulation and control: api/simulation.md
      - Planners: api/planners.md
      - Studies: api/studies.md
