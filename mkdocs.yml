site_name: sandsim
site_description: Shaping granular material by sweeping, planned with optimal transport
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - toc.integrate
    - search.highlight
    - content.code.copy
  palette:
    primary: brown
    accent: amber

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
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/griffe_roles.py:SphinxRoles
            preload_modules: [tabletop]   # planners re-exports its height map and sweep (api/planners.md)
            docstring_style: google
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: [__all__, source]
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            filters: ["!^_"]
            docstring_options:
              warn_missing_types: false

hooks:
  - docs/hooks.py

exclude_docs: |
  /hooks.py
  /griffe_roles.py
  __pycache__/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The CLI and config groups: cli.md
  - Planners: planners.md
  - The simulator: simulator.md
  - Experiments and the reproduction: experiments.md
  - Large worksites and levelling: levelling.md
  - Gymnasium environment: envs.md
  - Clusters: clusters.md
  - Hardware: hardware.md
  - Results:
      - Overview: results.md
      - "benchmarks/: the index": benchmarks/README.md
      - benchmarks/RESULTS.md: benchmarks/RESULTS.md
      - "Record: reproduction": benchmarks/reproduction/README.md
      - "Reproduction: diagnosis": benchmarks/reproduction/diagnosis.md
      - "Reproduction: sensing re-run": benchmarks/reproduction/sensing_rerun.md
      - "Reproduction: re-run check": benchmarks/reproduction/rerun_check.md
      - "Record: levelling": benchmarks/levelling/README.md
      - "Levelling: report": benchmarks/levelling/report.md
      - "Levelling: re-run check": benchmarks/levelling/rerun_check.md
      - "Record: LOOKAHEAD": benchmarks/lookahead/README.md
      - "Record: oracle": benchmarks/oracle/README.md
      - "Record: planner headroom": benchmarks/headroom/README.md
      - "Headroom: held-out table": benchmarks/headroom/eval.md
      - "Headroom: tuning runs": benchmarks/headroom/tuning.md
      - "Headroom: the gain proxy, held out": benchmarks/headroom/h25_eval.md
      - "Headroom: the gain proxy, tuning": benchmarks/headroom/h25_tuning.md
      - "Headroom: the stall rule, tuning": benchmarks/headroom/h26_tuning.md
      - "Headroom: the shipped default, held out": benchmarks/headroom/h26_eval.md
      - "Headroom: the learned pick, held out": benchmarks/headroom/h28_eval.md
      - "Headroom: the pick's margin, held out": benchmarks/headroom/h29_eval.md
  - API reference:
      - planners: api/planners.md
      - sandsim.envs: api/envs.md
      - sandsim.experiment.episode: api/episode.md
      - hardware: api/hardware.md
