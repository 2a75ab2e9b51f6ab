"""What acts on the rod from outside: supports and prescribed motions (:mod:`.boundary`), loads
(:mod:`.loads`), magnetic fields and their sources (:mod:`.fields`, :mod:`.coils`,
:mod:`.magnets`, with :mod:`.axisym` and :mod:`.elliptic` for the closed forms, :mod:`.bounds` for
hardware limits), walls and vessels (:mod:`.obstacles`, :mod:`.mesh_sdf`), contact with friction
(:mod:`.contact`) and the surrounding fluid (:mod:`.fluid`). Imports only geometry and runtime.
"""
