# The documentation site: pip install -e '.[docs]' && mkdocs build --strict (the site goes to build/site/).
site_name: usv-fleet
site_description: A Zenoh-distributed fleet emulator for unmanned surface vehicles
docs_dir: docs
site_dir: build/site  # build/ is ignored by git
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

exclude_docs: |
  /_gen/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences

plugins:
  - search
  - gen-files:
      scripts:
        - docs/_gen/build.py
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/_gen/griffe_docs.py:DocstringsAsMarkdown
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            show_if_no_docstring: true
            filters: ["!^_", "!^model_config$"]
            heading_level: 2
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Write a brain: tutorials/brain.md
      - Write a task: tutorials/task.md
      - Write a disturbance: tutorials/disturbance.md
      - Write a sensor: tutorials/sensor.md
      - Learn a brain: tutorials/learn.md
      - Run a study: tutorials/study.md
      - Several hosts: tutorials/hosts.md
  - Guides:
      - The paper's results: results.md
      - Scenarios: scenarios.md
      - Tools and logs: tools.md
      - Watch it live: view.md
      - Guarantees: guarantees.md
      - Architecture: architecture.md
  - Reference:
      - Commands: reference/cli.md
      - Scenario file: reference/scenario.md
      - Built-in plug-ins: reference/plugins.md
      - Wire contract: reference/wire.md
      - API:
          - fleet.brain: reference/api/brain.md
          - fleet.task: reference/api/task.md
          - fleet.disturbance: reference/api/disturbance.md
          - fleet.sensor: reference/api/sensor.md
          - fleet.obstacles: reference/api/obstacles.md
          - fleet.envs: reference/api/envs.md
          - fleet.protocol: reference/api/protocol.md
          - fleet.scenario: reference/api/scenario.md
  - Design: design.md
  - Benchmarks: benchmarks.md
