"""Scene files with magnetic hardware: coil systems and current schedules, external magnets with
poses in time, ring magnets on the device. Units are required on every dimensional value; bad
input is refused by key; a file's scene is the scene built in Python, object for object."""

import re
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import DELETE, mutate

import jaxbeam as jb
from jaxbeam.environment import coils, magnets
from jaxbeam.geometry import poses
from jaxbeam.io import scenefile as sf
from jaxbeam.io.scenefile import SceneFileError, SceneSpec, dumps_scene, load_scene, loads_scene, save_scene
from jaxbeam.model import devices

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples" / "scenes"


def base():
    """A small magnet-tipped rod in two coils and a rotating magnet, written with units."""
    return {
        "rod": {"length": 0.05, "n_elements": 5, "section": {"kind": "circular", "radius": 5e-4},
                "material": {"E": 1e8, "nu": 0.45, "rho": 1100.0}},
        "gravity": {"g": [0.0, 0.0, -9.81]},
        "coil_system": {
            "coils": [
                {"kind": "loop", "radius_mm": 40, "centre_mm": [50, 0, -60], "axis": [0, 0, 1], "turns": 500},
                {"kind": "helmholtz", "radius": "60 mm", "turns": 100, "axis": [0, 1, 0]},
            ],
            "currents": {"kind": "keyframes", "times_ms": [0, 100], "values_A": [[0.0, 0.0], [5.0, -3.0]]},
            "limits": {"max_current_A": 20, "resistance_ohm": 2.0, "max_power_W": 800},
        },
        "magnets": [{"kind": "cylinder", "radius_mm": 10, "length": "2 cm", "polarisation": "1300 mT",
                     "pose": {"kind": "rotating", "position_mm": [25, 0, 80], "angular_velocity_rpm": [0, 0, 60],
                              "axis": [1, 0, 0]}}],
        "device": {"stiffening": 50, "magnets": [{"kind": "ring", "start_mm": 40, "length_mm": 5,
                                                 "outer_diameter_mm": 1.0, "inner_diameter_mm": 0.4,
                                                 "remanence_T": 1.45}]},
        "integrator": {"kind": "generalized_alpha", "dt": 1e-3},
        "output": {"t_end": 0.01},
    }


def python_scene():
    """The scene of :func:`base`, built in Python."""
    rod = jb.Rod.straight(0.05, 5, jb.CircularSection(5e-4), jb.Material(E=1e8, nu=0.45, rho=1100.0))
    rod = devices.add_magnets(rod, [devices.RingMagnet(0.04, 0.005, 0.001, 0.0004, 1.45, 7500.0)], stiffening=50.0)
    cs = coils.CoilSystem([coils.LoopCoil(0.04, centre=(0.05, 0.0, -0.06), axis=(0, 0, 1), turns=500),
                           coils.helmholtz_pair(0.06, 100, axis=(0, 1, 0))],
                          coils.KeyframeCurrents([0.0, 0.1], [[0.0, 0.0], [5.0, -3.0]]))
    mag = magnets.CylinderMagnet(0.01, 0.02, 1.3, pose=poses.RotatingPose(
        (0.025, 0.0, 0.08), (0.0, 0.0, 2 * np.pi), poses.rotvec_from_axis((1.0, 0.0, 0.0))))
    return jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81]), field=jb.SumField(cs, mag))




def test_units_normalised_to_si():
    spec = SceneSpec.from_dict(base())
    c = spec["coil_system"]
    assert c["coils"][0]["radius_m"] == pytest.approx(0.04, rel=1e-15)
    assert c["coils"][0]["centre_m"] == pytest.approx([0.05, 0.0, -0.06], rel=1e-15)
    assert c["coils"][1]["radius_m"] == pytest.approx(0.06, rel=1e-15)
    assert c["currents"]["times_s"] == pytest.approx([0.0, 0.1], rel=1e-15)
    m = spec["magnets"][0]
    assert m["polarisation_T"] == pytest.approx(1.3, rel=1e-15) and m["length_m"] == pytest.approx(0.02, rel=1e-15)
    assert m["pose"]["angular_velocity_rad_per_s"][2] == pytest.approx(2 * np.pi, rel=1e-15)
    assert spec["device"]["magnets"][0]["density_kg_m3"] == 7500.0  # default


def test_round_trip_toml_and_json(tmp_path):
    """file (any units) → spec (SI, unit in the key) → TOML / JSON → spec is exact, and the
    written file is read back to the same spec again."""
    spec = SceneSpec.from_dict(base())
    for fmt in ("toml", "json"):
        text = dumps_scene(spec, fmt)
        assert "radius_m = 0.04" in text or '"radius_m": 0.04' in text
        again = loads_scene(text, fmt)
        assert again == spec and dumps_scene(again, fmt) == text
    save_scene(spec, tmp_path / "s.toml")
    assert load_scene(tmp_path / "s.toml") == spec


BAD = [  # (key path to change, new value, text expected in the error)
    ("coil_system.coils.0.radius_mm", 0, "coil_system.coils[0].radius_mm"),  # a coil with zero radius
    ("coil_system.coils.1.radius", "-60 mm", "coil_system.coils[1].radius"),
    ("device.magnets.0.inner_diameter_mm", 1.0, "device.magnets[0].inner_diameter"),  # inner ≥ outer
    ("device.magnets.0.start_mm", 46.0, "device.magnets[0].start"),  # beyond the rod's length
    ("coil_system.currents.values_A", [[0.0, 0.0, 0.0], [5.0, -3.0, 1.0]], "coil_system.currents.values_A"),
    ("coil_system.currents.values_A", [[0.0, 0.0], [25.0, -3.0]], "coil 0"),  # above max_current
    ("coil_system.currents.values_A", [[0.0, 0.0], [20.0, -20.0]], "total power"),
    ("coil_system.currents.times_ms", [0, 0], "coil_system.currents.times"),
    ("coil_system.coils.0.radius_mm", DELETE, "coil_system.coils[0].radius"),  # required
    ("magnets.0.polarisation", 1.3, "magnets[0].polarisation"),
    ("magnets.0.polarisation", "1.3 mm", "magnets[0].polarisation"),  # wrong dimension
    ("magnets.0.radius_mm", DELETE, "magnets[0].radius"),
    ("magnets.0.radius_furlong", 1.0, "magnets[0].radius_furlong"),  # unknown unit
    ("magnets.0.radius_mT", 1.0, "magnets[0].radius_mT"),  # a unit of another dimension
    ("magnets.0.inner_radius_mm", 10.0, "magnets[0].inner_radius"),  # ring: inner ≥ outer
    ("magnets.0.colour", "red", "magnets[0].colour"),  # unknown key
    ("magnets.0.pose", DELETE, "magnets[0].pose"),
    ("magnets.0.pose.rotvec_rad", [0.0, 0.0, 1.0], "magnets[0].pose.axis"),  # axis and rotvec
    ("magnets.0.pose.kind", "orbiting", "magnets[0].pose.kind"),
    ("magnets.0.pose.position_mm", [1.0, 2.0], "magnets[0].pose.position_mm"),
    ("coil_system.coils.0.kind", "toroid", "coil_system.coils[0].kind"),
    ("coil_system.coils.0.axis", [0, 0, 0], "coil_system.coils[0].axis"),
    ("coil_system.coils.0.turns_mm", 5, "coil_system.coils[0].turns_mm"),  # turns take no unit
    ("coil_system.limits.max_power_W", DELETE, "coil_system.limits.max_power"),  # resistance alone
    ("coil_system.coils", [], "coil_system.coils"),
    ("coil_system.currents", DELETE, "coil_system.currents"),
    ("device.stiffening", 0.5, "device.stiffening"),
    ("device.magnets.0.kind", "bead", "device.magnets[0].kind"),
    ("device.magnets.0.length_mm", "5", "device.magnets[0].length_mm"),
]


@pytest.mark.parametrize("path,value,key", BAD,  # ids stable across processes (pytest-xdist compares them)
                         ids=[(f"{p} deleted" if v is DELETE else f"{p}={v!r}")[:60] for p, v, _ in BAD])
def test_bad_input_refused_by_name(path, value, key):
    with pytest.raises(SceneFileError) as e:
        SceneSpec.from_dict(mutate(base(), path, value))
    assert key in str(e.value), str(e.value)


def test_bare_number_refused():
    """0.04 without a unit is not read as 0.04 m (nor 25 as 25 T): the error says how to write it."""
    d = mutate(base(), "coil_system.coils.0.radius_mm", DELETE)
    d = mutate(d, "coil_system.coils.0.radius", 0.04)
    d = mutate(d, "device.magnets.0.remanence_T", DELETE)
    d = mutate(d, "device.magnets.0.remanence", 1.45)
    with pytest.raises(SceneFileError) as e:
        SceneSpec.from_dict(d)
    msg = str(e.value)
    assert len(e.value.problems) == 2 and msg.count("a bare number is not read as SI") == 2, msg
    assert 'radius = "0.04 m" or radius_m = 0.04' in msg and "device.magnets[0].remanence" in msg


def test_radius_given_twice_and_all_problems_at_once():
    d = mutate(base(), "coil_system.coils.0.radius", "40 mm")  # beside radius_mm
    d = mutate(d, "device.magnets.0.start_mm", 60.0)
    with pytest.raises(SceneFileError) as e:
        SceneSpec.from_dict(d)
    assert len(e.value.problems) == 2 and "given twice" in str(e.value) and "beyond the rod" in str(e.value)


@pytest.mark.slow
def test_every_coil_and_magnet_kind_builds():
    """Each coil kind, the cuboid with keyframed pose and the sphere with a fixed rotation vector
    build to the Python objects (fields at a point equal to round-off)."""
    d = base()
    d["coil_system"]["coils"] = [
        {"kind": "loop", "radius_mm": 40, "centre_mm": [0, 0, -100]},
        {"kind": "maxwell", "radius_cm": 5, "turns": 10, "centre_mm": [0, -100, 0], "axis": [0, 1, 0]},
        {"kind": "solenoid", "radius_mm": 20, "length_mm": 40, "turns": 300, "n_loops": 4, "centre_mm": [-100, 0, 0],
         "axis": [1, 0, 0]},
        {"kind": "sheet_solenoid", "radius_mm": 20, "length_mm": 40, "turns": 300, "centre_mm": [100, 0, 0]},
        {"kind": "thick", "inner_radius_mm": 10, "outer_radius_mm": 20, "length_mm": 30, "turns": 200,
         "n_radial": 2, "n_axial": 2, "centre_mm": [0, 100, 0]},
        {"kind": "loops", "radii_mm": [30, 35], "offsets_mm": [-5, 5], "turns": [50, -50], "centre_mm": [0, 0, 100]},
        {"kind": "dipole", "positions_mm": [[0, 0, 150], [0, 0, 160]], "moments_cm2": [[0, 0, 100], [0, 0, 50]]},
    ]
    d["coil_system"]["currents"] = {"kind": "constant", "values_A": [1.0, -1.0, 2.0, 0.5, 1.5, -2.0, 3.0]}
    del d["coil_system"]["limits"]
    d["magnets"] += [
        {"kind": "cuboid", "dimensions_mm": [10, 6, 4], "polarisation_T": [0.3, -0.7, 1.1],
         "pose": {"kind": "keyframes", "times_s": [0.0, 1.0], "positions_mm": [[0, 0, -90], [10, 0, -90]],
                  "rotvecs_deg": [[0, 0, 0], [0, 45, 0]]}},
        {"kind": "sphere", "radius_mm": 5, "polarisation": "1.2 T", "pose": {"kind": "fixed", "position_mm": [0, 90, 0],
                                                                             "rotvec_rad": [0.1, 0.2, 0.3]}},
    ]
    scene = SceneSpec.from_dict(d).build_scene()
    cs, cyl, cub, sph = scene.field.fields
    ref = [coils.LoopCoil(0.04, centre=(0, 0, -0.1)),
           coils.maxwell_pair(0.05, 10, centre=(0, -0.1, 0), axis=(0, 1, 0)),
           coils.LoopPack.solenoid(0.02, 0.04, 300, 4, centre=(-0.1, 0, 0), axis=(1, 0, 0)),
           coils.SheetSolenoid(0.02, 0.04, 300, centre=(0.1, 0, 0)),
           coils.LoopPack.thick(0.01, 0.02, 0.03, 200, 2, 2, centre=(0, 0.1, 0)),
           coils.LoopPack([0.03, 0.035], [-0.005, 0.005], [50, -50], centre=(0, 0, 0.1)),
           coils.DipoleCoil([[0, 0, 0.15], [0, 0, 0.16]], [[0, 0, 0.01], [0, 0, 0.005]])]
    kp = poses.KeyframePose([0.0, 1.0], [[0, 0, -0.09], [0.01, 0, -0.09]], [[0, 0, 0], [0, np.pi / 4, 0]])
    cub_ref = magnets.CuboidMagnet((0.01, 0.006, 0.004), (0.3, -0.7, 1.1), pose=kp)
    sph_ref = magnets.SphereMagnet(0.005, 1.2, pose=poses.FixedPose((0, 0.09, 0), (0.1, 0.2, 0.3)))

    @jax.jit
    def fields(cs, ref, mags, x):
        return cs.unit_fields(x), jnp.stack([c.unit_field(x) for c in ref], -1), [m(x, 0.4) for m in mags]

    B, Bref, M = fields(cs, ref, [cub, sph, cub_ref, sph_ref], jnp.array([0.004, -0.003, 0.002]))
    np.testing.assert_allclose(np.asarray(B), np.asarray(Bref), rtol=1e-13, atol=1e-20)
    for mine, theirs in ((M[0], M[2]), (M[1], M[3])):
        np.testing.assert_allclose(np.asarray(mine), np.asarray(theirs), rtol=1e-13)


def test_file_scene_is_the_python_scene():
    """Every array of the scene built from the file equals the scene built in Python (rod with
    its device magnet, coils, current keyframes, magnet pose); the field at the rod's nodes over
    time agrees to round-off."""
    a = SceneSpec.from_dict(base()).build_scene()
    b = python_scene()
    la, lb = jax.tree.leaves(a.rod), jax.tree.leaves(b.rod)
    assert len(la) == len(lb) and all(np.array_equal(x, y) for x, y in zip(la, lb))
    assert jax.tree.structure(a.field) == jax.tree.structure(b.field)
    for x, y in zip(jax.tree.leaves(a.field), jax.tree.leaves(b.field)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-15, atol=1e-18)
    pts, ts = a.rod.rest_phi, jnp.array([0.0, 0.03, 0.07, 0.2])
    f = jax.jit(lambda field: jax.vmap(lambda t: jax.vmap(lambda x: field(x, t))(pts))(ts))
    np.testing.assert_allclose(np.asarray(f(a.field)), np.asarray(f(b.field)), rtol=1e-13, atol=1e-18)


@pytest.mark.slow
def test_file_scene_static_tip_equals_python():
    """The static tip under the file's coil currents (t = 0.1 s, the last keyframe) and magnet
    equals the Python scene's."""
    a = SceneSpec.from_dict(base()).build_scene()
    b = python_scene()
    tips = [np.asarray(jb.solve_static(s, t=0.1, tol=1e-12, stability=False).tip) for s in (a, b)]
    assert np.linalg.norm(tips[0] - np.asarray(a.rod.rest_phi[-1])) > 1e-4  # the field bends the rod
    np.testing.assert_allclose(tips[0], tips[1], rtol=0, atol=1e-14)


def test_strong_field_at_the_rod_is_warned_about():
    """A field above a few tesla at the rod (25 meant as mT, written as T) warns when the scene is
    built, from [[fields]] in SI and from the hardware; tens of millitesla do not."""
    plain = {k: v for k, v in base().items() if k not in ("coil_system", "magnets")}
    with pytest.warns(UserWarning, match="was a value in mT"):
        SceneSpec.from_dict({**plain, "fields": [{"kind": "uniform", "b": [0.0, 0.0, 25.0]}]}).build_scene()
    loop = {"coils": [base()["coil_system"]["coils"][0]],
            "currents": {"kind": "keyframes", "times_s": [0.0, 0.1], "values_A": [[0.0], [5e4]]}}  # 50 kA at 0.1 s
    with pytest.warns(UserWarning, match="t = 0.1 s"):
        SceneSpec.from_dict({**plain, "coil_system": loop}).build_scene()
    loop["currents"]["values_A"] = [[0.0], [5.0]]
    spec = SceneSpec.from_dict({**plain, "coil_system": loop})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        bmax = sf.warn_strong_field(spec.build_scene(), spec.data)
    assert 1e-3 < bmax < 0.03  # millitesla: 2500 ampere-turns a few centimetres away


def test_example_scene_builds():
    """examples/scenes/C1_eight_coils.toml: the C1 catheter's two ring magnets, eight coils under
    their limits, the field below C1's 30 mT at the rod."""
    spec = load_scene(EX / "C1_eight_coils.toml")
    assert loads_scene(dumps_scene(spec)) == spec
    scene, integrator, run = spec.build()
    cs = scene.field
    assert isinstance(cs, coils.CoilSystem) and cs.n_coils == 8
    np.testing.assert_allclose(float(scene.rod.node_dipole().sum(0)[0]), 2 * 0.0037312125, rtol=1e-6)
    bmax = sf.warn_strong_field(scene, spec.data)
    assert bmax < 0.03


def test_reference_page_names_every_key():
    page = (ROOT / "docs" / "scene_files.md").read_text(encoding="utf-8")
    names = {"coil_system", "magnets", "device", "stiffening", "limits", "currents", "pose"}
    for table in (sf._COILS, sf._CURRENTS, sf._MAGNETS, sf._POSES, sf._DEVICE_MAGNETS):
        names |= set(table)
        for keys in table.values():
            names |= set(keys)
    names |= set(sf._LIMITS)
    missing = sorted(n for n in names if not re.search(rf"\b{re.escape(n)}\b", page))
    assert not missing, f"docs/scene_files.md does not name {missing}"
