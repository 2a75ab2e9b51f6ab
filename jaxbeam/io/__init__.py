"""Input and output: scene files (:mod:`.scenefile`, with :mod:`.units`), the shared benchmark cases
(:mod:`.cases`), results files (:mod:`.results`), VTK export (:mod:`.vtk`) and pictures
(:mod:`.plot`). Above :func:`jaxbeam.simulate` and the statics: it runs them.
"""
