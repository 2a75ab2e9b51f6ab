site_name: jaxbeam
site_description: Differentiable geometrically exact 3D beams (Cosserat rods) in JAX, for magnetic catheters, guidewires and soft robots
docs_dir: docs
exclude_docs: |
  gen_pages.py
  _ext/

theme:
  name: material
  font: false            # no web fonts fetched by the pages: the site works offline
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.suggest

nav:
  - Home: index.md
  - Guide:
      - Model and API overview: guide/model.md
      - Dynamics and integrators: guide/dynamics.md
      - Statics and modes: guide/statics.md
      - Contact, friction, feeding and fluid: guide/contact.md
      - Gradients: guide/gradients.md
      - Speed, precision and compilation: guide/performance.md
      - Command line: guide/cli.md
      - Limits and hard cases: guide/limits.md
  - Theory: theory.md
  - Scene files: scene_files.md
  - Tutorials:
      - P1 and P2 cantilevers: tutorials/cantilever.md
      - Steering by a uniform field: tutorials/design_steering.md
      - Moving magnet path: tutorials/design_magnet_path.md
      - Stiffness profile: tutorials/design_stiffness.md
      - Magnetisation profile: tutorials/design_magnetisation.md
      - Material identification: tutorials/identify_material.md
      - Inverse statics: tutorials/inverse_statics.md
      - Multi-start search (64 designs, one call): tutorials/multistart_search.md
      - Catheter navigation through a bifurcation: tutorials/catheter_navigation.md
      - Coil currents of an eight-coil system: tutorials/design_coil_currents.md
  - Batches on many devices: distributed.md
  - Benchmarks: benchmarks.md
  - API reference: reference/

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      use_pygments: true

plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_pages.py
  - literate-nav:
      nav_file: SUMMARY.md
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/_ext/rst_roles.py
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_symbol_type_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: true
            merge_init_into_class: true
            heading_level: 2

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
