"""Pictures of rod motions (matplotlib): 3D snapshots with material frames, tip trajectories,
energies over time, strains and internal forces along the rod, and GIF/MP4 animations.

Functions take NumPy arrays (``phi`` (S, N+1, 3), ``R`` (S, N+1, 3, 3), ``ts`` (S,)) and return
the matplotlib ``Figure``; :func:`plot_results` makes every picture of a results file."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

__all__ = ["plot_snapshots", "plot_tip", "plot_energies", "plot_strains", "animate", "plot_results"]


def _plt():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg") and not _interactive():
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _interactive():
    import os

    return bool(os.environ.get("DISPLAY")) and os.environ.get("MPLBACKEND", "").lower() != "agg"


def _equal_3d(ax, pts):
    lo, hi = pts.min(0), pts.max(0)
    c, r = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-9)
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)


def _draw_rod(ax, phi, R=None, color="C0", frame_scale=None, frame_every=1, alpha=1.0, label=None):
    ax.plot(phi[:, 0], phi[:, 1], phi[:, 2], "-", color=color, alpha=alpha, label=label)
    if R is not None:
        s = frame_scale or 0.08 * float(np.sum(np.linalg.norm(np.diff(phi, axis=0), axis=-1)))
        for i, c in enumerate(("r", "g", "b")):
            d = R[::frame_every, :, i] * s
            p = phi[::frame_every]
            ax.quiver(p[:, 0], p[:, 1], p[:, 2], d[:, 0], d[:, 1], d[:, 2], color=c, alpha=0.6 * alpha, linewidth=0.6)


def plot_snapshots(ts, phi, R=None, n=6, frames=True):
    """``n`` snapshots of the centreline in 3D with material frames (d1 red, d2 green, d3 blue)."""
    plt = _plt()
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    idx = np.unique(np.linspace(0, len(ts) - 1, n).round().astype(int))
    every = max(1, phi.shape[1] // 10)
    for j, i in enumerate(idx):
        _draw_rod(ax, phi[i], R[i] if (R is not None and frames) else None, color=plt.cm.viridis(j / max(1, len(idx) - 1)),
                  frame_every=every, label=f"t = {ts[i]:.4g} s")
    _equal_3d(ax, phi[idx].reshape(-1, 3))
    ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)"), ax.set_zlabel("z (m)")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("rod snapshots with material frames")
    return fig


def plot_tip(ts, phi):
    """Tip (x = ℓ) coordinates over time and its path in the x–z plane."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    tip = phi[:, -1]
    for k, c in enumerate("xyz"):
        a.plot(ts, tip[:, k], label=c)
    a.set_xlabel("t (s)"), a.set_ylabel("tip position (m)"), a.legend()
    b.plot(tip[:, 0], tip[:, 2], ".-", ms=2)
    b.set_xlabel("x (m)"), b.set_ylabel("z (m)"), b.set_aspect("equal", "datalim")
    b.set_title("tip trajectory")
    fig.tight_layout()
    return fig


def plot_energies(ts, energy: dict):
    """Energy parts and the total H = K + E + U over time, and the drift of H."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for k in ("kinetic", "elastic", "gravity", "magnetic", "total"):
        if k in energy:
            a.plot(ts, energy[k], label=k, lw=2 if k == "total" else 1)
    a.set_xlabel("t (s)"), a.set_ylabel("energy (J)"), a.legend(fontsize=8)
    H = np.asarray(energy["total"])
    scale = max(float(np.max(np.abs([energy[k] for k in energy if k != "total"]))), 1e-300)
    b.plot(ts, (H - H[0]) / scale)
    b.set_xlabel("t (s)"), b.set_ylabel("(H − H₀) / max|part|"), b.set_title("energy drift")
    fig.tight_layout()
    return fig


def plot_strains(rod, phi, R, t=None):
    """Strains (ε − ε₀, κ − κ₀) and internal force/moment (material frame) along the rod."""
    import jax.numpy as jnp

    from .energy import internal_forces
    from .rod import element_strains

    plt = _plt()
    phi, R = jnp.asarray(phi, rod.dtype), jnp.asarray(R, rod.dtype)
    eps, kap = element_strains(phi, R, rod.h)
    n, m = internal_forces(rod, phi, R)
    s = np.asarray(rod.arc_length())
    sm = 0.5 * (s[1:] + s[:-1])
    fig, ax = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    lab = ("1 (axial/twist)", "2", "3")
    for k in range(3):
        ax[0, 0].plot(sm, np.asarray(eps - rod.eps0)[:, k], label=f"ε{lab[k]}")
        ax[0, 1].plot(sm, np.asarray(kap - rod.kappa0)[:, k], label=f"κ{lab[k]}")
        ax[1, 0].plot(sm, np.asarray(n)[:, k], label=f"n{k + 1}")
        ax[1, 1].plot(sm, np.asarray(m)[:, k], label=f"m{k + 1}")
    for a, y in zip(ax.flat, ("strain ε − ε₀ (1)", "curvature κ − κ₀ (1/m)", "internal force (N)", "internal moment (N·m)")):
        a.set_ylabel(y), a.legend(fontsize=7)
    ax[1, 0].set_xlabel("s (m)"), ax[1, 1].set_xlabel("s (m)")
    if t is not None:
        fig.suptitle(f"t = {t:.4g} s")
    fig.tight_layout()
    return fig


def animate(ts, phi, R, path, frames=40, fps=15, dpi=80):
    """Animation of the rod (with frames) to ``path``: ``.gif`` (Pillow) or ``.mp4`` (needs
    ffmpeg; falls back to GIF). Returns the path written."""
    plt = _plt()
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    path = Path(path)
    if path.suffix == ".mp4" and shutil.which("ffmpeg") is None:
        path = path.with_suffix(".gif")
    idx = np.unique(np.linspace(0, len(ts) - 1, min(frames, len(ts))).round().astype(int))
    fig = plt.figure(figsize=(5, 4.5))
    ax = fig.add_subplot(projection="3d")
    pts = phi[idx].reshape(-1, 3)
    every = max(1, phi.shape[1] // 10)

    def draw(k):
        ax.cla()
        i = idx[k]
        _draw_rod(ax, phi[i], None if R is None else R[i], frame_every=every)
        ax.plot(phi[idx[: k + 1], -1, 0], phi[idx[: k + 1], -1, 1], phi[idx[: k + 1], -1, 2], ":", color="gray")
        _equal_3d(ax, pts)
        ax.set_title(f"t = {ts[i]:.4g} s")
        return ()

    anim = FuncAnimation(fig, draw, frames=len(idx))
    writer = FFMpegWriter(fps=fps) if path.suffix == ".mp4" else PillowWriter(fps=fps)
    anim.save(path, writer=writer, dpi=dpi)
    plt.close(fig)
    return path


def plot_results(results, folder, gif=True, vtk=False, frames=40, mp4=None) -> list[Path]:
    """Every picture of a results file into ``folder``: snapshots.png, tip.png, energies.png,
    strains.png (final state), rod.gif (and rod.mp4 when ffmpeg is present and ``mp4`` is not
    False), and with ``vtk`` a vtk/rod.pvd series. Returns the files written."""
    from .results import Results, load_results

    plt = _plt()
    r = results if isinstance(results, Results) else load_results(results)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ts, phi, R = r.ts, r["phi"], r["R"]
    out = []

    def save(fig, name):
        p = folder / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        out.append(p)

    save(plot_snapshots(ts, phi, R), "snapshots.png")
    save(plot_tip(ts, phi), "tip.png")
    save(plot_energies(ts, {k.split("/")[1]: r[k] for k in r.data if k.startswith("energy/")}), "energies.png")
    try:
        scene, _, _ = r.spec().build()
        save(plot_strains(scene.rod, phi[-1], R[-1], float(ts[-1])), "strains.png")
    except Exception as e:  # the scene may need an integrator this installation lacks
        print(f"jaxbeam plot: strains skipped ({e})")
    if gif:
        out.append(animate(ts, phi, R, folder / "rod.gif", frames=frames))
        if (mp4 is None or mp4) and shutil.which("ffmpeg"):
            out.append(animate(ts, phi, R, folder / "rod.mp4", frames=frames))
    if vtk:
        from .vtk import results_to_vtk

        out.append(results_to_vtk(r, folder / "vtk"))
    return out
