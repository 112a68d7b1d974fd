# The documentation site: `pip install -e ".[docs]" && mkdocs build --strict` (site in build/site).
# Generated at build time by scripts/mkdocs_hooks.py: the CLI reference (the real --help of every
# subcommand), the benchmark tables of the performance page (scripts/benchmark_results.md) and the
# notebook pages (executed copies in build/notebooks, from tests/test_notebooks.py or the build).
site_name: eskf
site_description: IMU propagation core of an MSCKF-style error-state Kalman filter
docs_dir: docs
site_dir: build/site
strict: true
repo_url: null
edit_uri: ""

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest

hooks:
  - scripts/mkdocs_hooks.py

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            extensions:
              - scripts/griffe_sphinx_roles.py:SphinxRoles
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2
  - mkdocs-jupyter:
      include: ["notebooks/*.ipynb"]
      execute: false
      include_source: false
      allow_errors: false
      cache: false

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Conventions:
      - Conventions: conventions.md
      - Errata of the seed derivation: errata.md
  - Command line:
      - Guide: cli.md
      - Bad input: bad-input.md
      - Reference (--help): cli-reference.md
  - VIO guide:
      - The Filter object: vio.md
      - Update hooks and the MSCKF toolkit: hooks.md
      - End-to-end example: vio-sim.md
  - Visualising with rerun: rerun.md
  - Noise identification: allan.md
  - Performance: performance.md
  - Architecture: architecture.md
  - Python API:
      - Overview: api/index.md
      - Math and models: api/math.md
      - Propagation engine: api/engine.md
      - Filter, updates and MSCKF: api/filter.md
      - Simulation and consistency: api/simulation.md
      - I/O and configuration: api/io.md
      - Visualisation: api/viz.md
      - Errors: api/errors.md
  - Notebooks:
      - Overview: notebooks.md
      - Static covariance growth: notebooks/01_static_covariance_growth.ipynb
      - Discretisation methods: notebooks/02_discretisation_methods.ipynb
      - Monte Carlo consistency: notebooks/03_monte_carlo_consistency.ipynb
      - Earth rotation: notebooks/04_earth_rotation.ipynb
      - Real data: notebooks/05_real_data.ipynb
      - Clones and updates: notebooks/06_clones_and_updates.ipynb
      - Noise identification: notebooks/07_noise_identification.ipynb
  - Data and licenses: data.md
