# Documentation site: `mkdocs build --strict` (or `mkdocs serve`) from the repository root, with the
# docs extra installed: pip install -c constraints.txt -e ".[docs]".
# The scene-key reference, the CLI reference, the validation table and the benchmark index are
# generated at build time from the code (docs/hooks/generate.py), so they cannot drift from it.
site_name: ibmdem-jax
site_description: Differentiable particle-resolved gas–solid flow (IBM-DEM) in JAX
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - navigation.footer
    - search.suggest
    - search.highlight
    - toc.follow
  palette:
    - media: "(prefers-color-scheme: light)"
      scheme: default
      toggle:
        icon: material/brightness-7
        name: Switch to dark mode
    - media: "(prefers-color-scheme: dark)"
      scheme: slate
      toggle:
        icon: material/brightness-4
        name: Switch to light mode

hooks:
  - docs/hooks/generate.py

# `mkdocs serve` rebuilds when the sources of the generated pages change
watch:
  - ibmdem_jax
  - benchmarks/README.md
  - benchmarks/peers/README.md

exclude_docs: |
  hooks/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - md_in_html
  - def_list
  - footnotes
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.snippets:
      base_path:
        - !relative $config_dir
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/hooks/griffe_rst.py:RstToMarkdown
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_root_toc_entry: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            show_if_no_docstring: true
            show_submodules: false

nav:
  - Home: index.md
  - User guide:
      - Scenes overview: scenes.md
      - Scene reference: guide/scene-reference.md
      - Command line: guide/cli.md
      - Run files and restarts: guide/run-files.md
      - Plotting: guide/plotting.md
      - ParaView: guide/paraview.md
      - Performance tips: guide/performance.md
      - Running at scale: guide/scale.md
      - Sweeps: sweeps.md
      - Gradients and calibration: calibration.md
      - Limits and errors: limits.md
  - Models:
      - The DEM: dem.md
      - The gas solver: gas.md
      - The immersed boundary: ibm.md
      - The coupling: coupling.md
      - The unresolved model: meso.md
  - Validation:
      - Validation cases: validation.md
      - Validation results: results.md
      - The fluidized bed study: bed.md
  - Benchmarks: benchmarks.md
  - API reference: api.md
  - Developer guide: developer.md
