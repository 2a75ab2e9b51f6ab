"""Triangle-mesh obstacles (anatomy, fixtures) as a precomputed signed-distance grid.

:class:`MeshObstacle` reads an STL/OBJ/PLY surface (with ``trimesh``, the optional extra
``jaxbeam[mesh]``) or takes vertices and faces, and at construction — in NumPy, once — samples the
exact signed distance of the closed surface on a regular grid: the distance to the nearest
triangle (found with a k-d tree over triangle centroids, exact: every triangle that could be
nearer than the best candidate is tested), its sign from the angle-weighted pseudo-normal of the
nearest feature (face, edge or vertex; correct for any closed, consistently oriented surface).
At run time the grid is evaluated in JAX by **tricubic B-spline interpolation** (coefficients
prefiltered at construction so that the spline passes through the samples): C² in the position,
so the contact forces are C¹ and Newton's Jacobians continuous, with an interpolation error
O(h⁴) where the distance is smooth (``h`` the grid spacing) and O(h²·curvature) next to the
mesh's own sharp edges and the medial axis, where the exact distance has kinks.

The mesh must be non-empty, watertight and consistently wound (refused otherwise, by name); an
inward-wound mesh is turned outward. ``lumen=False``: the enclosed volume is solid (a bone, a
fixture); ``lumen=True``: it is the free space (a vessel's inner surface), so ``d > 0`` inside.
Outside the grid's box the distance continues as ``d(clamp(x)) ± |x − clamp(x)|`` (+ for a solid,
− for a lumen): continuous, but not smooth across the box, so keep the rod inside it (``margin``).
"""

from __future__ import annotations

import itertools
import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_positive
from .obstacles import AbstractObstacle, safe_norm

__all__ = ["MeshObstacle", "mesh_signed_distance"]

#: grid cells added around the margin so that the spline prefilter's boundary condition (mirror)
#: has decayed (by 0.268 per cell) where the distance is evaluated
_GUARD = 3


# --------------------------------------------------------------------------- exact distance (NumPy)
def _closest_on_triangles(p, a, b, c):
    """Closest points on triangles ``(a, b, c)`` to points ``p`` (all (M, 3)) and the feature they
    lie on: 0 the face, 1/2/3 the vertex a/b/c, 4/5/6 the edge ab/bc/ca (Ericson's regions)."""
    dot = lambda u, v: np.einsum("ij,ij->i", u, v)
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp = p - b
    d3, d4 = dot(ab, bp), dot(ac, bp)
    cp = p - c
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        den = va + vb + vc
        v, w = vb / den, vc / den
    conds = [(d1 <= 0) & (d2 <= 0), (d3 >= 0) & (d4 <= d3), (vc <= 0) & (d1 >= 0) & (d3 <= 0),
             (d6 >= 0) & (d5 <= d6), (vb <= 0) & (d2 >= 0) & (d6 <= 0),
             (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)]
    codes = np.array([1, 2, 4, 3, 6, 5])
    feature = np.select(conds, codes, 0)
    q = a + ab * np.nan_to_num(v)[:, None] + ac * np.nan_to_num(w)[:, None]  # face interior
    q = np.where((feature == 1)[:, None], a, q)
    q = np.where((feature == 2)[:, None], b, q)
    q = np.where((feature == 3)[:, None], c, q)
    q = np.where((feature == 4)[:, None], a + np.nan_to_num(t_ab)[:, None] * ab, q)
    q = np.where((feature == 6)[:, None], a + np.nan_to_num(t_ac)[:, None] * ac, q)
    q = np.where((feature == 5)[:, None], b + np.nan_to_num(t_bc)[:, None] * (c - b), q)
    return q, feature


def _pseudo_normals(V, F):
    """Face normals (F, 3), angle-weighted vertex normals (V, 3) and edge normals per face edge
    (F, 3, 3): edges ab, bc, ca, each the sum of its two faces' normals (Bærentzen & Aanæs)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)

    def angle(p, q, r):  # interior angle at p
        u, v = q - p, r - p
        return np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))

    vn = np.zeros_like(V)
    for k, (p, q, r) in enumerate(((a, b, c), (b, c, a), (c, a, b))):
        np.add.at(vn, F[:, k], angle(p, q, r)[:, None] * n)
    edges = np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], 1)  # (F, 3, 2)
    key = np.sort(edges, axis=2).reshape(-1, 2)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    en = np.zeros((inv.max() + 1, 3))
    np.add.at(en, inv, np.repeat(n, 3, axis=0))
    return n, vn, en[inv].reshape(-1, 3, 3)


def mesh_signed_distance(vertices, faces, points, chunk=4096):
    """Exact signed distance (positive outside) of ``points`` (P, 3) to the closed, outward-wound
    triangle mesh ``(vertices (V, 3), faces (F, 3))``, in NumPy (a k-d tree over triangle
    centroids finds every triangle that can be nearest)."""
    from scipy.spatial import cKDTree

    V = np.asarray(vertices, float)
    F = np.asarray(faces, np.int64)
    P = np.asarray(points, float).reshape(-1, 3)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cen = (A + B + C) / 3
    rmax = float(np.max(np.linalg.norm(np.stack([A, B, C]) - cen, axis=2)))
    tree = cKDTree(cen)
    fn, vn, en = _pseudo_normals(V, F)
    nf = len(F)
    k0 = min(8, nf)
    best = np.empty(len(P))
    for s in range(0, len(P), chunk):  # an upper bound: the nearest of k0 triangles by centroid
        p = np.repeat(P[s:s + chunk], k0, 0)
        cand = tree.query(P[s:s + chunk], k=k0)[1].ravel()
        q, _ = _closest_on_triangles(p, A[cand], B[cand], C[cand])
        best[s:s + chunk] = np.min(np.linalg.norm(p - q, axis=1).reshape(-1, k0), axis=1)
    # every triangle nearer than that has a point within it, so its centroid within best + r_T
    # (r_T its centroid–vertex radius): test exactly those
    rT = np.max(np.linalg.norm(np.stack([A, B, C]) - cen, axis=2), axis=0)
    out = np.empty(len(P))
    for s in range(0, len(P), chunk):
        p, b = P[s:s + chunk], best[s:s + chunk]
        lists = tree.query_ball_point(p, b + rmax * (1 + 1e-9), return_sorted=False)
        counts = np.fromiter(map(len, lists), np.int64, len(lists))
        pi = np.repeat(np.arange(len(p)), counts)
        ti = np.fromiter(itertools.chain.from_iterable(lists), np.int64, int(counts.sum()))
        keep = np.linalg.norm(p[pi] - cen[ti], axis=1) - rT[ti] <= b[pi] * (1 + 1e-9) + 1e-300
        pi, ti = pi[keep], ti[keep]
        q, feat = _closest_on_triangles(p[pi], A[ti], B[ti], C[ti])
        dist = np.linalg.norm(p[pi] - q, axis=1)
        order = np.lexsort((dist, pi))  # per point, the nearest first
        first = order[np.r_[0, np.flatnonzero(np.diff(pi[order])) + 1]]
        tri, f, qq = ti[first], feat[first], q[first]
        nrm = fn[tri]
        for code, vk in ((1, 0), (2, 1), (3, 2)):
            m = f == code
            nrm[m] = vn[F[tri[m], vk]]
        for code, ek in ((4, 0), (5, 1), (6, 2)):
            m = f == code
            nrm[m] = en[tri[m], ek]
        sgn = np.where(np.einsum("ij,ij->i", p - qq, nrm) < 0, -1.0, 1.0)
        out[s:s + chunk] = sgn * dist[first]
    return out


# --------------------------------------------------------------------------- reading and checking
def _load(source, name):
    """(vertices, faces, name) from a file name, a trimesh.Trimesh or a (vertices, faces) pair."""
    if isinstance(source, (str, os.PathLike)):
        try:
            import trimesh
        except ImportError:
            raise ImportError("MeshObstacle: reading a mesh file needs trimesh (pip install 'jaxbeam[mesh]')") from None
        path = os.fspath(source)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"MeshObstacle: mesh file {path!r} not found")
        mesh = trimesh.load(path, force="mesh", process=True)
        return _from_trimesh(mesh, name or os.path.basename(path))
    if type(source).__name__ == "Trimesh":
        return _from_trimesh(source, name or "mesh")
    try:
        V, F = source
    except (TypeError, ValueError):
        raise ValueError("MeshObstacle needs a file name, a trimesh.Trimesh or a (vertices, faces) pair") from None
    V, F = np.asarray(V, float), np.asarray(F)
    name = name or "mesh"
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"MeshObstacle {name!r}: vertices must be (V, 3) and faces (F, 3); "
                         f"got {V.shape} and {F.shape}")
    if len(F) == 0:
        raise ValueError(f"MeshObstacle {name!r}: the mesh is empty (no triangles)")
    try:
        import trimesh
    except ImportError:
        return (*_check_closed(V, F.astype(np.int64), name), name)
    return _from_trimesh(trimesh.Trimesh(V, F, process=True), name)


def _from_trimesh(mesh, name):
    if mesh.is_empty or len(mesh.faces) == 0:
        raise ValueError(f"MeshObstacle {name!r}: the mesh is empty (no triangles)")
    V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)
    return (*_check_closed(V, F, name), name)


def _check_closed(V, F, name):
    """Refuse a non-watertight or inconsistently wound mesh; orient it outward."""
    if len(F) == 0:
        raise ValueError(f"MeshObstacle {name!r}: the mesh is empty (no triangles)")
    if not np.all(np.isfinite(V)):
        raise ValueError(f"MeshObstacle {name!r}: vertices contain NaN or inf")
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    F = F[area > 0]  # degenerate triangles carry no surface
    directed = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    und = np.sort(directed, axis=1)
    _, counts = np.unique(und, axis=0, return_counts=True)
    open_edges = int(np.sum(counts != 2))
    if open_edges:
        raise ValueError(f"MeshObstacle {name!r}: the mesh is not watertight ({open_edges} edges are not shared by "
                         "exactly two triangles); a signed distance needs a closed surface — repair it "
                         "(e.g. trimesh.repair.fill_holes) or cap the open ends")
    _, dcounts = np.unique(directed, axis=0, return_counts=True)
    if np.any(dcounts != 1):
        raise ValueError(f"MeshObstacle {name!r}: the triangles' winding is inconsistent (an edge is traversed twice "
                         "in the same direction); fix the orientation (e.g. trimesh.repair.fix_winding)")
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
    if volume < 0:
        F = F[:, ::-1]
    return V, F


# --------------------------------------------------------------------------- B-spline evaluation
def _bspline_weights(f):
    """Uniform cubic B-spline weights (4,) at the fraction ``f`` ∈ [0, 1] of a cell."""
    g = 1.0 - f
    return jnp.stack([g**3, 3 * f**3 - 6 * f**2 + 4, -3 * f**3 + 3 * f**2 + 3 * f + 1, f**3]) / 6.0


class MeshObstacle(AbstractObstacle):
    """A closed triangle mesh as an obstacle: its signed distance sampled on a grid of spacing
    ``spacing`` (m; default: the longest side of the mesh's box over ``resolution`` cells) over the
    mesh's box widened by ``margin`` (m; default 4 cells) on every side, evaluated by tricubic
    B-spline interpolation (see the module docstring).

    ``source``: a file name (STL, OBJ, PLY, ...: read with trimesh), a ``trimesh.Trimesh``, or a
    ``(vertices (V, 3), faces (F, 3))`` pair, in metres (``scale`` multiplies the coordinates, e.g.
    1e-3 for a file in mm). ``lumen=True``: the enclosed volume is free space (a vessel's inner
    wall). ``name``: shown in messages (default the file name). Use :class:`~jaxbeam.environment.obstacles.Moving`
    to move it rigidly."""

    coefficients: jax.Array  # (nx, ny, nz) B-spline coefficients of the sampled distance
    origin: jax.Array  # (3,) position of grid node (0, 0, 0)
    spacing: jax.Array  # grid spacing (m)
    lower: jax.Array  # (3,) corner of the evaluation box
    upper: jax.Array  # (3,) opposite corner
    lumen: bool = eqx.field(static=True, default=False)
    label: str = eqx.field(static=True, default="mesh")

    def __init__(self, source, *, spacing=None, resolution=64, margin=None, lumen=False, scale=1.0, name=None):
        from scipy.ndimage import spline_filter

        V, F, label = _load(source, name)
        check_positive("MeshObstacle.scale", scale)
        V = V * float(scale)
        lo, hi = V.min(0), V.max(0)
        extent = float(np.max(hi - lo))
        if spacing is None:
            if not isinstance(resolution, (int, np.integer)) or resolution < 4:
                raise ValueError(f"MeshObstacle.resolution must be an integer ≥ 4; got {resolution!r}")
            spacing = extent / resolution
        check_positive("MeshObstacle.spacing", spacing)
        h = float(spacing)
        margin = 4 * h if margin is None else float(margin)
        check_positive("MeshObstacle.margin", margin, allow_zero=True)
        lower, upper = lo - margin, hi + margin
        n = np.ceil((upper - lower) / h - 1e-9).astype(int) + 1 + 2 * _GUARD
        cells = int(np.prod(n))
        if cells > 2e7:
            raise ValueError(f"MeshObstacle {label!r}: a grid of {n.tolist()} nodes ({cells:.3g}) is too large; "
                             "choose a coarser spacing or a smaller margin")
        origin = lower - _GUARD * h
        axes = [origin[i] + h * np.arange(n[i]) for i in range(3)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        d = mesh_signed_distance(V, F, pts).reshape(n)
        if lumen:
            d = -d
        coef = spline_filter(d, order=3, mode="mirror")
        self.coefficients = jnp.asarray(coef)
        self.origin = jnp.asarray(origin)
        self.spacing = jnp.asarray(h)
        self.lower, self.upper = jnp.asarray(lower), jnp.asarray(upper)
        self.lumen = bool(lumen)
        self.label = str(label)

    @property
    def name(self) -> str:
        return f"MeshObstacle {self.label!r}"

    @property
    def shape(self):
        """Grid nodes per axis."""
        return self.coefficients.shape

    def _spline(self, x):
        c = self.coefficients
        u = (x - self.origin) / self.spacing
        last = jnp.asarray(c.shape, u.dtype) - 3.0  # the last cell whose stencil i−1 … i+2 is in the grid
        i = jnp.clip(jnp.floor(u), 1.0, last)
        f = u - i
        block = jax.lax.dynamic_slice(c, tuple((i - 1).astype(jnp.int32)), (4, 4, 4))
        wx, wy, wz = (_bspline_weights(f[k]) for k in range(3))
        return jnp.einsum("i,j,k,ijk->", wx, wy, wz, block)

    def distance(self, x, t):
        x = jnp.asarray(x)
        y = jnp.clip(x, self.lower.astype(x.dtype), self.upper.astype(x.dtype))
        out = safe_norm(x - y)
        return self._spline(y) + (-out if self.lumen else out)
