"""Scene files: validation (every problem reported with its key), round trips, building."""

from pathlib import Path

import jax
import numpy as np
import pytest
from helpers import DELETE, mutate

from jaxbeam.io.scenefile import SceneFileError, SceneSpec, dumps_scene, load_scene, loads_scene, save_scene

EX = Path(__file__).resolve().parents[1] / "examples" / "scenes"


def base():
    return {
        "meta": {"name": "t", "units": "SI"},
        "rod": {"length": 0.05, "n_elements": 5, "section": {"kind": "circular", "radius": 1e-3},
                "material": {"E": 5e6, "nu": 0.5, "rho": 2000.0}},
        "gravity": {"g": [0.0, 0.0, -9.81]},
        "integrator": {"kind": "explicit_lgvi", "dt": 1e-5},
        "output": {"t_end": 0.003, "save_interval": 1e-4},
    }


FIELD = {"kind": "uniform", "b": [0.0, 0.0, 0.02]}
LOAD = {"kind": "end_force", "force": [0.0, 0.0, 1e-3]}

BAD = [  # (key path to change, new value, key path expected in the error)
    ("rod.length", "50 mm", "rod.length"),
    ("rod.length", -0.05, "rod.length"),
    ("rod.length", 0, "rod.length"),
    ("rod.n_elements", 5.5, "rod.n_elements"),
    ("rod.n_elements", 0, "rod.n_elements"),
    ("rod.material.E", -1.0, "rod.material.E"),
    ("rod.material.E", True, "rod.material.E"),
    ("rod.material.E", DELETE, "rod.material.E"),
    ("rod.material.rho", 0.0, "rod.material.rho"),
    ("rod.material.nu", 0.7, "rod.material.nu"),
    ("rod.material.G", 1e6, "rod.material.nu"),  # both nu and G
    ("rod.section.kind", "hexagon", "rod.section.kind"),
    ("rod.section.radius", DELETE, "rod.section.radius"),
    ("rod.section.radius", [1e-3, 1e-3, 1e-3], "rod.section.radius"),  # not (n_elements,)
    ("rod.section.radius", "__import__('os').system('true')", "rod.section.radius"),  # never evaluated
    ("rod.colour", "red", "rod.colour"),
    ("solver", {"x": 1}, "solver"),
    ("gravity.g", [0.0, -9.81], "gravity.g"),
    ("fields", [{"kind": "uniform", "b": [[0.0, 0.0, 1.0]]}], "fields[0].b"),
    ("fields", [{"kind": "piecewise_linear", "times": [0.0, 0.2, 0.1], "values": [[0, 0, 0]] * 3}], "fields[0].times"),
    ("fields", [{"kind": "uniform", "b": [0, 0, 1], "position": [0, 0, 0]}], "fields[0].position"),
    ("loads", [{"kind": "end_force", "force": "10 N"}], "loads[0].force"),
    ("loads", [{**LOAD, "end": "middle"}], "loads[0].end"),
    ("boundary.left", "welded", "boundary.left.kind"),
    ("boundary.left", {"kind": "clamped", "rotation": [[1, 0, 0], [0, 2, 0], [0, 0, 1]]}, "boundary.left.rotation"),
    ("integrator.dt", 0.0, "integrator.dt"),
    ("integrator.kind", "rk4", "integrator.kind"),
    ("integrator.options", {"bogus": 1}, "integrator.options.bogus"),
    ("output.t_end", 0.0030005, "output.t_end"),
    ("output.save_interval", 7e-5, "output.save_interval"),
    ("output", DELETE, "output"),
    ("drag", {"c": -1.0}, "drag.c"),
    ("drag", {"c": [0.1, 0.2]}, "drag.c"),  # not (N+1,)
    ("damping", {"kind": "kelvin_voigt", "alpha": 1e-3, "F": 1.0, "G": 1.0}, "damping.alpha"),
    ("meta.units", "mm", "meta.units"),  # inconsistent units: only SI values are accepted
    ("rod.section", {"kind": "tube", "outer_radius": 1e-3, "inner_radius": 2e-3}, "rod.section.inner_radius"),
    ("rod.magnetisation", {"kind": "axial", "M": [1e5, 0.0, 0.0]}, "rod.magnetisation.M"),
    ("rod.magnetisation", {"kind": "axial", "mu": 1.0}, "rod.magnetisation.mu"),
    ("rod.model", "cosserat-ish", "rod.model"),
    ("rod.rest_shape", {"kind": "arc", "radius": 0.1, "angle": 1.0}, "rod.length"),  # 0.1 m arc ≠ 0.05 m
    ("rod.rest_shape", {"kind": "arc", "radius": -0.1, "angle": 0.5}, "rod.rest_shape.radius"),
    ("rod.rest_shape", {"kind": "nodes", "positions": [[0, 0, 0]] * 6}, "rod.rest_shape.positions"),
    ("rod.rest_shape", {"kind": "helix"}, "rod.rest_shape.kind"),
    ("fields", [{"kind": "gradient", "b0": [0, 0, 0], "gradient": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}], "fields[0].gradient"),
    ("boundary.left", {"kind": "clamped", "motion": {"times": [0.0, 0.0], "positions": [[0, 0, 0]] * 2}}, "boundary.left.motion.times"),
    ("boundary.left", {"kind": "clamped", "motion": {"times": [0.0, 1.0], "positions": [[0, 0, 0]]}}, "boundary.left.motion.positions"),
    ("boundary.left", {"kind": "pinned", "motion": {"times": [0.0, 1.0], "positions": [[0, 0, 0]] * 2}}, "boundary.left.motion"),
]


def test_base_is_valid():
    spec = SceneSpec.from_dict(base())
    scene, integ, rs = spec.build()
    assert scene.rod.n_elements == 5 and integ.dt == 1e-5 and len(rs.save_times) == 31


@pytest.mark.parametrize(
    "path,value,key", BAD, ids=[f"{i}-{b[0]}=" + ("<deleted>" if b[1] is DELETE else repr(b[1]))[:30] for i, b in enumerate(BAD)]
)
def test_malformed_rejected_naming_key(path, value, key):
    with pytest.raises(SceneFileError) as e:
        SceneSpec.from_dict(mutate(base(), path, value))
    paths = [p for p, _, _ in e.value.problems]
    assert key in paths, (key, str(e.value))
    assert f"{key}:" in str(e.value) and "expected" in str(e.value)


def test_all_problems_reported_at_once(tmp_path):
    d = mutate(mutate(mutate(base(), "rod.length", -1.0), "rod.material.E", "5 MPa"), "integrator.extra", 3)
    p = tmp_path / "bad.toml"
    p.write_text(dumps_toml_raw(d))
    with pytest.raises(SceneFileError) as e:
        load_scene(p)
    paths = [q for q, _, _ in e.value.problems]
    assert {"rod.length", "rod.material.E", "integrator.extra"} <= set(paths)
    msg = str(e.value)
    assert "-1.0" in msg and '"5 MPa"' in msg and str(p) in msg and "in Pa" in msg


def dumps_toml_raw(d):
    from jaxbeam.io.scenefile import dump_toml

    return dump_toml(d)


def test_unparsable_and_wrong_suffix(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("rod = [")
    with pytest.raises(SceneFileError, match="valid TOML"):
        load_scene(p)
    q = tmp_path / "x.yaml"
    q.write_text("")
    with pytest.raises(SceneFileError, match=".toml or .json"):
        load_scene(q)


@pytest.mark.parametrize("name", ["P1", "P2", "P3", "G1"])
def test_examples_round_trip(name, tmp_path):
    spec = load_scene(EX / f"{name}.toml")
    assert loads_scene(dumps_scene(spec)) == spec
    save_scene(spec, tmp_path / "s.json")
    assert load_scene(tmp_path / "s.json") == spec
    assert load_scene(tmp_path / "s.json").data == spec.data


def test_p1_json_equals_toml():
    assert load_scene(EX / "P1.json") == load_scene(EX / "P1.toml")


@pytest.mark.parametrize("name", ["P1", "P2", "P3"])
def test_examples_match_cases(name):
    from jaxbeam.io.cases import case_scene

    scene = load_scene(EX / f"{name}.toml").build_scene()
    ref, _ = case_scene(name, 50)
    la, lb = jax.tree.leaves(scene), jax.tree.leaves(ref)
    assert len(la) == len(lb) and all(np.array_equal(a, b) for a, b in zip(la, lb))


def full():
    d = base()
    n = 5
    d["rod"].update(
        origin=[0.0, 0.1, 0.0], direction=[0.0, 1.0, 1.0], shear_correction=[0.9] * n,
        section={"kind": "tube", "outer_radius": [1e-3, 1.1e-3, 1.2e-3, 1.3e-3, 1.4e-3], "inner_radius": 5e-4},
        material={"E": [5e6] * n, "G": 1.7e6, "rho": 2000.0},
        magnetisation={"kind": "vector", "M": [[1e5, 0.0, 1e3]] * n},
    )
    d["fields"] = [
        {"kind": "uniform", "b": [0.0, 0.0, 0.01]},
        {"kind": "piecewise_linear", "times": [0.0, 0.001, 0.003], "values": [[0, 0, 0], [0, 0.01, 0], [0, 0, 0.02]]},
        {"kind": "spline", "times": [0.0, 0.001, 0.002], "values": [[0, 0, 0], [0, 0.01, 0], [0, 0, 0.02]]},
        {"kind": "dipole", "position": [0.0, 0.0, 0.1], "moment": [0.0, 0.0, 1.0]},
        {"kind": "dipole", "times": [0.0, 0.003], "position": [[0, 0, 0.1], [0.01, 0, 0.1]], "moment": [0.0, 0.0, 1.0]},
    ]
    d["loads"] = [
        {"kind": "end_force", "force": [0.0, 0.0, 1e-4], "follower": True, "scale": {"times": [0.0, 0.001], "values": [0.0, 1.0]}},
        {"kind": "end_moment", "moment": [0.0, 1e-6, 0.0], "end": "right"},
        {"kind": "distributed_force", "f": [[0.0, 0.0, -1e-3]] * (n + 1)},
        {"kind": "distributed_torque", "tau": [0.0, 0.0, 1e-6], "follower": True},
    ]
    d["boundary"] = {"left": {"kind": "clamped", "position": [0.0, 0.1, 0.0]}, "right": {"kind": "pinned"}}
    d["damping"] = {"kind": "kelvin_voigt", "F": [1e-3, 1e-3, 1e-3], "G": 1e-9}
    d["drag"] = {"c": [0.04] * (n + 1), "c_rot": 1e-9}
    d["integrator"]["options"] = {"check_stability": False, "max_iter": 30}
    d["output"] = {"t_end": 0.003, "save_times": [0.001, 0.002, 0.003], "chunk_saves": 2}
    return d


def test_full_featured_round_trip_and_build(tmp_path):
    spec = SceneSpec.from_dict(full())
    for suffix in (".toml", ".json"):
        p = save_scene(spec, tmp_path / f"full{suffix}")
        back = load_scene(p)
        assert back == spec
        assert dumps_scene(back, suffix[1:]) == p.read_text()  # file → spec → file is exact too
    scene, integ, rs = spec.build()
    scene2, _, _ = load_scene(tmp_path / "full.toml").build()
    la, lb = jax.tree.leaves(scene), jax.tree.leaves(scene2)
    assert all(np.array_equal(a, b) for a, b in zip(la, lb))
    assert type(scene.field).__name__ == "SumField" and len(scene.field.fields) == 5
    assert len(scene.loads) == 4 and type(scene.right).__name__ == "Pinned"
    assert integ.max_iter == 30 and not integ.check_stability
    np.testing.assert_allclose(rs.save_times, [0.0, 0.001, 0.002, 0.003])
    # the material x axis points along direction
    np.testing.assert_allclose(np.asarray(scene.rod.rest_R[0])[:, 0], np.array([0, 1, 1]) / np.sqrt(2), atol=1e-15)
    # axial M per element times A
    A = np.pi * (np.asarray(full()["rod"]["section"]["outer_radius"]) ** 2 - 5e-4**2)
    np.testing.assert_allclose(np.asarray(scene.rod.mu)[:, 0], 1e5 * A, rtol=1e-14)


def test_replace_revalidates():
    spec = SceneSpec.from_dict(base())
    assert spec.replace(**{"rod.n_elements": 7}).build_scene().rod.n_elements == 7
    with pytest.raises(SceneFileError, match="rod.n_elements"):
        spec.replace(**{"rod.n_elements": -1})


def test_curved_kirchhoff_moving_base_gradient_field(tmp_path):
    """Rest shapes (arc, nodes), the Kirchhoff model, a keyframed moving base and a gradient
    field map onto the Python objects and round-trip exactly."""
    import jaxbeam as jb

    d = base()
    d["rod"].update(model="kirchhoff", rest_shape={"kind": "arc", "radius": 0.05 / 1.2, "angle": 1.2, "normal": [0.0, 0.0, 1.0]})
    d["fields"] = [{"kind": "gradient", "b0": [0.0, 0.0, 0.01], "gradient": [[0.1, 0, 0], [0, -0.05, 0], [0, 0, -0.05]]}]
    Rz = np.asarray(jb.lie.exp_so3(jax.numpy.asarray([0.0, 0.0, 0.3]))).tolist()
    d["boundary"] = {"left": {"kind": "clamped", "motion": {"times": [0.0, 0.001, 0.003], "positions": [[0, 0, 0], [0.001, 0, 0], [0.001, 0.001, 0]],
                                                            "rotations": [np.eye(3).tolist(), np.eye(3).tolist(), Rz]}}}
    d["integrator"] = {"kind": "implicit_midpoint", "dt": 1e-4}
    d["output"] = {"t_end": 0.003, "save_interval": 1e-3}
    spec = SceneSpec.from_dict(d)
    p = save_scene(spec, tmp_path / "curved.toml")
    assert load_scene(p) == spec
    scene, integ, _ = spec.build()
    assert isinstance(scene.constraint, jb.Inextensible) and isinstance(scene.field, jb.GradientField)
    P, T = jb.arc_centreline(0.05 / 1.2, 1.2, 5, normal=(0.0, 0.0, 1.0), tangents=True)
    np.testing.assert_allclose(np.asarray(scene.rod.rest_phi), P, atol=1e-15)
    chord = 2 * (0.05 / 1.2) * np.sin(0.12)  # discrete curvature: turning angle / element chord
    np.testing.assert_allclose(np.asarray(scene.rod.kappa0)[:, 1], -0.24 / chord, rtol=1e-12)  # about −y, towards +z
    p2, R2, _, _ = scene.left.pose(0.002, scene.rod.rest_phi[0], scene.rod.rest_R[0])
    np.testing.assert_allclose(np.asarray(p2), [0.001, 0.0005, 0.0], atol=1e-15)
    np.testing.assert_allclose(np.asarray(R2), np.asarray(jb.lie.exp_so3(jax.numpy.asarray([0.0, 0.0, 0.15]))), atol=1e-14)
    # nodes: the same arc given by its nodes builds the same rest shape up to the end-tangent estimate
    d2 = mutate(d, "rod.rest_shape", {"kind": "nodes", "positions": P.tolist()})
    d2["rod"]["length"] = float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1)))
    rod2 = SceneSpec.from_dict(d2).build_scene().rod
    np.testing.assert_allclose(np.asarray(rod2.rest_phi), P, atol=1e-15)


def test_shipped_case_copies_equal_the_shared_cases():
    """jaxbeam/io/cases_data holds verbatim copies of ../shared/cases (used when that folder is
    absent); where the shared folder exists they must be byte-identical."""
    from pathlib import Path

    from jaxbeam.io import cases
    shared = Path(cases.__file__).resolve().parents[1].parent / "shared" / "cases"
    shipped = sorted(p.name for p in cases.SHIPPED.glob("*.json"))
    assert shipped, "no shipped case files"
    if not shared.is_dir():
        pytest.skip("no ../shared/cases beside the repository")
    assert shipped == sorted(p.name for p in shared.glob("*.json"))
    for name in shipped:
        assert (cases.SHIPPED / name).read_bytes() == (shared / name).read_bytes(), name
