"""Pictures of rod motions (matplotlib): centreline shapes over time (coloured by time, with a
colour bar and the field and gravity directions drawn), tip trajectories, energies with the
energy error on a log axis, strains and internal forces along the rod, and GIF/MP4 animations.

Functions take NumPy arrays (``phi`` (S, N+1, 3), ``R`` (S, N+1, 3, 3), ``ts`` (S,)) and return
the matplotlib ``Figure``; :func:`plot_results` makes every picture of a results file."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

__all__ = ["plot_snapshots", "plot_tip", "plot_energies", "plot_strains", "animate", "plot_results",
           "scene_directions"]


def _plt():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg") and not _interactive():
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _interactive():
    import os

    return bool(os.environ.get("DISPLAY")) and os.environ.get("MPLBACKEND", "").lower() != "agg"


def _box(pts):
    """Centre and half-width of the cube holding ``pts`` (equal scale on the three axes)."""
    lo, hi = pts.min(0), pts.max(0)
    return (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-9) * 1.08


def _equal_3d(ax, pts):
    c, r = _box(pts)
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)"), ax.set_zlabel("z (m)")


def _unit(v):
    v = np.asarray(v, float)
    n = float(np.linalg.norm(v))
    return None if not n > 0 else v / n


def _compass(fig, ax, field=None, gravity=None, rect=(0.0, 0.0, 0.26, 0.26)):
    """A small 3D inset, seen from the main axes' ``ax`` view, with the x, y, z axes (grey) and
    arrows for the field ``field`` (T, (3,)) and gravity ``gravity`` (m/s², (3,)) directions, so
    they are read against the axes without covering the rod. Returns the legend entries
    (colour, text with the magnitude) of the arrows drawn, and the inset."""
    handles = []
    arrows = []
    for vec, colour, label in ((field, "crimson", "B"), (gravity, "black", "g")):
        u = None if vec is None else _unit(vec)
        if u is not None:
            mag = float(np.linalg.norm(vec))
            arrows.append((u, colour, label))
            handles.append((colour, f"{label}: |{label}| = " + (f"{1e3 * mag:.3g} mT" if label == "B" else f"{mag:.3g} m/s²")))
    if not arrows:
        return handles, None
    inset = fig.add_axes(rect, projection="3d")
    inset.view_init(elev=ax.elev, azim=ax.azim)
    for k, name in enumerate("xyz"):
        d = np.eye(3)[k] * 0.5
        inset.quiver(0, 0, 0, *d, color="0.6", linewidth=1.0, arrow_length_ratio=0.2)
        inset.text(*(1.25 * d), name, color="0.45", fontsize=8, ha="center", va="center")
    e, a = np.radians(ax.elev), np.radians(ax.azim)
    view = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    across = np.array([-np.sin(a), np.cos(a), 0.0])  # the screen's horizontal
    up = np.cross(view, across)  # and vertical direction
    u0 = arrows[0][0]
    side = across if abs(u0 @ across) <= abs(u0 @ up) else up  # arrows side by side across them
    for i, (u, colour, label) in enumerate(arrows):
        o = (i - (len(arrows) - 1) / 2) * 0.6 * side
        inset.quiver(*(o - 0.5 * u), *u, color=colour, linewidth=2.0, arrow_length_ratio=0.3)
        inset.text(*(o + 0.72 * u), label, color=colour, fontsize=9, fontweight="bold", ha="center", va="center")
    inset.set_xlim(-1, 1), inset.set_ylim(-1, 1), inset.set_zlim(-1, 1)
    inset.set_box_aspect((1, 1, 1), zoom=1.5)
    inset.set_axis_off()
    return handles, inset


def _arrow_legend(ax, handles, loc="upper left"):
    """Legend of the compass arrows (with their magnitudes) and of the labelled lines of ``ax``."""
    from matplotlib.lines import Line2D

    lines, labels = ax.get_legend_handles_labels()
    lines += [Line2D([], [], color=c, lw=2.2) for c, _ in handles]
    labels += [t for _, t in handles]
    if lines:
        ax.legend(lines, labels, fontsize=8, loc=loc, framealpha=0.85)


def _draw_rod(ax, phi, R=None, color="C0", frame_every=1, alpha=1.0, lw=1.8, label=None):
    ax.plot(phi[:, 0], phi[:, 1], phi[:, 2], "-", color=color, alpha=alpha, lw=lw, label=label)
    if R is not None:  # short, thin triads at a few nodes
        s = 0.05 * float(np.sum(np.linalg.norm(np.diff(phi, axis=0), axis=-1)))
        for i, c in enumerate(("r", "g", "b")):
            d = R[::frame_every, :, i] * s
            p = phi[::frame_every]
            ax.quiver(p[:, 0], p[:, 1], p[:, 2], d[:, 0], d[:, 1], d[:, 2], color=c, alpha=0.7 * alpha,
                      linewidth=0.8, arrow_length_ratio=0.0)


def scene_directions(scene, ts, phi):
    """Field at the rod's centroid at each save time (S, 3) in T (None without a field) and the
    gravity vector (3,) in m/s² (None without gravity): the arrows of the pictures."""
    field = None
    if scene.field is not None:
        import jax
        import jax.numpy as jnp

        x = jnp.asarray(np.mean(phi, axis=1), scene.rod.dtype)
        field = np.asarray(jax.vmap(scene.field)(x, jnp.asarray(ts, scene.rod.dtype)))
    gravity = None if scene.gravity is None else np.asarray(scene.gravity, float)
    return field, gravity


def _field_at(field, i):
    if field is None:
        return None
    field = np.asarray(field, float)
    return field if field.ndim == 1 else field[i]


def plot_snapshots(ts, phi, R=None, n=12, frames=False, field=None, gravity=None, title=None, reference=None):
    """``n`` centreline shapes in 3D coloured by time (colour bar in s), with arrows for the
    field direction ``field`` ((3,) or per save (S, 3), T; drawn at the last shape's time) and
    gravity ``gravity`` ((3,), m/s²). ``frames=True`` adds short material-frame triads (d1 red,
    d2 green, d3 blue) to the first and last shapes only, so they do not hide the lines.
    ``reference`` (N+1, 3): a shape drawn dashed for comparison (e.g. the rest shape)."""
    plt = _plt()
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    ts = np.asarray(ts, float)
    fig = plt.figure(figsize=(7.5, 6))
    ax = fig.add_subplot(projection="3d")
    idx = np.unique(np.linspace(0, len(ts) - 1, n).round().astype(int))
    cmap = plt.get_cmap("viridis")
    norm = Normalize(ts[0], ts[-1] if ts[-1] > ts[0] else ts[0] + 1.0)
    every = max(1, phi.shape[1] // 8)
    for i in idx:
        triads = R is not None and frames and i in (idx[0], idx[-1])
        _draw_rod(ax, phi[i], R[i] if triads else None, color=cmap(norm(ts[i])) if len(ts) > 1 else "C0",
                  frame_every=every, lw=1.8 if len(ts) > 1 else 2.4)
    pts = phi[idx].reshape(-1, 3)
    if reference is not None:
        reference = np.asarray(reference, float)
        ax.plot(*reference.T, "--", color="0.55", lw=1.2, label="rest shape")
        pts = np.concatenate([pts, reference])
    _equal_3d(ax, pts)
    handles, _ = _compass(fig, ax, _field_at(field, idx[-1]), gravity, rect=(0.74, 0.02, 0.24, 0.26))
    _arrow_legend(ax, handles)
    if len(ts) > 1:
        fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.55, pad=0.1, anchor=(0.0, 0.85),
                     label="t (s)")
        ax.set_title(title or f"centreline at {len(idx)} times, t = {ts[0]:.3g} … {ts[-1]:.3g} s")
    else:
        ax.set_title(title or f"centreline at t = {ts[0]:.4g} s")
    return fig


def plot_tip(ts, phi):
    """Tip (x = ℓ) coordinates over time and its path in the plane of its largest motion."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    tip = phi[:, -1]
    for k, c in enumerate("xyz"):
        a.plot(ts, tip[:, k], label=c)
    a.set_xlabel("t (s)"), a.set_ylabel("tip position (m)"), a.legend()
    a.set_title("tip coordinates")
    i, j = np.sort(np.argsort(np.ptp(tip, axis=0))[-2:])
    sc = b.scatter(tip[:, i], tip[:, j], c=ts, s=6, cmap="viridis", zorder=2)
    b.plot(tip[:, i], tip[:, j], "-", color="0.7", lw=0.8, zorder=1)
    b.set_xlabel(f"{'xyz'[i]} (m)"), b.set_ylabel(f"{'xyz'[j]} (m)"), b.set_aspect("equal", "datalim")
    fig.colorbar(sc, ax=b, label="t (s)")
    b.set_title("tip path")
    fig.tight_layout()
    return fig


def plot_energies(ts, energy: dict, conservative=True):
    """Energy parts and the total H = K + E + U over time (left), and ``|H − H₀|`` on a log axis
    (right), absolute in J and relative to the largest energy part on the second axis, so errors
    of different orders of magnitude are all visible. ``conservative=False`` (damping, drag,
    driven loads) labels it an energy change, not an error."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for k in ("kinetic", "elastic", "gravity", "magnetic", "total"):
        if k in energy:
            a.plot(ts, energy[k], label=k, lw=2 if k == "total" else 1)
    a.set_xlabel("t (s)"), a.set_ylabel("energy (J)"), a.legend(fontsize=8)
    a.set_title("energies")
    H = np.asarray(energy["total"], float)
    parts = [np.asarray(energy[k], float) for k in energy if k != "total"]
    scale = max(float(np.max(np.abs(parts))) if parts else 0.0, float(np.max(np.abs(H))), 1e-300)
    dH = np.abs(H - H[0])
    t = np.asarray(ts, float)
    # exact zeros (bitwise-equal energies) have no place on a log axis: they are gaps, marked below
    y = np.where(dH[1:] > 0, dH[1:], np.nan)
    b.semilogy(t[1:], y, ".-", color="C3", ms=3)
    zero = dH[1:] == 0
    if np.any(zero) and np.any(~zero):
        lo = float(np.nanmin(y)) / 3
        b.plot(t[1:][zero], np.full(int(zero.sum()), lo), "v", color="C3", ms=4, label="|H − H₀| = 0 exactly")
        b.legend(fontsize=7, loc="best")
        b.set_ylim(bottom=lo / 2)
    b.set_xlabel("t (s)"), b.set_ylabel("|H − H₀| (J)")
    b.set_title("energy error" if conservative else "energy change (dissipated or supplied, plus error)")
    sec = b.secondary_yaxis("right", functions=(lambda y: y / scale, lambda y: y * scale))
    sec.set_ylabel("|H − H₀| / max|part|")
    b.grid(True, which="major", alpha=0.3)
    fig.tight_layout()
    return fig


def plot_strains(rod, phi, R, t=None):
    """Strains (ε − ε₀, κ − κ₀) and internal force/moment (material frame) along the rod."""
    import jax.numpy as jnp

    from ..model.energy import internal_forces
    from ..model.rod import element_strains

    plt = _plt()
    phi, R = jnp.asarray(phi, rod.dtype), jnp.asarray(R, rod.dtype)
    eps, kap = element_strains(phi, R, rod.h)
    n, m = internal_forces(rod, phi, R)
    s = np.asarray(rod.arc_length())
    sm = 0.5 * (s[1:] + s[:-1])
    fig, ax = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for k in range(3):
        ax[0, 0].plot(sm, np.asarray(eps - rod.eps0)[:, k], ".-", label=f"ε{k + 1} ({'axial' if k == 0 else 'shear'})")
        ax[0, 1].plot(sm, np.asarray(kap - rod.kappa0)[:, k], ".-", label=f"κ{k + 1} ({'twist' if k == 0 else 'bending'})")
        ax[1, 0].plot(sm, np.asarray(n)[:, k], ".-", label=f"n{k + 1}")
        ax[1, 1].plot(sm, np.asarray(m)[:, k], ".-", label=f"m{k + 1}")
    for a, y in zip(ax.flat, ("strain ε − ε₀ (1)", "curvature κ − κ₀ (1/m)", "internal force (N)", "internal moment (N·m)")):
        a.set_ylabel(y), a.legend(fontsize=7), a.grid(True, alpha=0.3)
    ax[1, 0].set_xlabel("s (m), material frame components"), ax[1, 1].set_xlabel("s (m), material frame components")
    if t is not None:
        fig.suptitle(f"along the rod at t = {t:.4g} s")
    fig.tight_layout()
    return fig


def _animation(ts, phi, R=None, frames=40, field=None, gravity=None, triads=False):
    """The animation's figure, its main axes, the save indices shown and ``draw(k)`` that draws
    frame ``k`` (fixed equal-scale axes in m, the rod, the initial shape dashed, the tip's path so
    far, the field/gravity compass and the time)."""
    plt = _plt()
    idx = np.unique(np.linspace(0, len(ts) - 1, min(frames, len(ts))).round().astype(int))
    fig = plt.figure(figsize=(6.5, 5))
    ax = fig.add_axes((0.0, 0.05, 0.78, 0.9), projection="3d")
    length = float(np.sum(np.linalg.norm(np.diff(phi[0], axis=0), axis=-1)))
    pts = phi[idx].reshape(-1, 3)
    every = max(1, phi.shape[1] // 8)
    inset = [None]

    def draw(k):
        ax.cla()
        if inset[0] is not None:
            inset[0].remove()
        i = idx[k]
        _draw_rod(ax, phi[i], None if (R is None or not triads) else R[i], frame_every=every, lw=2.2)
        ax.plot(phi[idx[: k + 1], -1, 0], phi[idx[: k + 1], -1, 1], phi[idx[: k + 1], -1, 2], ":", color="gray",
                label="tip path")
        ax.plot(*phi[0].T, "--", color="0.6", lw=1, zorder=0, label=f"shape at t = {ts[0]:.3g} s")
        _equal_3d(ax, pts)
        handles, inset[0] = _compass(fig, ax, _field_at(field, i), gravity, rect=(0.74, 0.05, 0.26, 0.32))
        _arrow_legend(ax, handles)
        ax.set_title(f"t = {ts[i]:.4g} s    (rod length {1e3 * length:.3g} mm)", fontsize=10)
        return ()

    return fig, ax, idx, draw


def animate(ts, phi, R, path, frames=40, fps=15, dpi=80, field=None, gravity=None, triads=False):
    """Animation of the rod to ``path``: ``.gif`` (Pillow) or ``.mp4`` (needs ffmpeg; falls back
    to GIF), with fixed, equal-scale axes in m, the tip's path so far, the initial shape dashed,
    and arrows for the field (``field`` (3,) or per save (S, 3)) and gravity in a compass inset.
    ``triads=True`` adds material frames. Returns the path written."""
    plt = _plt()
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    path = Path(path)
    if path.suffix == ".mp4" and shutil.which("ffmpeg") is None:
        path = path.with_suffix(".gif")
    fig, _, idx, draw = _animation(ts, phi, R, frames, field, gravity, triads)
    anim = FuncAnimation(fig, draw, frames=len(idx))
    writer = FFMpegWriter(fps=fps) if path.suffix == ".mp4" else PillowWriter(fps=fps)
    anim.save(path, writer=writer, dpi=dpi)
    plt.close(fig)
    return path


def plot_results(results, folder, gif=True, vtk=False, frames=40, mp4=None) -> list[Path]:
    """Every picture of a results file (or :class:`~jaxbeam.io.results.Results`) into ``folder``:
    snapshots.png, strains.png (final state) and, for a run with more than one save, tip.png,
    energies.png, rod.gif (and rod.mp4 when ffmpeg is present and ``mp4`` is not False); with
    ``vtk`` a vtk/rod.pvd series. Returns the files written."""
    from .results import Results, load_results

    plt = _plt()
    r = results if isinstance(results, Results) else load_results(results)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ts, phi, R = r.ts, r["phi"], r["R"]
    out = []
    scene, field, gravity = None, None, None
    try:
        import jax
        import jax.numpy as jnp

        # a float64 file is drawn in float32 where JAX runs without x64 (the pictures need no more)
        scene = r.spec().build_scene(None if jax.config.values["jax_enable_x64"] else jnp.float32)
        field, gravity = scene_directions(scene, ts, phi)
    except Exception as e:  # noqa: BLE001 - pictures of the trajectory need no scene
        print(f"jaxbeam plot: field/gravity arrows and strains skipped ({e})")

    def save(fig, name):
        p = folder / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        out.append(p)

    static = len(ts) == 1
    kind = "static equilibrium" if r.attrs.get("kind") == "static" else None
    if kind and r.attrs.get("stability") is not None and r.attrs["stability"] == r.attrs["stability"]:
        kind += f" (stability {r.attrs['stability']:.3g}: {'stable' if r.attrs['stability'] > 0 else 'unstable'})"
    save(plot_snapshots(ts, phi, R, frames=static, field=field, gravity=gravity, title=kind,
                        reference=None if (scene is None or not static) else np.asarray(scene.rod.rest_phi)),
         "snapshots.png")
    if not static:
        save(plot_tip(ts, phi), "tip.png")
        steady = field is None or float(np.max(np.ptp(field, axis=0))) == 0.0
        conservative = scene is not None and scene.damping is None and scene.drag is None and not scene.loads and steady
        save(plot_energies(ts, {k.split("/")[1]: r[k] for k in r.data if k.startswith("energy/")}, conservative),
             "energies.png")
    if scene is not None:
        save(plot_strains(scene.rod, phi[-1], R[-1], float(ts[-1])), "strains.png")
    if gif and not static:
        out.append(animate(ts, phi, R, folder / "rod.gif", frames=frames, field=field, gravity=gravity))
        if (mp4 is None or mp4) and shutil.which("ffmpeg"):
            out.append(animate(ts, phi, R, folder / "rod.mp4", frames=frames, field=field, gravity=gravity))
    if vtk:
        from .vtk import results_to_vtk

        out.append(results_to_vtk(r, folder / "vtk"))
    return out
