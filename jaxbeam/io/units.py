"""Units: SI multipliers and a parser for quantities written with their unit.

jaxbeam computes in SI (m, kg, s, A, T). Multiply by these to write other units
(``25 * mT``, ``1.33 * mm``), or let :func:`parse_quantity` read ``"25 mT"`` from a scene file:
a bare number there is taken as SI only where the caller allows it, so that a field written
``25`` (meant as millitesla) is not silently read as 25 T.
"""

from __future__ import annotations

import re

__all__ = ["m", "cm", "mm", "um", "T", "mT", "uT", "G", "A", "mA", "kA", "N", "mN", "Pa", "kPa", "MPa", "GPa",
           "deg", "s", "ms", "kg", "g", "W", "kW", "ohm", "parse_quantity", "UNITS", "SI_UNIT"]

m, cm, mm, um = 1.0, 1e-2, 1e-3, 1e-6
T, mT, uT, G = 1.0, 1e-3, 1e-6, 1e-4
A, mA, kA = 1.0, 1e-3, 1e3
N, mN = 1.0, 1e-3
Pa, kPa, MPa, GPa = 1.0, 1e3, 1e6, 1e9
s, ms = 1.0, 1e-3
kg, g = 1.0, 1e-3
deg = 3.141592653589793 / 180.0
W, kW = 1.0, 1e3
ohm = 1.0

#: unit symbol -> (factor to SI, dimension)
UNITS = {
    "m": (m, "length"), "cm": (cm, "length"), "mm": (mm, "length"), "um": (um, "length"), "µm": (um, "length"),
    "T": (T, "flux density"), "mT": (mT, "flux density"), "uT": (uT, "flux density"), "µT": (uT, "flux density"),
    "G": (G, "flux density"),
    "A": (A, "current"), "mA": (mA, "current"), "kA": (kA, "current"),
    "N": (N, "force"), "mN": (mN, "force"),
    "Pa": (Pa, "pressure"), "kPa": (kPa, "pressure"), "MPa": (MPa, "pressure"), "GPa": (GPa, "pressure"),
    "s": (s, "time"), "ms": (ms, "time"), "kg": (kg, "mass"), "g": (g, "mass"),
    "deg": (deg, "angle"), "rad": (1.0, "angle"), "A*m^2": (1.0, "dipole moment"), "A m^2": (1.0, "dipole moment"),
    "Am2": (1.0, "dipole moment"),
    # spellings without spaces or symbols also serve as key suffixes in scene files (radius_mm = 40)
    "m2": (1.0, "area"), "cm2": (1e-4, "area"), "mm2": (1e-6, "area"), "m^2": (1.0, "area"), "cm^2": (1e-4, "area"),
    "mm^2": (1e-6, "area"),
    "kg/m^3": (1.0, "density"), "kg/m3": (1.0, "density"), "kg_m3": (1.0, "density"), "g/cm^3": (1e3, "density"),
    "g/cm3": (1e3, "density"), "g_cm3": (1e3, "density"),
    "ohm": (ohm, "resistance"), "Ohm": (ohm, "resistance"), "Ω": (ohm, "resistance"), "mohm": (1e-3, "resistance"),
    "W": (W, "power"), "kW": (kW, "power"), "mW": (1e-3, "power"),
    "rad/s": (1.0, "angular velocity"), "rad_per_s": (1.0, "angular velocity"), "deg/s": (deg, "angular velocity"),
    "deg_per_s": (deg, "angular velocity"), "rpm": (2 * 3.141592653589793 / 60.0, "angular velocity"),
}

#: dimension -> the SI unit symbol (how scene files write a normalised quantity, e.g. ``radius_m``)
SI_UNIT = {"length": "m", "flux density": "T", "current": "A", "force": "N", "pressure": "Pa", "time": "s",
           "mass": "kg", "angle": "rad", "dipole moment": "Am2", "area": "m2", "density": "kg_m3",
           "resistance": "ohm", "power": "W", "angular velocity": "rad_per_s"}

_RX = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(\S.*?)?\s*$")


def parse_quantity(value, dimension, *, name="value", bare_si=False):
    """``value`` in SI: a string ``"<number> <unit>"`` (a unit of :data:`UNITS` of the expected
    ``dimension``, e.g. ``"flux density"``), or a number when ``bare_si=True`` (then read as
    SI). Anything else is refused with a ``ValueError`` naming ``name``."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if bare_si:
            return float(value)
        units = sorted(u for u, (_, d) in UNITS.items() if d == dimension)
        raise ValueError(f"{name} = {value!r} has no unit; write it with one of {units} (e.g. \"{value} {units[0]}\")")
    if not isinstance(value, str):
        raise ValueError(f"{name} must be a number or a string with a unit; got {type(value).__name__}")
    mt = _RX.match(value)
    if not mt:
        raise ValueError(f"{name} = {value!r} is not '<number> <unit>'")
    num, unit = float(mt.group(1)), mt.group(2)
    if unit is None:
        return parse_quantity(num, dimension, name=name, bare_si=bare_si)
    if unit not in UNITS:
        raise ValueError(f"{name} = {value!r}: unknown unit {unit!r}")
    f, d = UNITS[unit]
    if d != dimension:
        raise ValueError(f"{name} = {value!r}: {unit!r} is a {d}, expected a {dimension}")
    return num * f
