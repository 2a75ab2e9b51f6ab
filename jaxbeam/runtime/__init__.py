"""How programs are compiled and reported: XLA options and jit wrappers (:mod:`.xla_options`), the
persistent compilation cache (:mod:`.compilation_cache`), float32 round-off checks
(:mod:`.precision`) and progress bars (:mod:`.progress`). Imports nothing else of jaxbeam.
"""
