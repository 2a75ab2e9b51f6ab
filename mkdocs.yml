site_name: jaxbeam
site_description: Differentiable geometrically exact 3D beams (Cosserat rods) in JAX
docs_dir: docs
nav:
  - Home: index.md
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
