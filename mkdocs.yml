site_name: rprs
site_description: Design, model and control the 6-DOF spatial 3-RPRS parallel manipulator
theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
    - toc.follow
exclude_docs: |
  /hooks/
  /make_tutorial.py
hooks:
  - docs/hooks/rprs_docs.py
validation:
  links:
    anchors: warn  # with --strict, a link to a heading that is not there fails the build
markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
      toc_depth: 3  # sections and documented objects; their members are on the page
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            docstring_style: numpy
            docstring_options:
              warn_missing_types: false  # most fields give their unit in prose; the type comes from the signature
            extensions:
              - dataclasses  # first: the signatures of dataclasses, from their fields
              - docs/hooks/griffe_prose_fields.py:ProseFields
              - docs/hooks/griffe_prose_fields.py:QuietFields
            show_source: false
            show_if_no_docstring: true  # kappa_rms_mm, Report.feasible, ...: public, if undocumented
            show_root_heading: true
            show_root_full_path: false
            show_symbol_type_heading: true
            members_order: source
            heading_level: 3
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true
            signature_crossrefs: true
            show_signature_annotations: true
nav:
  - Home: index.md
  - Conventions: conventions.md
  - The model: model.md
  - Glossary: glossary.md
  - Robots: robots.md
  - Tutorial: tutorial.md
  - Command line: cli.md
  - Running on a cluster: cluster.md
  - Timings: timings.md
  - API:
      - rprs.dynamics: dynamics.md
      - rprs.design: design.md
      - rprs.control: control.md
  - Changelog: changelog.md
