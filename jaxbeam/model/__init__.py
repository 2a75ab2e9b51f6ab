"""The rod and its mechanics: cross-sections and materials (:mod:`.rod`), energies and forces
(:mod:`.energy`), the inextensible constraint (:mod:`.constraints`), the assembled problem
(:mod:`.scene`), magnetic devices built from a rod and magnets (:mod:`.devices`) and the energy
and momentum diagnostics (:mod:`.diagnostics`).
"""
