"""The module paths of the flat layout (``jaxbeam.lie``, ``jaxbeam.scenefile`` ...), kept working for
one release after the modules moved into their layer packages (``jaxbeam.geometry.lie``,
``jaxbeam.io.scenefile`` ...).

An old path resolves to the moved module itself (one module object, so ``isinstance`` checks and
monkeypatching agree), through a finder on ``sys.meta_path``; importing it warns with a
``DeprecationWarning`` that names the new path. Submodules exported as namespaces
(``jaxbeam.lie``, ``jaxbeam.units`` ..., the entries of the package's ``_EXPORTS`` that name a
module) are public spellings, not old ones: they resolve without a warning.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: layer package -> the modules that moved into it from the package's top level
LAYERS = {
    "geometry": ("lie", "strain_map", "poses"),
    "solvers": ("blocktri", "newton"),
    "environment": ("fields", "loads", "boundary", "obstacles", "mesh_sdf", "contact", "fluid",
                    "coils", "magnets", "axisym", "elliptic", "bounds"),
    "model": ("rod", "constraints", "energy", "scene", "devices", "diagnostics"),
    "integrators": ("planar", "stability", "outcome"),
    "io": ("scenefile", "results", "vtk", "plot", "cases", "units"),
    "runtime": ("xla_options", "compilation_cache", "precision", "progress"),
}

#: old module name (relative to the package) -> new one
MOVED = {m: f"{layer}.{m}" for layer, ms in LAYERS.items() for m in ms}


class _OldPaths(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def __init__(self, package, quiet):
        self.package = package
        self.quiet = set(quiet)

    def find_spec(self, fullname, path=None, target=None):
        head, _, old = fullname.partition(".")
        if head != self.package or old not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        old = spec.name.partition(".")[2]
        new = f"{self.package}.{MOVED[old]}"
        if old not in self.quiet:
            warnings.warn(f"{spec.name} moved to {new}; the old path works for one more release",
                          DeprecationWarning, stacklevel=2)
        return importlib.import_module(new)

    def exec_module(self, module):
        pass  # the moved module ran when it was imported


def install(package: str, namespaces) -> None:
    """Resolve ``package.<old>`` to its new module (``namespaces``: old names that are public)."""
    if not any(isinstance(f, _OldPaths) and f.package == package for f in sys.meta_path):
        sys.meta_path.append(_OldPaths(package, [n for n in namespaces if n in MOVED]))
