"""Triangle-mesh obstacles: the sampled signed distance against closed forms, its gradient
against central differences, a rod on a mesh floor against the analytic half-space, and bad
meshes refused by name."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

import jaxbeam as jb  # noqa: E402
from jaxbeam.environment.contact import Contact, contact_forces  # noqa: E402
from jaxbeam.environment.mesh_sdf import MeshObstacle, mesh_signed_distance  # noqa: E402
from jaxbeam.environment.obstacles import HalfSpace, Sphere  # noqa: E402

HALF = np.array([0.01, 0.005, 0.005])  # half-sides of the test box (m)


def box_distance(p, centre=(0.0, 0.0, 0.0), half=HALF):
    q = np.abs(np.asarray(p) - centre) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(-1), 0.0)


def _eval(ob, p):
    return np.asarray(jax.jit(jax.vmap(ob.distance, in_axes=(0, None)))(jnp.asarray(p), 0.0))


def test_box_mesh_distance_converges_with_the_grid():
    """A box mesh's exact distance (NumPy, at construction) is the analytic box distance; the
    interpolated grid is within 0.25 h of it near the surface (the box's edges, corners and the
    medial planes inside are kinks of the exact distance, so the error is first order there) and
    its rms error decreases as the grid is refined."""
    box = trimesh.creation.box(2 * HALF)
    p = np.random.default_rng(0).uniform(-1.2, 1.2, (3000, 3)) * (HALF + 2e-3)
    exact = box_distance(p)
    assert np.allclose(mesh_signed_distance(box.vertices, box.faces, p), exact, atol=1e-15)
    near = np.abs(exact) < 2e-3
    rms = []
    for h in (1e-3, 5e-4):
        err = _eval(MeshObstacle(box, spacing=h), p)[near] - exact[near]
        assert np.max(np.abs(err)) < 0.25 * h
        rms.append(np.sqrt(np.mean(err**2)))
    assert rms[1] < 0.75 * rms[0], rms


def test_icosphere_mesh_against_the_sphere():
    """An icosphere mesh against the analytic :class:`Sphere`: within the mesh's own deviation from
    the sphere (its flat faces) plus a tenth of the grid spacing; the signs agree wherever the
    distance exceeds that."""
    R = 0.01
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=R)
    ob = MeshObstacle(mesh, resolution=12)
    h = float(ob.spacing)
    p = np.random.default_rng(1).uniform(-1.3 * R, 1.3 * R, (2000, 3))
    d = _eval(ob, p)
    sphere = np.asarray(jax.vmap(Sphere(jnp.zeros(3), R).distance, in_axes=(0, None))(jnp.asarray(p), 0.0))
    faceted = np.abs(mesh_signed_distance(mesh.vertices, mesh.faces, p) - sphere).max()  # the mesh's own error
    assert faceted < 3e-2 * R
    inside = np.all(np.abs(p) <= np.asarray(ob.upper), axis=1)
    assert np.max(np.abs(d - sphere)[inside]) < faceted + 0.1 * h
    far = np.abs(sphere) > faceted + 0.1 * h
    assert np.all(np.sign(d[far]) == np.sign(sphere[far]))


def test_mesh_distance_gradient_and_lumen():
    """The automatic gradient of the interpolated distance matches central differences (it is the
    derivative of a C² spline), is a unit normal near a face, and is finite everywhere, including
    outside the grid's box; ``lumen=True`` flips the sign (free space inside)."""
    box = trimesh.creation.box(2 * HALF)
    ob = MeshObstacle(box, spacing=1e-3)
    lum = MeshObstacle(box, spacing=1e-3, lumen=True)
    pts = jnp.asarray(np.random.default_rng(2).uniform(-1.0, 1.0, (8, 3)) * (HALF + 3e-3))
    g = jax.jit(jax.vmap(ob.gradient, in_axes=(0, None)))(pts, 0.0)
    eps = 1e-7
    steps = eps * jnp.concatenate([jnp.eye(3), -jnp.eye(3)])  # (6, 3)
    d = _eval(ob, (pts[:, None, :] + steps[None]).reshape(-1, 3)).reshape(-1, 6)
    assert np.allclose(g, (d[:, :3] - d[:, 3:]) / (2 * eps), rtol=1e-6, atol=1e-7)
    top = jnp.array([0.002, 0.001, HALF[2] + 5e-4])  # above the middle of the top face
    assert np.allclose(ob.gradient(top), [0.0, 0.0, 1.0], atol=1e-2)  # kinks inside the box are 4 cells away
    assert np.isclose(float(ob(top)), 5e-4, atol=1e-6)
    assert np.isclose(float(lum(top)), -float(ob(top)))
    outside = jnp.array([0.05, 0.0, 0.0])  # beyond the grid: continued by the distance to the box
    assert np.all(np.isfinite(ob.gradient(outside))) and float(ob(outside)) > 0 > float(lum(outside))


@pytest.mark.slow
def test_rod_on_a_mesh_floor_matches_the_half_space():
    """A heavy rod clamped horizontally 1 mm above a floor sags onto it (as in
    test_heavy_rod_touching_down_on_a_floor): with the floor a box mesh (a slab, flat top at z = 0)
    the equilibrium and the floor's total reaction equal those of the analytic HalfSpace — the
    spline reproduces the linear distance above a face."""
    r, H, N, L = 1e-3, 1e-3, 20, 0.1
    rod = jb.Rod.straight(L, N, jb.CircularSection(r), jb.Material(E=5e6, nu=0.5, rho=2000.0),
                          origin=(0.0, 0.0, r + H))
    slab = trimesh.creation.box((0.16, 0.06, 0.06))  # its medial planes ≥ 12 cells from the rod
    slab.apply_translation((0.05, 0.0, -0.03))
    floors = {"mesh": MeshObstacle(slab, spacing=2.5e-3), "plane": HalfSpace()}
    out = {}
    for name, floor in floors.items():
        c = Contact.for_rod(rod, (floor,), r)
        scene = jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81]), contact=c)
        res = jb.solve_static(scene, stability=False)
        out[name] = (np.asarray(res.state.phi), float(contact_forces(c, rod, res.state.phi, 0.0)[:, 2].sum()))
    (pm, fm), (pp, fp) = out["mesh"], out["plane"]
    assert fp > 0.3 * float(rod.rhoA[0]) * 9.81 * L  # the floor carries a good part of the weight
    assert np.max(np.abs(pm - pp)) < 1e-3 * r
    assert abs(fm - fp) < 1e-4 * fp


def test_bad_meshes_refused_by_name(tmp_path):
    """Files are read by name (STL, OBJ); an empty, an open (non-watertight) or an inconsistently
    wound mesh is refused naming the mesh and the defect; an inward-wound one is turned outward."""
    box = trimesh.creation.box(2 * HALF)
    stl, obj = tmp_path / "box.stl", tmp_path / "box.obj"
    box.export(stl)
    box.export(obj)
    ref = MeshObstacle(box, spacing=2e-3)
    for f in (stl, obj):
        ob = MeshObstacle(str(f), spacing=2e-3)
        assert ob.name == f"MeshObstacle {f.name!r}"
        assert np.allclose(ob.coefficients, ref.coefficients, rtol=0, atol=1e-8)  # STL stores float32
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    open_box.export(tmp_path / "open.stl")
    with pytest.raises(ValueError, match=r"'open.stl': the mesh is not watertight"):
        MeshObstacle(str(tmp_path / "open.stl"))
    with pytest.raises(ValueError, match="'empty': the mesh is empty"):
        MeshObstacle((np.zeros((0, 3)), np.zeros((0, 3), int)), name="empty")
    flipped = box.faces.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(ValueError, match="winding is inconsistent"):
        MeshObstacle((box.vertices, flipped), name="twisted")
    inward = MeshObstacle((box.vertices, box.faces[:, ::-1]), spacing=2e-3)
    assert float(inward(jnp.zeros(3))) < 0
    with pytest.raises(FileNotFoundError, match="nowhere.stl"):
        MeshObstacle(str(tmp_path / "nowhere.stl"))
    with pytest.raises(ValueError, match="MeshObstacle.spacing"):
        MeshObstacle(box, spacing=-1.0)


MESH_SCENE = """
[rod]
length = 0.05
n_elements = 4
section = { kind = "circular", radius = 0.001 }
material = { E = 5e6, nu = 0.5, rho = 2000.0 }

[contact]
radius = 0.001

[[contact.obstacles]]
kind = "mesh"
file = "floor.stl"
resolution = 32
scale = 1e-3

[integrator]
kind = "generalized_alpha"
dt = 1e-3

[output]
t_end = 0.01
"""


def test_scene_file_mesh_obstacle(tmp_path):
    """A ``kind = "mesh"`` obstacle names its file relative to the scene file (here in mm, scaled
    to m): the built obstacle is the mesh's distance, the file round-trips, and a missing file or
    a bad key is refused by name."""
    from jaxbeam.io.scenefile import SceneFileError, dumps_scene, load_scene, loads_scene

    box = trimesh.creation.box((60.0, 60.0, 40.0))  # mm: top face at z = 20 mm
    box.export(tmp_path / "floor.stl")
    (tmp_path / "scene.toml").write_text(MESH_SCENE)
    spec = load_scene(tmp_path / "scene.toml")
    scene = spec.build_scene()
    ob = scene.contact.obstacles[0]
    assert isinstance(ob, MeshObstacle)
    d = _eval(ob, np.array([[0.0, 0.0, 0.023], [0.01, -0.01, 0.021]]))
    assert np.allclose(d, [0.003, 0.001], atol=1e-5)  # heights above the top face (m)
    assert loads_scene(dumps_scene(spec)) == spec
    with pytest.raises(SceneFileError, match=r"contact\.obstacles\[0\]\.file"):
        loads_scene(MESH_SCENE).build_scene()  # text scene: looked for in the working directory
    with pytest.raises(SceneFileError, match=r"contact\.obstacles\[0\]\.resolution"):
        loads_scene(MESH_SCENE.replace("resolution = 32", "resolution = 2"))
