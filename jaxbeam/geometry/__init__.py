"""Geometry of the rod's configuration space, SE(3) = R^3 x SO(3): the rotation group's maps and
their derivatives (:mod:`.lie`), the closed-form strain map of an element and its tangents
(:mod:`.strain_map`), and rigid poses as functions of time (:mod:`.poses`). The lowest layer: it
imports nothing else of jaxbeam.
"""
