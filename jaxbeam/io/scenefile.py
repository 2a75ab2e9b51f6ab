"""Scene files: a plain, validated description of a simulation in TOML or JSON.

:func:`load_scene` reads a ``.toml`` or ``.json`` file (``tomllib`` / ``json`` only: nothing in a
file is ever evaluated), checks every key and value, and returns a :class:`SceneSpec` holding the
normalised description (defaults filled in, numbers as floats, arrays as nested lists).
``SceneSpec.build()`` makes the Python objects ``(Scene, integrator, RunSettings)``;
:func:`save_scene` writes the description back, so ``spec → file → spec`` is exact.

Every problem in a file is collected first and reported together in one :class:`SceneFileError`
(a ``ValueError``) that names each key path, the value found and what was expected (with units).
The schema and its units (SI throughout) are in ``docs/scene_files.md``.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import tomllib
from pathlib import Path

import numpy as np

__all__ = [
    "SceneFileError",
    "SceneSpec",
    "RunSettings",
    "load_scene",
    "loads_scene",
    "save_scene",
    "dumps_scene",
    "dump_toml",
    "INTEGRATORS",
    "UNITS",
    "warn_strong_field",
]

#: Units of every physical key (documentation and error messages). Arrays share their key's unit.
UNITS = {
    "rod.length": "m", "rod.origin": "m", "rod.direction": "1 (direction, normalised)",
    "rod.shear_correction": "1", "rod.section.radius": "m", "rod.section.outer_radius": "m",
    "rod.section.inner_radius": "m", "rod.section.width": "m", "rod.section.height": "m",
    "rod.material.E": "Pa", "rod.material.G": "Pa", "rod.material.nu": "1", "rod.material.rho": "kg/m³",
    "rod.magnetisation.M": "A/m", "rod.magnetisation.mu": "A·m (dipole moment per length)",
    "rod.rest_shape.radius": "m", "rod.rest_shape.angle": "rad", "rod.rest_shape.normal": "1 (direction)",
    "rod.rest_shape.positions": "m", "rod.rest_shape.frames": "1 (rotation matrices)",
    "fields.b0": "T", "fields.gradient": "T/m", "fields.origin": "m",
    "boundary.motion.times": "s", "boundary.motion.positions": "m", "boundary.motion.rotations": "1 (rotation matrices)",
    "gravity.g": "m/s²", "fields.b": "T", "fields.values": "T", "fields.times": "s",
    "fields.position": "m", "fields.moment": "A·m²", "loads.force": "N", "loads.moment": "N·m",
    "loads.f": "N/m", "loads.tau": "N·m/m", "loads.scale.times": "s", "loads.scale.values": "1",
    "boundary.position": "m", "boundary.rotation": "1 (rotation matrix)",
    "damping.F": "N·s", "damping.G": "N·m²·s", "damping.alpha": "s",
    "drag.c": "N·s/m²", "drag.c_rot": "N·s", "integrator.dt": "s",
    "output.t_end": "s", "output.t0": "s", "output.save_interval": "s", "output.save_times": "s",
    "contact.radius": "m", "contact.stiffness": "N/m² (force per length per penetration)", "contact.width": "m",
    "contact.tolerance": "m", "contact.load": "N/m", "contact.friction.axial": "1", "contact.friction.transverse": "1",
    "contact.friction.stick_velocity": "m/s", "contact.obstacles.point": "m", "contact.obstacles.normal": "1 (direction)",
    "contact.obstacles.centre": "m", "contact.obstacles.radius": "m", "contact.obstacles.a": "m",
    "contact.obstacles.b": "m", "contact.obstacles.axis": "1 (direction)", "contact.obstacles.start": "1 (direction)",
    "contact.obstacles.bend_radius": "m", "contact.obstacles.angle": "rad", "contact.obstacles.smoothing": "m",
    "contact.obstacles.spacing": "m", "contact.obstacles.margin": "m", "contact.obstacles.scale": "m per file unit",
    "contact.obstacles.vessels.centreline": "m", "contact.obstacles.vessels.radius": "m",
    "fluid.density": "kg/m³", "fluid.viscosity": "Pa·s", "fluid.radius": "m", "fluid.c_normal": "N·s/m²",
    "fluid.c_tangential": "N·s/m²", "fluid.drag_coefficient": "1",
}

#: Integrator kinds → class names looked up in ``jaxbeam.integrators`` (then ``jaxbeam``).
INTEGRATORS = {
    "explicit_lgvi": "ExplicitLGVI",
    "generalized_alpha": "GeneralizedAlpha",
    "implicit_midpoint": "ImplicitMidpoint",
}

_SECTIONS = {
    "circular": ("radius",),
    "tube": ("outer_radius", "inner_radius"),
    "rectangular": ("width", "height"),
}
_FIELDS = {
    "uniform": ({"b"}, set()),
    "piecewise_linear": ({"times", "values"}, set()),
    "spline": ({"times", "values"}, set()),
    "dipole": ({"position", "moment"}, {"times"}),
    "gradient": ({"b0", "gradient"}, {"origin"}),
}
_LOADS = {
    "end_force": ("force", {"end", "follower", "scale"}),
    "end_moment": ("moment", {"end", "follower", "scale"}),
    "distributed_force": ("f", {"follower", "scale"}),
    "distributed_torque": ("tau", {"follower", "scale"}),
}
_BCS = {"free": set(), "pinned": {"position"}, "clamped": {"position", "rotation", "motion"}}
_MODELS = {"simo_reissner", "kirchhoff"}
_REST = {"straight": set(), "arc": {"radius", "angle", "normal"}, "nodes": {"positions", "frames"}}
_TOP = {"meta", "rod", "gravity", "fields", "loads", "boundary", "damping", "drag", "contact", "fluid", "integrator",
        "output", "coil_system", "magnets", "device"}
#: obstacle kinds → (required keys, optional keys) of ``[[contact.obstacles]]``
_OBSTACLES = {
    "half_space": (("point", "normal"), ()),
    "sphere": (("centre", "radius"), ()),
    "capsule": (("a", "b", "radius"), ()),
    "cylinder": (("a", "b", "radius"), ()),
    "tube": (("a", "b", "radius"), ("capped",)),
    "torus_section": (("centre", "axis", "start", "bend_radius", "radius", "angle"), ()),
    "vessel_tree": (("vessels",), ("smoothing",)),
    "mesh": (("file",), ("spacing", "resolution", "margin", "lumen", "scale")),
}
_REQUIRED_TOP = {"rod", "integrator", "output"}


class SceneFileError(ValueError):
    """A scene file failed validation; ``problems`` lists ``(key_path, found, expected)``."""

    def __init__(self, problems, source="scene"):
        self.problems = list(problems)
        lines = [f"{source}: {len(self.problems)} problem(s):"]
        for path, found, expected in self.problems:
            lines.append(f"  - {path}: found {found}; expected {expected}")
        super().__init__("\n".join(lines))


_MISSING = object()


def _show(v):
    if v is _MISSING:
        return "nothing (key missing)"
    s = json.dumps(v) if not isinstance(v, float) else repr(v)
    return s if len(s) <= 80 else s[:77] + "..."


def _unit(path):
    key = ".".join(p.split("[")[0] for p in path.split("."))
    u = UNITS.get(key)
    if u is None:
        parts = key.split(".")
        u = UNITS.get(parts[0] + "." + parts[-1])
    return f" in {u}" if u else ""


class _V:
    """Collects problems; every getter returns a normalised value or None (problem recorded)."""

    def __init__(self):
        self.problems = []

    def err(self, path, found, expected):
        if found is _MISSING:  # a required key is missed by its table and by its getter: report it once, as the getter says
            self.problems = [p for p in self.problems if not (p[0] == path and p[1] == _show(_MISSING))]
        self.problems.append((path, _show(found), expected))
        return None

    def table(self, d, path, allowed, required=()):
        if not isinstance(d, dict):
            self.err(path, d, "a table")
            return None
        for k in d:
            if k not in allowed:
                self.err(f"{path}.{k}" if path else k, d[k], f"no such key (allowed: {', '.join(sorted(allowed))})")
        for k in required:
            if k not in d:
                self.err(f"{path}.{k}" if path else k, _MISSING, "a value (required key)")
        return d

    def num(self, d, key, path, *, default=_MISSING, low=None, low_open=True, high=None, high_open=False, integer=False):
        v = d.get(key, default) if isinstance(d, dict) else default
        p = f"{path}.{key}"
        if v is _MISSING:
            return self.err(p, v, f"a number{_unit(p)} (required key)")
        if v is None:
            return None
        return self.scalar(v, p, low=low, low_open=low_open, high=high, high_open=high_open, integer=integer)

    def scalar(self, v, p, *, low=None, low_open=True, high=None, high_open=False, integer=False):
        if integer:
            if isinstance(v, bool) or not isinstance(v, int):
                return self.err(p, v, "an integer")
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            hint = " (units are not parsed from strings: give the bare number in SI units)" if isinstance(v, str) else ""
            return self.err(p, v, f"a number{_unit(p)}{hint}")
        if not integer:
            v = float(v)
            if not math.isfinite(v):
                return self.err(p, v, f"a finite number{_unit(p)}")
        if low is not None and (v <= low if low_open else v < low):
            rel = ">" if low_open else "≥"
            return self.err(p, v, f"a number {rel} {low}{_unit(p)}")
        if high is not None and (v >= high if high_open else v > high):
            rel = "<" if high_open else "≤"
            return self.err(p, v, f"a number {rel} {high}{_unit(p)}")
        return v

    def array(self, d, key, path, shapes, *, default=_MISSING, nonneg=False, positive=False, what=None):
        """A number or nested list with one of ``shapes`` (tuples; None entries mean 'any ≥ 1')."""
        v = d.get(key, default) if isinstance(d, dict) else default
        p = f"{path}.{key}"
        shown = " or ".join("scalar" if s == () else str(s).replace("None", "K") for s in shapes)
        if v is _MISSING:
            return self.err(p, v, f"{what or 'an array'} of shape {shown}{_unit(p)} (required key)")
        if v is None:
            return None
        a = _to_array(v)
        if a is None:
            return self.err(p, v, f"numbers{_unit(p)} (a number or rectangular nested list of numbers, shape {shown})")
        ok = any(len(s) == a.ndim and all(x is None or x == y for x, y in zip(s, a.shape)) for s in shapes)
        if not ok or (a.ndim and 0 in a.shape):
            return self.err(p, v, f"shape {shown}; got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            return self.err(p, v, "finite numbers")
        if positive and np.any(a <= 0):
            return self.err(p, v, f"positive values{_unit(p)}")
        if nonneg and np.any(a < 0):
            return self.err(p, v, f"non-negative values{_unit(p)}")
        return a.tolist() if a.ndim else float(a)

    def choice(self, d, key, path, options, default=_MISSING):
        v = d.get(key, default) if isinstance(d, dict) else default
        p = f"{path}.{key}"
        if v is _MISSING:
            return self.err(p, v, f"one of {sorted(options)} (required key)")
        if not isinstance(v, str) or v not in options:
            return self.err(p, v, f"one of {sorted(options)}")
        return v

    def boolean(self, d, key, path, default):
        v = d.get(key, default)
        if not isinstance(v, bool):
            return self.err(f"{path}.{key}", v, "true or false")
        return v


def _to_array(v):
    def ok(x):
        if isinstance(x, list):
            return all(ok(y) for y in x)
        return isinstance(x, (int, float)) and not isinstance(x, bool)

    if not ok(v):
        return None
    try:
        return np.asarray(v, dtype=float)
    except (ValueError, TypeError):  # ragged
        return None


# ---------------------------------------------------------------------------------------- spec
@dataclasses.dataclass(frozen=True)
class RunSettings:
    """Run settings from ``[output]``: times in s; ``save_times`` includes ``t0``."""

    t0: float
    t_end: float
    dt: float
    save_times: np.ndarray
    chunk_saves: int

    @property
    def n_steps(self) -> int:
        return int(round((self.t_end - self.t0) / self.dt))


@dataclasses.dataclass(frozen=True, eq=False)
class SceneSpec:
    """A validated, normalised scene description (plain dicts/lists/floats, see the docs)."""

    data: dict
    source_text: str | None = None
    source_format: str | None = None
    base_dir: str | None = None  # the scene file's folder: relative file names (meshes) are read from it

    def __eq__(self, other):
        return isinstance(other, SceneSpec) and self.data == other.data

    def __getitem__(self, key):
        return self.data[key]

    def to_dict(self) -> dict:
        return copy.deepcopy(self.data)

    @classmethod
    def from_dict(cls, d: dict, source="scene") -> SceneSpec:
        """Validate a plain dict (the parsed file) and return the normalised spec."""
        return cls(_validate(d, source))

    def replace(self, **paths) -> SceneSpec:
        """A re-validated copy with keys changed: ``spec.replace(**{"rod.n_elements": 5})``."""
        d = self.to_dict()
        for path, v in paths.items():
            *head, last = path.split(".")
            node = d
            for k in head:
                node = node.setdefault(k, {})
            node[last] = v
        return SceneSpec.from_dict(d)

    def text(self, fmt="toml") -> str:
        """The file text (the source text when loaded and unchanged, else freshly written)."""
        return dumps_scene(self, fmt)

    def build(self, dtype=None):
        """``(Scene, integrator, RunSettings)`` from the description."""
        return _build(self.data, dtype, base_dir=self.base_dir)

    def build_scene(self, dtype=None):
        """Only the :class:`jaxbeam.Scene` (works when the integrator is not installed)."""
        return _build(self.data, dtype, scene_only=True, base_dir=self.base_dir)

    def run_settings(self) -> RunSettings:
        return _run_settings(self.data["output"], self.data["integrator"]["dt"])


# ---------------------------------------------------------------------------------------- validation
def _validate(d, source="scene"):
    V = _V()
    if not isinstance(d, dict):
        raise SceneFileError([("(top level)", _show(d), "a table")], source)
    V.table(d, "", _TOP, _REQUIRED_TOP)
    out = {}
    # meta
    meta = d.get("meta", {})
    if V.table(meta, "meta", {"name", "description", "units"}) is not None:
        m = {}
        for k in ("name", "description"):
            if k in meta:
                if not isinstance(meta[k], str):
                    V.err(f"meta.{k}", meta[k], "a string")
                else:
                    m[k] = meta[k]
        u = meta.get("units", "SI")
        if u != "SI":
            V.err("meta.units", u, '"SI" (all values are in SI base units: m, kg, s, A, T, Pa, N)')
        m["units"] = "SI"
        out["meta"] = m
    # rod
    rod = d.get("rod", {})
    n = None
    if V.table(rod, "rod", {"length", "n_elements", "origin", "direction", "shear_correction", "section", "material", "magnetisation", "dtype", "model", "rest_shape"}, ("length", "n_elements", "section", "material")) is not None:
        r = {}
        r["length"] = V.num(rod, "length", "rod", low=0)
        n = r["n_elements"] = V.num(rod, "n_elements", "rod", integer=True, low=1, low_open=False)
        N = n if isinstance(n, int) else None
        r["origin"] = V.array(rod, "origin", "rod", [(3,)], default=[0.0, 0.0, 0.0])
        dvec = V.array(rod, "direction", "rod", [(3,)], default=[1.0, 0.0, 0.0])
        if dvec is not None and np.linalg.norm(dvec) == 0:
            dvec = V.err("rod.direction", dvec, "a non-zero 3-vector")
        r["direction"] = dvec
        per = [(), (N,)]
        r["shear_correction"] = V.array(rod, "shear_correction", "rod", per, default=1.0, positive=True)
        r["dtype"] = V.choice(rod, "dtype", "rod", {"float64", "float32"}, default="float64")
        r["model"] = V.choice(rod, "model", "rod", _MODELS, default="simo_reissner")
        if "rest_shape" in rod:
            rs = r["rest_shape"] = _rest_shape(V, rod["rest_shape"], "rod.rest_shape", N)
            Lrs = None
            if rs and rs["kind"] == "arc" and None not in (rs["radius"], rs["angle"]):
                Lrs = rs["radius"] * rs["angle"]
            elif rs and rs["kind"] == "nodes" and rs.get("positions") is not None:
                Lrs = float(np.sum(np.linalg.norm(np.diff(np.asarray(rs["positions"]), axis=0), axis=1)))
            if Lrs is not None and r["length"] is not None and abs(Lrs - r["length"]) > 1e-9 * max(Lrs, r["length"]):
                V.err("rod.length", r["length"], f"the length of rod.rest_shape ({Lrs!r} m: radius·angle or the sum of the chords)")
        # section
        sec = rod.get("section", {})
        if V.table(sec, "rod.section", {"kind", *{k for v in _SECTIONS.values() for k in v}}, ("kind",)) is not None:
            kind = V.choice(sec, "kind", "rod.section", set(_SECTIONS))
            s = {"kind": kind}
            if kind is not None:
                for k in sec:
                    if k != "kind" and k not in _SECTIONS[kind]:
                        V.err(f"rod.section.{k}", sec[k], f"no such key for kind {kind!r} (allowed: {', '.join(_SECTIONS[kind])})")
                for k in _SECTIONS[kind]:
                    nonneg = k == "inner_radius"
                    dflt = 0.0 if nonneg else _MISSING
                    s[k] = V.array(sec, k, "rod.section", per, default=dflt, positive=not nonneg, nonneg=nonneg)
                if kind == "tube" and s["outer_radius"] is not None and s["inner_radius"] is not None:
                    if np.any(np.asarray(s["inner_radius"]) >= np.asarray(s["outer_radius"])):
                        V.err("rod.section.inner_radius", s["inner_radius"], "values smaller than rod.section.outer_radius")
            r["section"] = s
        # material
        mat = rod.get("material", {})
        if V.table(mat, "rod.material", {"E", "nu", "G", "rho"}, ("E", "rho")) is not None:
            mm = {"E": V.array(mat, "E", "rod.material", per, positive=True),
                  "rho": V.array(mat, "rho", "rod.material", per, positive=True)}
            if ("nu" in mat) == ("G" in mat):
                V.err("rod.material.nu", mat.get("nu", _MISSING), "exactly one of rod.material.nu (Poisson ratio) or rod.material.G (shear modulus, Pa)")
            elif "nu" in mat:
                nu = V.array(mat, "nu", "rod.material", per)
                if nu is not None and (np.any(np.asarray(nu) <= -1) or np.any(np.asarray(nu) > 0.5)):
                    nu = V.err("rod.material.nu", nu, "Poisson ratio in (-1, 0.5]")
                mm["nu"] = nu
            else:
                mm["G"] = V.array(mat, "G", "rod.material", per, positive=True)
            r["material"] = mm
        # magnetisation
        mag = rod.get("magnetisation")
        if mag is not None and V.table(mag, "rod.magnetisation", {"kind", "M", "mu"}, ("kind",)) is not None:
            kind = V.choice(mag, "kind", "rod.magnetisation", {"axial", "vector", "dipole_per_length"})
            g = {"kind": kind}
            need = {"axial": "M", "vector": "M", "dipole_per_length": "mu"}.get(kind)
            shapes = {"axial": per, "vector": [(3,), (N, 3)], "dipole_per_length": [(3,), (N, 3)]}.get(kind)
            if kind is not None:
                for k in mag:
                    if k not in ("kind", need):
                        V.err(f"rod.magnetisation.{k}", mag[k], f"no such key for kind {kind!r} (use {need})")
                g[need] = V.array(mag, need, "rod.magnetisation", shapes)
            r["magnetisation"] = g
        out["rod"] = r
    N = n if isinstance(n, int) else None
    # gravity
    if "gravity" in d:
        g = d["gravity"]
        if V.table(g, "gravity", {"g"}, ("g",)) is not None:
            out["gravity"] = {"g": V.array(g, "g", "gravity", [(3,)])}
    # fields
    fl = d.get("fields", [])
    if not isinstance(fl, list):
        V.err("fields", fl, "an array of tables ([[fields]])")
        fl = []
    out["fields"] = [_field(V, f, f"fields[{i}]") for i, f in enumerate(fl)]
    _magnetics(V, d, out)  # [coil_system], [[magnets]], [device]: the magnetic hardware section below
    # loads
    ll = d.get("loads", [])
    if not isinstance(ll, list):
        V.err("loads", ll, "an array of tables ([[loads]])")
        ll = []
    out["loads"] = [_load(V, f, f"loads[{i}]", N) for i, f in enumerate(ll)]
    # boundary
    b = d.get("boundary", {})
    if V.table(b, "boundary", {"left", "right"}) is not None:
        out["boundary"] = {side: _bc(V, b.get(side, dflt), f"boundary.{side}") for side, dflt in (("left", "clamped"), ("right", "free"))}
    # damping
    if "damping" in d:
        dm = d["damping"]
        if V.table(dm, "damping", {"kind", "F", "G", "alpha"}, ("kind",)) is not None:
            kind = V.choice(dm, "kind", "damping", {"kelvin_voigt"})
            shapes = [(), (3,), (N, 3)]
            if "alpha" in dm:
                if "F" in dm or "G" in dm:
                    V.err("damping.alpha", dm["alpha"], "either damping.alpha or damping.F and damping.G, not both")
                out["damping"] = {"kind": kind, "alpha": V.num(dm, "alpha", "damping", low=0, low_open=False)}
            else:
                out["damping"] = {"kind": kind, "F": V.array(dm, "F", "damping", shapes, nonneg=True),
                                  "G": V.array(dm, "G", "damping", shapes, nonneg=True)}
    if "drag" in d:
        dr = d["drag"]
        if V.table(dr, "drag", {"c", "c_rot"}) is not None:
            shapes = [(), (None if N is None else N + 1,)]
            out["drag"] = {"c": V.array(dr, "c", "drag", shapes, default=0.0, nonneg=True),
                           "c_rot": V.array(dr, "c_rot", "drag", shapes, default=0.0, nonneg=True)}
    if "contact" in d:
        out["contact"] = _contact(V, d["contact"], "contact", N)
    if "fluid" in d:
        fd = d["fluid"]
        keys = {"density", "viscosity", "radius", "c_normal", "c_tangential", "drag_coefficient"}
        if V.table(fd, "fluid", keys, ("radius",)) is not None:
            f = {"radius": V.array(fd, "radius", "fluid", [(), (N,)], positive=True),
                 "density": V.num(fd, "density", "fluid", default=1060.0, low=0, low_open=False),
                 "viscosity": V.num(fd, "viscosity", "fluid", default=3.5e-3, low=0, low_open=False),
                 "drag_coefficient": V.num(fd, "drag_coefficient", "fluid", default=0.0, low=0, low_open=False)}
            for k in ("c_normal", "c_tangential"):
                if k in fd:
                    f[k] = V.num(fd, k, "fluid", low=0, low_open=False)
            out["fluid"] = f
    # integrator
    it = d.get("integrator", {})
    dt = None
    if V.table(it, "integrator", {"kind", "dt", "options"}, ("kind", "dt")) is not None:
        kind = V.choice(it, "kind", "integrator", set(INTEGRATORS))
        dt = V.num(it, "dt", "integrator", low=0)
        opts = it.get("options", {})
        o = {}
        if V.table(opts, "integrator.options", set(opts) if isinstance(opts, dict) else set()) is not None:
            allowed = _integrator_options(kind)
            for k, v in opts.items():
                if allowed is not None and k not in allowed:
                    V.err(f"integrator.options.{k}", v, f"an option of {INTEGRATORS[kind]} ({', '.join(sorted(allowed))})")
                elif not isinstance(v, (bool, int, float, str)):
                    V.err(f"integrator.options.{k}", v, "a number, boolean or string")
                else:
                    o[k] = v
        out["integrator"] = {"kind": kind, "dt": dt, "options": o}
    # output
    op = d.get("output", {})
    if V.table(op, "output", {"t_end", "t0", "save_every", "save_interval", "save_times", "chunk_saves"}, ("t_end",)) is not None:
        t0 = V.num(op, "t0", "output", default=0.0)
        t_end = V.num(op, "t_end", "output", low=t0 if t0 is not None else None)
        o = {"t0": t0, "t_end": t_end}
        given = [k for k in ("save_every", "save_interval", "save_times") if k in op]
        if len(given) > 1:
            V.err(f"output.{given[1]}", op[given[1]], f"only one of output.save_every / save_interval / save_times (also found {given[0]})")
        elif given:
            k = given[0]
            if k == "save_every":
                o[k] = V.num(op, k, "output", integer=True, low=1, low_open=False)
            elif k == "save_interval":
                o[k] = V.num(op, k, "output", low=0)
            else:
                o[k] = V.array(op, k, "output", [(None,)])
        o["chunk_saves"] = V.num(op, "chunk_saves", "output", integer=True, low=1, low_open=False, default=10)
        if None not in (t0, t_end, dt):
            _check_grid(V, o, dt)
        out["output"] = o
    if V.problems:
        raise SceneFileError(V.problems, source)
    return out


def _contact(V, c, p, N):
    """``[contact]``: rod radius, penalty (stiffness and width, or tolerance/load for
    ``Contact.for_rod``), Gauss points, ``[contact.friction]`` and ``[[contact.obstacles]]``."""
    keys = {"radius", "stiffness", "width", "tolerance", "load", "n_points", "friction", "obstacles"}
    if V.table(c, p, keys, ("radius", "obstacles")) is None:
        return None
    out = {"radius": V.array(c, "radius", p, [(), (N,)], positive=True)}
    if ("stiffness" in c) != ("width" in c):
        V.err(f"{p}.stiffness", c.get("stiffness", _MISSING), f"both {p}.stiffness and {p}.width, or neither "
              "(then set from the rod by contact.tolerance and contact.load)")
    for k in ("stiffness", "width", "tolerance", "load"):
        if k in c:
            out[k] = V.num(c, k, p, low=0)
    out["n_points"] = V.num(c, "n_points", p, integer=True, low=1, low_open=False, default=3)
    if "friction" in c:
        fr = c["friction"]
        if V.table(fr, f"{p}.friction", {"axial", "transverse", "stick_velocity"}, ("axial",)) is not None:
            ax = V.num(fr, "axial", f"{p}.friction", low=0, low_open=False)
            out["friction"] = {"axial": ax, "transverse": V.num(fr, "transverse", f"{p}.friction", low=0, low_open=False,
                                                                default=ax),
                               "stick_velocity": V.num(fr, "stick_velocity", f"{p}.friction", low=0, default=1e-4)}
    obs = c.get("obstacles", [])
    if not isinstance(obs, list) or not obs:
        V.err(f"{p}.obstacles", obs, "a non-empty array of tables ([[contact.obstacles]])")
        return out
    out["obstacles"] = [_obstacle(V, o, f"{p}.obstacles[{i}]") for i, o in enumerate(obs)]
    return out


def _obstacle(V, o, p):
    if not isinstance(o, dict):
        return V.err(p, o, "a table")
    kind = V.choice(o, "kind", p, set(_OBSTACLES))
    if kind is None:
        return None
    req, opt = _OBSTACLES[kind]
    V.table(o, p, {"kind", *req, *opt}, req)
    out = {"kind": kind}
    for k in req + opt:
        if k not in o:
            continue
        if k == "vessels":
            vs = o[k]
            if not isinstance(vs, list) or not vs:
                V.err(f"{p}.vessels", vs, "a non-empty array of tables with centreline (P, 3) and radius (P,)")
                continue
            lst = []
            for i, v in enumerate(vs):
                q = f"{p}.vessels[{i}]"
                if V.table(v, q, {"name", "centreline", "radius"}, ("centreline", "radius")) is None:
                    continue
                cl = V.array(v, "centreline", q, [(None, 3)])
                P = len(cl) if cl is not None else None
                r = V.array(v, "radius", q, [(), (P,)], positive=True, what="radii along the centreline (radius > 0)")
                if cl is not None and len(cl) < 2:
                    V.err(f"{q}.centreline", cl, "at least 2 points")
                e = {"centreline": cl, "radius": r}
                if isinstance(v.get("name"), str):
                    e["name"] = v["name"]
                lst.append(e)
            out["vessels"] = lst
        elif k in ("capped", "lumen"):
            out[k] = V.boolean(o, k, p, False)
        elif k == "file":
            if not isinstance(o[k], str) or not o[k].strip():
                V.err(f"{p}.file", o[k], "the name of an STL/OBJ/PLY mesh file (relative to the scene file)")
            else:
                out[k] = o[k]
        elif k == "resolution":
            out[k] = V.num(o, k, p, low=4, low_open=False, integer=True)
        elif k in ("point", "normal", "centre", "a", "b", "axis", "start"):
            out[k] = V.array(o, k, p, [(3,)])
        else:
            out[k] = V.num(o, k, p, low=0, low_open=(k != "smoothing"))
    return out


def _build_mesh(o, p, base_dir):
    """A :class:`~jaxbeam.environment.mesh_sdf.MeshObstacle` from a ``kind = "mesh"`` table (the file name
    relative to the scene file's folder, or to the working directory for scenes given as text)."""
    from ..environment.mesh_sdf import MeshObstacle

    path = Path(o["file"])
    if not path.is_absolute() and base_dir is not None:
        path = Path(base_dir) / path
    if not path.is_file():
        raise SceneFileError([(f"{p}.file", repr(o["file"]), f"an existing mesh file (looked for {path.name!r} in "
                                                                  f"{'the scene file' if base_dir else 'the working'} folder)")])
    kw = {k: o[k] for k in ("spacing", "resolution", "margin", "lumen", "scale") if k in o}
    return MeshObstacle(str(path), **kw)


def _build_contact(c, rod, A_, base_dir=None):
    from ..environment import obstacles as O
    from ..environment.contact import Contact, Friction

    obs = []
    for i, o in enumerate(c["obstacles"]):
        k = o["kind"]
        if k == "mesh":
            obs.append(_build_mesh(o, f"contact.obstacles[{i}]", base_dir))
        elif k == "half_space":
            obs.append(O.HalfSpace(A_(o["point"]), A_(o["normal"])))
        elif k == "sphere":
            obs.append(O.Sphere(A_(o["centre"]), A_(o["radius"])))
        elif k in ("capsule", "cylinder"):
            obs.append({"capsule": O.Capsule, "cylinder": O.Cylinder}[k](A_(o["a"]), A_(o["b"]), A_(o["radius"])))
        elif k == "tube":
            obs.append(O.Tube(A_(o["a"]), A_(o["b"]), A_(o["radius"]), capped=o.get("capped", False)))
        elif k == "torus_section":
            obs.append(O.TorusSection(A_(o["centre"]), A_(o["axis"]), A_(o["start"]), A_(o["bend_radius"]),
                                      A_(o["radius"]), A_(o["angle"])))
        else:
            obs.append(O.VesselTree([A_(v["centreline"]) for v in o["vessels"]], [A_(v["radius"]) for v in o["vessels"]],
                                    smoothing=o.get("smoothing")))
    fr = c.get("friction")
    friction = None if fr is None else Friction(A_(fr["axial"]), A_(fr["transverse"]), A_(fr["stick_velocity"]))
    if "stiffness" in c:
        return Contact(tuple(obs), A_(c["radius"]), A_(c["stiffness"]), A_(c["width"]), friction=friction,
                       n_points=c["n_points"])
    return Contact.for_rod(rod, tuple(obs), A_(c["radius"]), tolerance=c.get("tolerance"), load=c.get("load"),
                           friction=friction, n_points=c["n_points"])


def _build_fluid(f, A_):
    from ..environment.fluid import Fluid

    return Fluid(A_(f["radius"]), A_(f["density"]), A_(f["viscosity"]),
                 c_tangential=None if "c_tangential" not in f else A_(f["c_tangential"]),
                 c_normal=None if "c_normal" not in f else A_(f["c_normal"]), drag_coefficient=A_(f["drag_coefficient"]))


def _check_grid(V, o, dt):
    t0, t1 = o["t0"], o["t_end"]
    n = (t1 - t0) / dt
    if abs(n - round(n)) > 1e-6 or round(n) < 1:
        V.err("output.t_end", t1, f"t0 + a positive whole number of steps integrator.dt = {dt!r} s ((t_end − t0)/dt = {n:.6g})")
        return
    n = int(round(n))
    if o.get("save_every") is not None and n % o["save_every"]:
        V.err("output.save_every", o["save_every"], f"a divisor of the number of steps {n}")
    if o.get("save_interval") is not None:
        k = o["save_interval"] / dt
        if abs(k - round(k)) > 1e-6 or round(k) < 1 or n % int(round(k)):
            V.err("output.save_interval", o["save_interval"], f"a whole number of steps dt = {dt!r} s that divides the run of {n} steps")
    if o.get("save_times") is not None:
        ts = np.asarray(o["save_times"])
        k = (ts - t0) / dt
        if np.any(np.abs(k - np.rint(k)) > 1e-6) or np.any(ts < t0) or np.any(ts > t1 + 1e-12 * abs(t1)) or np.any(np.diff(ts) <= 0):
            V.err("output.save_times", o["save_times"], f"ascending times in [t0, t_end] on the step grid t0 + k·dt (dt = {dt!r} s)")


def _integrator_options(kind):
    cls = integrator_class(kind)
    if cls is None:
        return None
    return {f.name for f in dataclasses.fields(cls)} - {"dt"}


def integrator_class(kind):
    """The integrator class a scene file's ``integrator.kind`` names, or ``None`` if this
    installation lacks it."""
    name = INTEGRATORS.get(kind)
    if name is None:
        return None
    from .. import integrators

    cls = getattr(integrators, name, None)
    if cls is None:
        import jaxbeam

        cls = getattr(jaxbeam, name, None)
    return cls


def _rest_shape(V, rs, p, N):
    if V.table(rs, p, {"kind", *{k for v in _REST.values() for k in v}}, ("kind",)) is None:
        return None
    kind = V.choice(rs, "kind", p, set(_REST))
    if kind is None:
        return None
    for k in rs:
        if k != "kind" and k not in _REST[kind]:
            V.err(f"{p}.{k}", rs[k], f"no such key for kind {kind!r} (allowed: {', '.join(sorted(_REST[kind])) or 'none'})")
    o = {"kind": kind}
    if kind == "arc":
        o["radius"] = V.num(rs, "radius", p, low=0)
        o["angle"] = V.num(rs, "angle", p, low=0)
        o["normal"] = V.array(rs, "normal", p, [(3,)], default=[0.0, 1.0, 0.0])
    elif kind == "nodes":
        M = None if N is None else N + 1
        P = o["positions"] = V.array(rs, "positions", p, [(M, 3)])
        if P is not None and np.any(np.linalg.norm(np.diff(np.asarray(P), axis=0), axis=1) == 0):
            V.err(f"{p}.positions", P, "distinct consecutive nodes (no zero-length element)")
        if "frames" in rs:
            o["frames"] = _rotations(V, V.array(rs, "frames", p, [(M, 3, 3)]), f"{p}.frames")
    return o


def _rotations(V, R, path):
    """``R`` (a validated (K, 3, 3) nested list or None) if every matrix is a rotation, else an error."""
    if R is None:
        return None
    a = np.asarray(R)
    if np.max(np.abs(np.einsum("nji,njk->nik", a, a) - np.eye(3))) > 1e-9 or np.any(np.abs(np.linalg.det(a) - 1) > 1e-9):
        return V.err(path, R, "rotation matrices (orthogonal, det +1)")
    return R


def _motion(V, m, p):
    if V.table(m, p, {"times", "positions", "rotations"}, ("times", "positions")) is None:
        return None
    t = V.array(m, "times", p, [(None,)])
    K = None if t is None else len(t)
    if t is not None and (K < 2 or np.any(np.diff(t) <= 0)):
        V.err(f"{p}.times", t, "at least 2 strictly increasing times in s")
    o = {"times": t, "positions": V.array(m, "positions", p, [(K, 3)])}
    if "rotations" in m:
        o["rotations"] = _rotations(V, V.array(m, "rotations", p, [(K, 3, 3)]), f"{p}.rotations")
    return o


def _scale(V, s, p):
    if s is None:
        return None
    if V.table(s, p, {"times", "values"}, ("times", "values")) is None:
        return None
    t = V.array(s, "times", p, [(None,)])
    v = V.array(s, "values", p, [(None,)])
    if t is not None and v is not None:
        if len(t) != len(v) or len(t) < 2:
            V.err(f"{p}.values", v, f"as many values as {p}.times ({len(t)}), at least 2")
        elif np.any(np.diff(t) <= 0):
            V.err(f"{p}.times", t, "strictly increasing times in s")
    return {"times": t, "values": v}


def _field(V, f, p):
    if V.table(f, p, {"kind", "b", "times", "values", "position", "moment", "b0", "gradient", "origin"}, ("kind",)) is None:
        return None
    kind = V.choice(f, "kind", p, set(_FIELDS))
    if kind is None:
        return None
    req, opt = _FIELDS[kind]
    for k in f:
        if k != "kind" and k not in req | opt:
            V.err(f"{p}.{k}", f[k], f"no such key for kind {kind!r} (allowed: {', '.join(sorted(req | opt))})")
    o = {"kind": kind}
    if kind == "uniform":
        o["b"] = V.array(f, "b", p, [(3,)])
    elif kind == "gradient":
        o["b0"] = V.array(f, "b0", p, [(3,)])
        G = o["gradient"] = V.array(f, "gradient", p, [(3, 3)])
        o["origin"] = V.array(f, "origin", p, [(3,)], default=[0.0, 0.0, 0.0])
        if G is not None:
            a = np.asarray(G)
            sc = max(np.max(np.abs(a)), 1e-300)
            if np.max(np.abs(a - a.T)) > 1e-9 * sc or abs(np.trace(a)) > 1e-9 * sc:
                V.err(f"{p}.gradient", G, "a symmetric, trace-free 3×3 gradient in T/m (∇×b = 0 and ∇·b = 0)")
    elif kind in ("piecewise_linear", "spline"):
        t = o["times"] = V.array(f, "times", p, [(None,)])
        K = len(t) if t is not None else None
        o["values"] = V.array(f, "values", p, [(K, 3)])
        if t is not None:
            if len(t) < 2 or np.any(np.diff(t) <= 0):
                V.err(f"{p}.times", t, "at least 2 strictly increasing times in s")
            elif kind == "spline" and np.ptp(np.diff(t)) > 1e-9 * (t[-1] - t[0]):
                V.err(f"{p}.times", t, "equally spaced times (the spline assumes a uniform grid)")
    else:
        t = V.array(f, "times", p, [(None,)], default=None)
        if t is None:
            o["position"] = V.array(f, "position", p, [(3,)])
            o["moment"] = V.array(f, "moment", p, [(3,)])
        else:
            o["times"] = t
            K = len(t)
            if K < 2 or np.any(np.diff(t) <= 0):
                V.err(f"{p}.times", t, "at least 2 strictly increasing times in s")
            o["position"] = V.array(f, "position", p, [(K, 3)])
            o["moment"] = V.array(f, "moment", p, [(3,), (K, 3)])
    return o


def _load(V, f, p, N):
    if V.table(f, p, {"kind", "force", "moment", "f", "tau", "end", "follower", "scale"}, ("kind",)) is None:
        return None
    kind = V.choice(f, "kind", p, set(_LOADS))
    if kind is None:
        return None
    vec, opt = _LOADS[kind]
    for k in f:
        if k not in ("kind", vec) and k not in opt:
            V.err(f"{p}.{k}", f[k], f"no such key for kind {kind!r} (allowed: {', '.join(sorted({vec} | opt))})")
    shapes = [(3,)] if kind.startswith("end") else [(3,), (None if N is None else N + 1, 3)]
    o = {"kind": kind, vec: V.array(f, vec, p, shapes)}
    if "end" in opt:
        o["end"] = V.choice(f, "end", p, {"left", "right"}, default="right")
    o["follower"] = V.boolean(f, "follower", p, False)
    if "scale" in f:
        o["scale"] = _scale(V, f["scale"], f"{p}.scale")
    return o


def _bc(V, b, p):
    if isinstance(b, str):
        b = {"kind": b}
    if V.table(b, p, {"kind", "position", "rotation", "motion"}, ("kind",)) is None:
        return None
    kind = V.choice(b, "kind", p, set(_BCS))
    if kind is None:
        return None
    o = {"kind": kind}
    for k in b:
        if k != "kind" and k not in _BCS[kind]:
            V.err(f"{p}.{k}", b[k], f"no such key for a {kind} end (allowed: {', '.join(sorted(_BCS[kind])) or 'none'})")
    if "position" in b and "position" in _BCS[kind]:
        o["position"] = V.array(b, "position", p, [(3,)])
    if "rotation" in b and "rotation" in _BCS[kind]:
        R = V.array(b, "rotation", p, [(3, 3)])
        if R is not None:
            a = np.asarray(R)
            if np.max(np.abs(a.T @ a - np.eye(3))) > 1e-9 or abs(np.linalg.det(a) - 1) > 1e-9:
                R = V.err(f"{p}.rotation", R, "a rotation matrix (orthogonal, det +1, rows as nested lists)")
        o["rotation"] = R
    if "motion" in b and "motion" in _BCS[kind]:
        if "position" in b or "rotation" in b:
            V.err(f"{p}.motion", b["motion"], f"either {p}.motion or a held position/rotation, not both")
        o["motion"] = _motion(V, b["motion"], f"{p}.motion")
    return o


# ---------------------------------------------------------------------------------------- build
class PiecewiseLinearScale:
    """Hashable time factor ``s(t)`` interpolated linearly (held outside) for loads' ``scale``."""

    def __init__(self, times, values):
        self.times, self.values = tuple(float(x) for x in times), tuple(float(x) for x in values)

    def __call__(self, t):
        import jax.numpy as jnp

        return jnp.interp(t, jnp.asarray(self.times), jnp.asarray(self.values))

    def __hash__(self):
        return hash((self.times, self.values))

    def __eq__(self, other):
        return isinstance(other, PiecewiseLinearScale) and (self.times, self.values) == (other.times, other.values)


def _build(d, dtype=None, scene_only=False, base_dir=None):
    import jax.numpy as jnp

    from ..environment import boundary as B
    from ..environment import fields as Fm
    from ..model.constraints import Inextensible
    from ..model.rod import (
        CircularSection,
        Material,
        RectangularSection,
        Rod,
        TubeSection,
        arc_centreline,
    )
    from ..model.scene import Drag, KelvinVoigt, Scene

    r = d["rod"]
    dtype = dtype or jnp.dtype(r["dtype"])
    if dtype == jnp.float64 and not jnp.asarray(1.0, jnp.float64).dtype == jnp.float64:
        raise RuntimeError("rod.dtype = 'float64' needs jax_enable_x64 (jax.config.update('jax_enable_x64', True))")
    A_ = lambda x: jnp.asarray(x, dtype)
    s = r["section"]
    if s["kind"] == "circular":
        section = CircularSection(A_(s["radius"]))
    elif s["kind"] == "tube":
        section = TubeSection(A_(s["outer_radius"]), A_(s["inner_radius"]))
    else:
        section = RectangularSection(A_(s["width"]), A_(s["height"]))
    m = r["material"]
    material = Material(E=A_(m["E"]), rho=A_(m["rho"]), **({"nu": A_(m["nu"])} if "nu" in m else {"G": A_(m["G"])}))
    n = r["n_elements"]
    mu = 0.0
    g = r.get("magnetisation")
    if g is not None:
        area = jnp.broadcast_to(section.properties()[0], (n,))
        if g["kind"] == "axial":
            mu = jnp.stack([A_(g["M"]) * area, jnp.zeros_like(area), jnp.zeros_like(area)], -1)
        elif g["kind"] == "vector":
            mu = A_(g["M"]) * area[:, None]
        else:
            mu = A_(g["mu"])
    rs = r.get("rest_shape") or {"kind": "straight"}
    kw = dict(shear_correction=A_(r["shear_correction"]), mu=mu, dtype=dtype)
    if rs["kind"] == "straight":
        rod = Rod.straight(r["length"], n, section, material, origin=tuple(r["origin"]), direction=tuple(r["direction"]), **kw)
    else:
        if rs["kind"] == "arc":
            P, T = arc_centreline(rs["radius"], rs["angle"], n, origin=r["origin"], direction=r["direction"],
                                  normal=rs["normal"], tangents=True)
            rod = Rod.from_centreline(P, section, material, tangents=T, **kw)
        else:
            rod = Rod.from_centreline(rs["positions"], section, material, frames=rs.get("frames"), **kw)
    rod = _build_device(d.get("device"), rod)  # ring magnets on the rod (magnetic hardware section)
    fields = []
    for f in d["fields"]:
        if f["kind"] == "uniform":
            fields.append(Fm.UniformField(A_(f["b"])))
        elif f["kind"] == "gradient":
            fields.append(Fm.GradientField(A_(f["b0"]), A_(f["gradient"]), A_(f["origin"])))
        elif f["kind"] == "piecewise_linear":
            fields.append(Fm.PiecewiseLinearField(A_(f["times"]), A_(f["values"])))
        elif f["kind"] == "spline":
            fields.append(Fm.SplineField(A_(f["times"]), A_(f["values"])))
        else:
            fields.append(Fm.DipoleSource(A_(f["position"]), A_(f["moment"]), None if "times" not in f else A_(f["times"])))
    fields += _build_sources(d)  # coil system and external magnets (magnetic hardware section)
    field = None if not fields else fields[0] if len(fields) == 1 else Fm.SumField(*fields)
    loads = []
    for l in d["loads"]:
        kw = {"follower": l["follower"]}
        if l.get("scale") is not None:
            kw["scale"] = PiecewiseLinearScale(l["scale"]["times"], l["scale"]["values"])
        if "end" in l:
            kw["end"] = l["end"]
        cls = {"end_force": B.EndForce, "end_moment": B.EndMoment, "distributed_force": B.DistributedForce,
               "distributed_torque": B.DistributedTorque}[l["kind"]]
        loads.append(cls(A_(l[_LOADS[l["kind"]][0]]), **kw))

    def bc(b):
        kw = {k: A_(v) for k, v in b.items() if k not in ("kind", "motion")}
        if b.get("motion") is not None:
            m = b["motion"]
            kw["motion"] = B.KeyframeMotion(m["times"], m["positions"], m.get("rotations"))
        return {"free": B.Free, "pinned": B.Pinned, "clamped": B.Clamped}[b["kind"]](**kw)

    damping = None
    if "damping" in d:
        dm = d["damping"]
        damping = KelvinVoigt.from_ratio(rod, A_(dm["alpha"])) if "alpha" in dm else KelvinVoigt(A_(dm["F"]), A_(dm["G"]))
    drag = Drag(A_(d["drag"]["c"]), A_(d["drag"]["c_rot"])) if "drag" in d else None
    scene = Scene(rod, left=bc(d["boundary"]["left"]), right=bc(d["boundary"]["right"]),
                  gravity=A_(d["gravity"]["g"]) if "gravity" in d else None, field=field, loads=tuple(loads),
                  damping=damping, drag=drag, constraint=Inextensible() if r.get("model") == "kirchhoff" else None,
                  contact=_build_contact(d["contact"], rod, A_, base_dir) if "contact" in d else None,
                  fluid=_build_fluid(d["fluid"], A_) if "fluid" in d else None)
    warn_strong_field(scene, d)
    if scene_only:
        return scene
    it = d["integrator"]
    cls = integrator_class(it["kind"])
    if cls is None:
        raise ValueError(f"integrator.kind = {it['kind']!r}: {INTEGRATORS[it['kind']]} is not available in this jaxbeam")
    integrator = cls(dt=it["dt"], **_integrator_objects(it["options"]))
    return scene, integrator, _run_settings(d["output"], it["dt"])


def _integrator_objects(options):
    """A file's integrator options with strategy strings made into their objects: ``jacobian =
    "fresh"`` / ``"lagged"`` (with ``theta_max``) become :class:`~jaxbeam.solvers.newton.FreshJacobian` /
    :class:`~jaxbeam.solvers.newton.LaggedJacobian` (a file holds strings; the Python spelling with strings
    is deprecated)."""
    o = dict(options)
    if isinstance(o.get("jacobian"), str):
        from ..solvers.newton import FreshJacobian, LaggedJacobian

        kind = o.pop("jacobian")
        theta = o.pop("theta_max", None)
        if kind == "lagged":
            o["jacobian"] = LaggedJacobian() if theta is None else LaggedJacobian(theta_max=theta)
        elif kind == "fresh":
            o["jacobian"] = FreshJacobian()
        else:
            raise ValueError(f"integrator.options.jacobian = {kind!r}: one of 'fresh', 'lagged'")
    return o


def _run_settings(o, dt):
    t0, t1 = o["t0"], o["t_end"]
    n = int(round((t1 - t0) / dt))
    if o.get("save_times") is not None:
        k = np.rint((np.asarray(o["save_times"]) - t0) / dt).astype(int)
    elif o.get("save_interval") is not None:
        k = np.arange(0, n + 1, int(round(o["save_interval"] / dt)))
    elif o.get("save_every") is not None:
        k = np.arange(0, n + 1, o["save_every"])
    else:
        k = np.array([0, n])
    k = np.union1d([0], k)
    return RunSettings(t0=t0, t_end=t1, dt=dt, save_times=t0 + k * dt, chunk_saves=o["chunk_saves"])


# ---------------------------------------------------------------------------------------- I/O
def loads_scene(text: str, fmt: str = "toml", source="scene") -> SceneSpec:
    """Parse and validate scene text (``fmt``: ``"toml"`` or ``"json"``)."""
    try:
        d = tomllib.loads(text) if fmt == "toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        raise SceneFileError([("(file)", "unparsable text", f"valid {fmt.upper()} ({e})")], source) from None
    spec = SceneSpec.from_dict(d, source)
    return SceneSpec(spec.data, text, fmt)


def load_scene(path) -> SceneSpec:
    """Read and validate a ``.toml`` or ``.json`` scene file (raises :class:`SceneFileError`)."""
    p = Path(path)
    fmt = {".toml": "toml", ".json": "json"}.get(p.suffix.lower())
    if fmt is None:
        raise SceneFileError([("(file)", repr(p.name), "a .toml or .json file")], str(p))
    spec = loads_scene(p.read_text(encoding="utf-8"), fmt, str(p))
    return dataclasses.replace(spec, base_dir=str(p.resolve().parent))


def _clean(d):
    """Drop None values (absent optional keys) recursively."""
    if isinstance(d, dict):
        return {k: _clean(v) for k, v in d.items() if v is not None}
    if isinstance(d, list):
        return [_clean(v) for v in d]
    return d


def dumps_scene(spec: SceneSpec, fmt: str = "toml") -> str:
    d = _clean(spec.data if isinstance(spec, SceneSpec) else SceneSpec.from_dict(spec).data)
    d = {k: v for k, v in d.items() if v != []}  # empty [[fields]] / [[loads]] are the default
    if fmt == "json":
        return json.dumps(d, indent=2) + "\n"
    return "# jaxbeam scene file: SI units throughout; schema in docs/scene_files.md\n" + dump_toml(d)


def save_scene(spec: SceneSpec, path) -> Path:
    """Write ``spec`` as TOML or JSON (by the suffix of ``path``)."""
    p = Path(path)
    fmt = "json" if p.suffix.lower() == ".json" else "toml"
    p.write_text(dumps_scene(spec, fmt), encoding="utf-8")
    return p


def _tv(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError("TOML writer: non-finite float")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_tv(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_tv(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"TOML writer: cannot write {type(v).__name__}")


def _key(k):
    return k if k.replace("_", "").replace("-", "").isalnum() and k.isascii() else json.dumps(k)


def dump_toml(d: dict) -> str:
    """Minimal TOML writer for plain dicts (tables, arrays of tables, scalars, nested lists)."""
    lines = []

    def is_tables(v):
        return isinstance(v, list) and v and all(isinstance(x, dict) for x in v)

    def emit(table, prefix, header):
        scal = {k: v for k, v in table.items() if not isinstance(v, dict) and not is_tables(v)}
        if header is not None and (scal or not any(isinstance(v, dict) or is_tables(v) for v in table.values())):
            lines.append("")
            lines.append(header)
        for k, v in scal.items():
            lines.append(f"{_key(k)} = {_tv(v)}")
        for k, v in table.items():
            name = f"{prefix}{_key(k)}"
            if isinstance(v, dict):
                emit(v, name + ".", f"[{name}]")
            elif is_tables(v):
                for x in v:
                    lines.append("")
                    lines.append(f"[[{name}]]")
                    emit(x, name + ".", None)

    emit(d, "", None)
    return "\n".join(lines).lstrip("\n") + "\n"


# ---------------------------------------------------------------------------------------- magnetic hardware
# ``[coil_system]`` (coils linear in their currents, a current schedule, limits), ``[[magnets]]``
# (external permanent magnets with a pose in time) and ``[device]`` (ring magnets on the rod).
# Every dimensional value here carries its unit, in the key (``radius_mm = 40``) or in a string
# (``radius = "40 mm"``); a bare ``radius = 0.04`` is refused, so that 25 meant as mT is never
# read as 25 T. The normalised spec (and a written file) holds SI with the unit in the key
# (``radius_m = 0.04``). Value kinds: "pos" (> 0), "nonneg", "num", "vec" (3,), "dir" (3,)
# non-zero, "num|vec", "K" (K,), "posK", "num|K", "K3" (K, 3), "int" (≥ 1, dimensionless).
_PLACE = {"centre": ("length", "vec", [0.0, 0.0, 0.0]), "axis": (None, "dir", [0.0, 0.0, 1.0])}
_COILS = {
    "loop": {"radius": ("length", "pos"), "turns": (None, "num", 1.0), **_PLACE},
    "helmholtz": {"radius": ("length", "pos"), "turns": (None, "num", 1.0), **_PLACE},
    "maxwell": {"radius": ("length", "pos"), "turns": (None, "num", 1.0), **_PLACE},
    "solenoid": {"radius": ("length", "pos"), "length": ("length", "pos"), "turns": (None, "num"),
                 "n_loops": (None, "int"), **_PLACE},
    "sheet_solenoid": {"radius": ("length", "pos"), "length": ("length", "pos"), "turns": (None, "num"), **_PLACE},
    "thick": {"inner_radius": ("length", "pos"), "outer_radius": ("length", "pos"), "length": ("length", "pos"),
              "turns": (None, "num"), "n_radial": (None, "int"), "n_axial": (None, "int"), **_PLACE},
    "loops": {"radii": ("length", "posK"), "offsets": ("length", "K"), "turns": (None, "num|K"), **_PLACE},
    "dipole": {"positions": ("length", "K3"), "moments": ("area", "K3")},
}
_CURRENTS = {"constant": {"values": ("current", "I")},
             "keyframes": {"times": ("time", "K"), "values": ("current", "KI")}}
_LIMITS = {"max_current": ("current", "pos|I"), "resistance": ("resistance", "pos|I", None),
           "max_power": ("power", "pos", None)}
_MAGNETS = {
    "cylinder": {"radius": ("length", "pos"), "length": ("length", "pos"), "polarisation": ("flux density", "num"),
                 "inner_radius": ("length", "nonneg", 0.0)},
    "cuboid": {"dimensions": ("length", "posvec"), "polarisation": ("flux density", "num|vec")},
    "sphere": {"radius": ("length", "pos"), "polarisation": ("flux density", "num|vec")},
}
_POSES = {
    "fixed": {"position": ("length", "vec"), "axis": (None, "dir", None), "rotvec": ("angle", "vec", None)},
    "keyframes": {"times": ("time", "K"), "positions": ("length", "K3"), "rotvecs": ("angle", "K3", None)},
    "rotating": {"position": ("length", "vec"), "angular_velocity": ("angular velocity", "vec"),
                 "axis": (None, "dir", None), "rotvec": ("angle", "vec", None)},
}
_DEVICE_MAGNETS = {
    "ring": {"start": ("length", "nonneg"), "length": ("length", "pos"), "outer_diameter": ("length", "pos"),
             "inner_diameter": ("length", "nonneg", 0.0), "remanence": ("flux density", "num"),
             "density": ("density", "pos", 7500.0), "direction": (None, "dir", [1.0, 0.0, 0.0])},
}


def _unit_names(dim):
    from . import units

    return [u for u, (_, d) in units.UNITS.items() if d == dim]


def _key_unit(k, key):
    """The unit named by a key ``<key>_<unit>`` (or None when ``k`` is not of that form)."""
    return k[len(key) + 1:] if k.startswith(key + "_") else None


def _shapes(code, K=None, n=None):
    """``(shapes, positive, nonneg)`` of a value kind (``K`` rows, ``n`` coils)."""
    table = {"pos": ([()], True, False), "nonneg": ([()], False, True), "num": ([()], False, False),
             "vec": ([(3,)], False, False), "dir": ([(3,)], False, False), "posvec": ([(3,)], True, False),
             "num|vec": ([(), (3,)], False, False), "K": ([(K,)], False, False), "posK": ([(K,)], True, False),
             "num|K": ([(), (K,)], False, False), "K3": ([(K, 3)], False, False), "I": ([(n,)], False, False),
             "KI": ([(K, n)], False, False), "pos|I": ([(), (n,)], True, False)}
    return table[code]


def _qtable(V, t, p, spec, *, plain=("kind",), K=None, n=None):
    """Validate a table of quantities ``spec`` (key → (dimension or None, value kind[, default]));
    keys in ``plain`` are the caller's. Returns the normalised dict (SI, unit in the key)."""
    if not isinstance(t, dict):
        V.err(p, t, "a table")
        return None
    from . import units

    for k in t:
        if k in plain or k in spec or any(_key_unit(k, q) is not None for q, s in spec.items() if s[0]):
            continue
        names = [q if s[0] is None else f"{q}_<{s[0]} unit>" for q, s in spec.items()]
        V.err(f"{p}.{k}", t[k], f"no such key (allowed: {', '.join(list(plain) + names)})")
    out = {}
    for key, s in spec.items():
        dim, code = s[0], s[1]
        default = s[2] if len(s) > 2 else _MISSING
        if code == "int":
            out[key] = V.num(t, key, p, integer=True, low=1, low_open=False, default=default)
            continue
        if code == "dir" or dim is None:
            if key not in t and default is None:
                continue
            shapes, pos, nonneg = _shapes(code, K, n)
            v = V.array(t, key, p, shapes, default=default, positive=pos, nonneg=nonneg)
            if code == "dir" and v is not None and not np.linalg.norm(v) > 0:
                v = V.err(f"{p}.{key}", v, "a non-zero 3-vector (a direction)")
            out[key] = v
            continue
        si = f"{key}_{units.SI_UNIT[dim]}"
        forms = [k for k in t if k == key or _key_unit(k, key) is not None]
        if len(forms) > 1:
            V.err(f"{p}.{forms[1]}", t[forms[1]], f"one of {p}.{forms[0]} or {p}.{forms[1]} (one quantity given twice)")
            continue
        if not forms:
            if default is None:
                continue
            if default is _MISSING:
                V.err(f"{p}.{key}", _MISSING, f"a {dim} with its unit, e.g. {key}_{units.SI_UNIT[dim]} = ... (required key)")
            else:
                out[si] = default
            continue
        k = forms[0]
        v = t[k]
        shapes, pos, nonneg = _shapes(code, K, n)
        eg = _unit_names(dim)
        if k == key:
            if not isinstance(v, str):
                V.err(f"{p}.{k}", v, f"a {dim} with its unit: {key} = \"{_show(v)} {eg[0]}\" or {key}_{eg[0]} = "
                      f"{_show(v)} ({', '.join(eg)}); a bare number is not read as SI here")
                continue
            if () not in shapes:
                V.err(f"{p}.{k}", v, f"an array: write its unit in the key, {key}_<unit> = [...] ({', '.join(eg)})")
                continue
            try:
                x = units.parse_quantity(v, dim, name=f"{p}.{k}")
            except ValueError as e:
                V.err(f"{p}.{k}", v, f"'<number> <unit>' with a {dim} unit ({', '.join(eg)}): {e}")
                continue
            x = V.scalar(x, f"{p}.{k}")
            if x is not None and ((pos and not x > 0) or (nonneg and x < 0)):
                x = V.err(f"{p}.{k}", v, f"a {'positive' if pos else 'non-negative'} {dim}")
            out[si] = x
            continue
        u = _key_unit(k, key)
        if u not in units.UNITS or units.UNITS[u][1] != dim:
            V.err(f"{p}.{k}", v, f"a key {key}_<unit> with a {dim} unit ({', '.join(eg)}); {u!r} is "
                  + ("unknown" if u not in units.UNITS else f"a {units.UNITS[u][1]}"))
            continue
        x = V.array(t, k, p, shapes, positive=pos, nonneg=nonneg)
        f = units.UNITS[u][0]
        out[si] = None if x is None else (x * f if isinstance(x, float) else (np.asarray(x) * f).tolist())
    return out


def _kind_table(V, t, p, kinds, **kw):
    if not isinstance(t, dict):
        return V.err(p, t, "a table")
    kind = V.choice(t, "kind", p, set(kinds))
    if kind is None:
        return None
    o = _qtable(V, t, p, kinds[kind], **kw)
    return None if o is None else {"kind": kind, **o}


def _get(o, key):
    """A normalised quantity by its base name (``radius`` → the value of ``radius_m``)."""
    for k, v in (o or {}).items():
        if k == key or _key_unit(k, key) is not None:
            return v
    return None


def _magnetics(V, d, out):
    """Validate ``[coil_system]``, ``[[magnets]]`` and ``[device]`` into ``out``."""
    if "coil_system" in d:
        cs, p = d["coil_system"], "coil_system"
        if V.table(cs, p, {"coils", "currents", "limits"}, ("coils", "currents")) is not None:
            o = {}
            cl = cs.get("coils")
            if not isinstance(cl, list) or not cl:
                V.err(f"{p}.coils", cl if cl is not None else _MISSING, "a non-empty array of tables ([[coil_system.coils]])")
                cl = []
            coils_ = []
            for i, c in enumerate(cl):
                q = f"{p}.coils[{i}]"
                K = None
                if isinstance(c, dict) and c.get("kind") in ("loops", "dipole"):
                    for key in ("radii", "positions"):
                        raw = next((c[k] for k in c if k == key or _key_unit(k, key) is not None), None)
                        if isinstance(raw, list):
                            K = len(raw)
                coils_.append(_kind_table(V, c, q, _COILS, K=K))
                co = coils_[-1]
                if co and co["kind"] == "thick" and None not in (_get(co, "inner_radius"), _get(co, "outer_radius")):
                    if not _get(co, "outer_radius") > _get(co, "inner_radius"):
                        V.err(f"{q}.outer_radius", _get(co, "outer_radius"), f"more than {q}.inner_radius (m)")
            o["coils"] = coils_
            n = len(coils_)
            cur = cs.get("currents", _MISSING)
            K = None
            if isinstance(cur, dict):
                raw = next((cur[k] for k in cur if k == "times" or _key_unit(k, "times") is not None), None)
                K = len(raw) if isinstance(raw, list) else None
            if cur is not _MISSING:
                c = o["currents"] = _kind_table(V, cur, f"{p}.currents", _CURRENTS, K=K, n=n if n else None)
                t = _get(c, "times")
                if c and c["kind"] == "keyframes" and t is not None and (len(t) < 2 or np.any(np.diff(t) <= 0)):
                    V.err(f"{p}.currents.times", t, "at least 2 strictly increasing times in s")
            if "limits" in cs:
                o["limits"] = _qtable(V, cs["limits"], f"{p}.limits", _LIMITS, plain=(), n=n if n else None)
                lim = o["limits"]
                if lim is not None and (_get(lim, "resistance") is None) != (_get(lim, "max_power") is None):
                    V.err(f"{p}.limits.max_power", _get(lim, "max_power") or _MISSING,
                          f"both {p}.limits.resistance and {p}.limits.max_power (a power limit), or neither")
                _check_currents(V, o.get("currents"), lim, p)
            out["coil_system"] = o
    if "magnets" in d:
        ml = d["magnets"]
        if not isinstance(ml, list):
            V.err("magnets", ml, "an array of tables ([[magnets]])")
            ml = []
        mags = []
        for i, m in enumerate(ml):
            q = f"magnets[{i}]"
            if not isinstance(m, dict):
                mags.append(V.err(q, m, "a table"))
                continue
            mo = _kind_table(V, m, q, _MAGNETS, plain=("kind", "pose"))
            if mo is not None:
                if mo["kind"] == "cylinder" and None not in (_get(mo, "inner_radius"), _get(mo, "radius")):
                    if not _get(mo, "inner_radius") < _get(mo, "radius"):
                        V.err(f"{q}.inner_radius", _get(mo, "inner_radius"), f"less than {q}.radius (m)")
                mo["pose"] = _pose(V, m.get("pose", _MISSING), f"{q}.pose")
            mags.append(mo)
        out["magnets"] = mags
    if "device" in d:
        dv, p = d["device"], "device"
        if V.table(dv, p, {"stiffening", "magnets"}, ("magnets",)) is not None:
            o = {"stiffening": V.num(dv, "stiffening", p, default=100.0, low=1.0, low_open=False)}
            ml = dv.get("magnets")
            if not isinstance(ml, list) or not ml:
                V.err(f"{p}.magnets", ml if ml is not None else _MISSING, "a non-empty array of tables ([[device.magnets]])")
                ml = []
            L = (out.get("rod") or {}).get("length")
            mags = []
            for i, m in enumerate(ml):
                q = f"{p}.magnets[{i}]"
                mo = _kind_table(V, m, q, _DEVICE_MAGNETS)
                if mo is not None:
                    di, do = _get(mo, "inner_diameter"), _get(mo, "outer_diameter")
                    if None not in (di, do) and not di < do:
                        V.err(f"{q}.inner_diameter", di, f"less than {q}.outer_diameter ({do!r} m)")
                    s0, ln = _get(mo, "start"), _get(mo, "length")
                    if None not in (s0, ln, L) and s0 + ln > L * (1 + 1e-12):
                        V.err(f"{q}.start", s0, f"start + length ({s0 + ln!r} m) within rod.length ({L!r} m): "
                              "the magnet lies beyond the rod's length")
                mags.append(mo)
            o["magnets"] = mags
            out["device"] = o


def _pose(V, t, p):
    if t is _MISSING:
        return V.err(p, t, "a pose table {kind = \"fixed\" | \"keyframes\" | \"rotating\", ...} (required key)")
    K = None
    if isinstance(t, dict):
        raw = next((t[k] for k in t if k == "times" or _key_unit(k, "times") is not None), None)
        K = len(raw) if isinstance(raw, list) else None
    o = _kind_table(V, t, p, _POSES, K=K)
    if o is None:
        return None
    if "axis" in o and _get(o, "rotvec") is not None:
        V.err(f"{p}.axis", o["axis"], f"either {p}.axis (the direction of the body z axis) or {p}.rotvec, not both")
    tt = _get(o, "times")
    if o["kind"] == "keyframes" and tt is not None and (len(tt) < 2 or np.any(np.diff(tt) <= 0)):
        V.err(f"{p}.times", tt, "at least 2 strictly increasing times in s")
    return o


def _check_currents(V, cur, lim, p):
    """Concrete current schedules against the limits (per coil, and total power), by name."""
    if not cur or not lim or _get(cur, "values") is None or _get(lim, "max_current") is None:
        return
    I = np.atleast_2d(np.asarray(_get(cur, "values")))
    imax = np.broadcast_to(np.asarray(_get(lim, "max_current")), I.shape[1:])
    over = np.abs(I) > imax * (1 + 1e-12)
    if np.any(over):
        k, i = map(int, np.argwhere(over)[0])
        V.err(f"{p}.currents.values", float(I[k, i]), f"|current| of coil {i} within {p}.limits.max_current "
              f"({float(imax[i])!r} A)" + (f" (keyframe {k})" if I.shape[0] > 1 else ""))
    R, Pm = _get(lim, "resistance"), _get(lim, "max_power")
    if R is not None and Pm is not None:
        P = np.sum(np.broadcast_to(np.asarray(R), I.shape[1:]) * I * I, -1)
        if np.any(P > Pm * (1 + 1e-12)):
            k = int(np.argmax(P))
            V.err(f"{p}.currents.values", I[k].tolist(), f"total power Σ R I² ({float(P[k]):.6g} W) within "
                  f"{p}.limits.max_power ({Pm!r} W)" + (f" (keyframe {k})" if I.shape[0] > 1 else ""))


def _build_device(dv, rod):
    """The rod with the ``[device]`` ring magnets added (:func:`jaxbeam.model.devices.add_magnets`)."""
    if not dv:
        return rod
    from ..model.devices import RingMagnet, add_magnets

    mags = [RingMagnet(_get(m, "start"), _get(m, "length"), _get(m, "outer_diameter"), _get(m, "inner_diameter"),
                       _get(m, "remanence"), _get(m, "density"), m["direction"]) for m in dv["magnets"]]
    return add_magnets(rod, mags, stiffening=dv["stiffening"])


def _build_pose(o):
    from ..geometry import poses as Po

    rv = _get(o, "rotvec")
    if o["kind"] == "keyframes":
        return Po.KeyframePose(_get(o, "times"), _get(o, "positions"), _get(o, "rotvecs"))
    if rv is None:
        rv = Po.rotvec_from_axis(o["axis"]) if "axis" in o else [0.0, 0.0, 0.0]
    if o["kind"] == "fixed":
        return Po.FixedPose(_get(o, "position"), rv)
    return Po.RotatingPose(_get(o, "position"), _get(o, "angular_velocity"), rv)


def _build_coil(c):
    from ..environment import coils as Co

    k, g = c["kind"], lambda key: _get(c, key)
    place = dict(centre=g("centre"), axis=c.get("axis")) if k != "dipole" else {}
    if k == "loop":
        return Co.LoopCoil(g("radius"), turns=c["turns"], **place)
    if k in ("helmholtz", "maxwell"):
        return {"helmholtz": Co.helmholtz_pair, "maxwell": Co.maxwell_pair}[k](g("radius"), c["turns"], **place)
    if k == "solenoid":
        return Co.LoopPack.solenoid(g("radius"), g("length"), c["turns"], c["n_loops"], **place)
    if k == "sheet_solenoid":
        return Co.SheetSolenoid(g("radius"), g("length"), c["turns"], **place)
    if k == "thick":
        return Co.LoopPack.thick(g("inner_radius"), g("outer_radius"), g("length"), c["turns"], c["n_radial"],
                                 c["n_axial"], **place)
    if k == "loops":
        return Co.LoopPack(g("radii"), g("offsets"), c["turns"], **place)
    return Co.DipoleCoil(g("positions"), g("moments"))


def _build_sources(d):
    """The coil system and external magnets of a scene, as fields (summed with ``[[fields]]``)."""
    out = []
    if d.get("coil_system"):
        from ..environment import coils as Co

        cs = d["coil_system"]
        cur = cs["currents"]
        currents = (Co.ConstantCurrents(_get(cur, "values")) if cur["kind"] == "constant"
                    else Co.KeyframeCurrents(_get(cur, "times"), _get(cur, "values")))
        out.append(Co.CoilSystem([_build_coil(c) for c in cs["coils"]], currents))
    if d.get("magnets"):
        from ..environment import magnets as Ma

        for m in d["magnets"]:
            pose, k = _build_pose(m["pose"]), m["kind"]
            if k == "cylinder":
                out.append(Ma.CylinderMagnet(_get(m, "radius"), _get(m, "length"), _get(m, "polarisation"),
                                             inner_radius=_get(m, "inner_radius"), pose=pose))
            elif k == "cuboid":
                out.append(Ma.CuboidMagnet(_get(m, "dimensions"), _get(m, "polarisation"), pose=pose))
            else:
                out.append(Ma.SphereMagnet(_get(m, "radius"), _get(m, "polarisation"), pose=pose))
    return out


def _field_check_times(d):
    """Times at which a scene's field is checked at the rod: t0, every keyframe time of the
    sources, and up to 33 times spread over the run (rotating magnets, interpolated fields)."""
    o = d["output"]
    ts = [o["t0"], *np.linspace(o["t0"], o["t_end"], 33).tolist()]
    for f in d["fields"]:
        ts += list(f.get("times") or [])
    cs = d.get("coil_system") or {}
    ts += list(_get(cs.get("currents"), "times") or [])
    for m in d.get("magnets") or []:
        ts += list(_get(m["pose"], "times") or [])
    return np.unique(np.asarray(ts, float))


def warn_strong_field(scene, d):
    """Warn (``UserWarning``) when the scene's field exceeds
    :data:`jaxbeam.environment.bounds.FIELD_WARN_T` at the rod's rest nodes at any of the check times
    (a value in mT or mm read as T or m); returns the largest ``|b|`` (T) or None."""
    if scene.field is None:
        return None
    import jax
    import jax.numpy as jnp

    from ..environment import bounds

    pts = scene.rod.rest_phi
    ts = jnp.asarray(_field_check_times(d), pts.dtype)
    f = jax.vmap(lambda t: jnp.max(bounds.field_magnitude(scene.field, pts, t)))
    try:  # run once: compiled without optimisation (a fraction of the compile time; eager is slower still)
        b = jax.jit(f, compiler_options={"xla_backend_optimization_level": 0})(ts)
    except Exception:  # a jaxlib that rejects the option
        b = jax.jit(f)(ts)
    k = int(jnp.argmax(b))
    bmax = float(b[k])
    if bmax > bounds.FIELD_WARN_T:
        import warnings

        warnings.warn(f"scene field: |b| reaches {bmax:.4g} T at the rod (rest shape, t = {float(ts[k]):.6g} s), "
                      f"more than {bounds.FIELD_WARN_T:g} T: was a value in mT or mm read as T or m?", stacklevel=3)
    return bmax
