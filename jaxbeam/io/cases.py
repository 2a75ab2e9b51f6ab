"""The project's benchmark cases (JSON files with full parameters) as scenes.

Cases live in ``shared/cases/`` beside the repository (``P1_soft_cantilever.json`` …); a case may
name a ``base_case`` whose parameters it extends. Set ``JAXBEAM_CASES`` to read them elsewhere;
without either, the package's verbatim copies (``jaxbeam/io/cases_data``) are used.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import jax.numpy as jnp

from ..environment.boundary import Clamped, Free
from ..environment.fields import UniformField
from ..model.rod import CircularSection, Material, Rod
from ..model.scene import Drag, Scene

__all__ = ["cases_dir", "load_case", "case_scene"]


SHIPPED = Path(__file__).resolve().parent / "cases_data"  # verbatim copies (a test keeps them equal)


def cases_dir() -> Path:
    """Folder holding the case files: ``$JAXBEAM_CASES``, else ``<repo>/../shared/cases``, else the
    verbatim copies shipped in the package (``jaxbeam/io/cases_data``)."""
    env = os.environ.get("JAXBEAM_CASES")
    if env:
        return Path(env)
    shared = Path(__file__).resolve().parents[1].parent / "shared" / "cases"
    return shared if shared.is_dir() else SHIPPED


def load_case(name: str) -> dict:
    """Parameters of a case by name (``"P1"``, ``"P1_soft_cantilever"``) or path, with its
    ``base_case`` merged underneath."""
    p = Path(name)
    if not p.suffix:
        matches = sorted(cases_dir().glob(f"{name}*.json"))
        if not matches:
            raise FileNotFoundError(f"no case named {name!r} in {cases_dir()} (set JAXBEAM_CASES)")
        p = matches[0]
    data = json.loads(p.read_text())
    if "base_case" in data:
        base = load_case(data["base_case"])
        derived = {**base.get("derived", {}), **data.get("derived", {})}
        data = {**base, **data, "derived": derived}
    return data


def case_scene(name: str, n_elements: int = 50, dtype=None) -> tuple[Scene, dict]:
    """Scene of a cantilever case (P1, P2, P3, G1): clamped at x = 0 along +x, free tip."""
    c = load_case(name)
    dtype = dtype or jnp.result_type(float)
    section = CircularSection(jnp.asarray(c["radius_m"], dtype))
    material = Material(E=c["youngs_modulus_Pa"], nu=c["poisson_ratio"], rho=c["density_kg_m3"])
    area = jnp.pi * c["radius_m"] ** 2
    mu = c.get("magnetisation_A_m", 0.0) * area  # axial dipole per unit length, A·m
    rod = Rod.straight(
        c["length_m"], n_elements, section, material, shear_correction=c.get("shear_correction", 1.0),
        mu=mu, dtype=dtype,
    )
    field = UniformField(jnp.asarray(c["field_T"], dtype)) if "field_T" in c else None
    drag = Drag(c=jnp.asarray(c["drag_N_s_per_m2"], dtype)) if "drag_N_s_per_m2" in c else None
    scene = Scene(
        rod, left=Clamped(), right=Free(), gravity=jnp.asarray(c["gravity_m_s2"], dtype), field=field, drag=drag
    )
    return scene, c
