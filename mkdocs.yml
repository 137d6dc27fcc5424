site_name: warp_sro
site_description: Successor Options (Ramesh, Tomar & Ravindran, IJCAI 2019) as batched NVIDIA Warp kernels
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

hooks:
  - docs/hooks/warp_sro_docs.py

exclude_docs: |
  hooks/
  study/sweeps/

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
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            separate_signature: true
            show_signature_annotations: true
            merge_init_into_class: true
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The method: method.md
  - Command line:
      - Jobs and settings: command-line.md
      - Reference (generated): reference/cli.md
  - Python API:
      - Overview: api/index.md
      - Grid worlds and the SR: api/grid.md
      - Sub-goals and options: api/options.md
      - Evaluation: api/evaluation.md
      - Incremental Successor Options: api/incremental.md
      - Deep Successor Options (Fetch): api/fetch.md
      - Gymnasium environments: api/envs.md
      - Runs, results and statistics: api/runs.md
  - Gymnasium environments: envs.md
  - Running many experiments: experiments.md
  - Results: results.md
  - Among its peers: peers.md
  - Robustness study:
      - The study: robustness.md
      - Report (as run): study/report.md
  - Speed: speed.md
  - Reliability: reliability.md
  - Code layout: architecture.md
  - Changelog: changelog.md
