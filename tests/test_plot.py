"""Pictures: what a reader needs is in the figure (checked on matplotlib's objects, not pixels):
a time colour bar, field and gravity arrows, the energy error on a log axis, lines not hidden by
frame arrows, animation frames with labelled equal-scale axes."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib.collections import LineCollection

from jaxbeam.io import plot

N, S = 6, 9


@pytest.fixture(scope="module")
def motion():
    """A rod of length 0.05 m rotating rigidly about the y axis from +x towards +z (frames R
    rotate with it)."""
    ts = np.linspace(0.0, 0.08, S)
    ang = np.linspace(0.0, 1.2, S)
    s = np.linspace(0.0, 0.05, N + 1)
    phi = np.zeros((S, N + 1, 3))
    phi[..., 0] = np.cos(ang)[:, None] * s
    phi[..., 2] = np.sin(ang)[:, None] * s
    R = np.zeros((S, N + 1, 3, 3))
    for k, a in enumerate(ang):
        c, sn = np.cos(a), np.sin(a)
        R[k, :] = np.array([[c, 0.0, -sn], [0.0, 1.0, 0.0], [sn, 0.0, c]])
    return ts, phi, R


def _colourbar(fig):
    bars = [a for a in fig.axes if a.get_label() == "<colorbar>"]
    assert len(bars) == 1
    return bars[0]


def _arrow_colours(ax):
    return [tuple(np.round(c.get_color()[0][:3], 3)) for c in ax.collections if isinstance(c, LineCollection)]


def test_snapshots_colour_bar_for_time_and_direction_arrows(motion):
    ts, phi, R = motion
    fig = plot.plot_snapshots(ts, phi, R, field=np.array([0.0, 0.0, 0.02]), gravity=np.array([0.0, 0.0, -9.81]))
    bar = _colourbar(fig)
    assert bar.get_ylabel() == "t (s)"
    assert np.allclose(bar.get_ylim(), (ts[0], ts[-1]))
    main = fig.axes[0]
    # one line per shown time, coloured by time: the first and last differ
    lines = [l for l in main.get_lines() if l.get_linestyle() == "-"]
    assert len(lines) == S and lines[0].get_color() != lines[-1].get_color()
    # no frame arrows on the lines by default; the field and gravity arrows are in the compass inset
    assert not any(isinstance(c, LineCollection) for c in main.collections)
    compass = [a for a in fig.axes if a not in (main, bar)]
    assert len(compass) == 1
    colours = _arrow_colours(compass[0])
    red = tuple(np.round(matplotlib.colors.to_rgb("crimson"), 3))
    assert red in colours and (0.0, 0.0, 0.0) in colours
    texts = [t.get_text() for t in compass[0].texts]
    assert "B" in texts and "g" in texts
    legend = [t.get_text() for t in main.get_legend().get_texts()]
    assert any("20 mT" in t for t in legend) and any("9.81 m/s²" in t for t in legend)
    assert main.get_xlabel() == "x (m)" and main.get_zlabel() == "z (m)"
    # the arrows point along the vectors: B up (+z), g down
    for c in compass[0].collections:
        if isinstance(c, LineCollection) and tuple(np.round(c.get_color()[0][:3], 3)) in (red, (0.0, 0.0, 0.0)):
            seg = np.asarray(c._segments3d[0])  # the shaft, stored as (head, tail)
            d = seg[0] - seg[1]
            sign = 1 if tuple(np.round(c.get_color()[0][:3], 3)) == red else -1
            assert abs(d[0]) < 1e-9 and abs(d[1]) < 1e-9 and sign * d[2] > 0
    matplotlib.pyplot.close(fig)


def test_snapshot_frames_only_on_first_and_last_shape(motion):
    ts, phi, R = motion
    fig = plot.plot_snapshots(ts, phi, R, frames=True)
    quivers = [c for c in fig.axes[0].collections if isinstance(c, LineCollection)]
    assert len(quivers) == 2 * 3  # d1, d2, d3 on two shapes
    matplotlib.pyplot.close(fig)


def test_energy_error_on_log_axis_shows_both_magnitudes(motion):
    ts = motion[0]
    elastic = 1e-3 * np.sin(np.linspace(0, 3, S)) ** 2
    kinetic = 1e-3 - elastic
    err = np.array([0.0, 2e-9, 1e-4, 3e-9, 5e-5, 2e-9, 0.0, 1e-6, 4e-9])
    energy = {"kinetic": kinetic, "elastic": elastic, "total": kinetic + elastic + err}
    fig = plot.plot_energies(ts, energy)
    b = fig.axes[1]
    assert b.get_yscale() == "log" and b.get_title() == "energy error"
    lo, hi = b.get_ylim()
    assert lo < 2e-9 and hi > 1e-4  # both ends visible on one axis
    y = b.get_lines()[0].get_ydata()
    np.testing.assert_allclose(y[[0, 1, 3]], [2e-9, 1e-4, 5e-5], rtol=1e-6)
    # an exact zero is a gap in the line, marked by its own symbol below the smallest error
    assert np.isnan(y[5]) and np.all(y[np.arange(len(y)) != 5] > 0)
    marks = b.get_lines()[1]
    assert marks.get_xdata()[0] == ts[6] and 0 < marks.get_ydata()[0] < 2e-9
    # second axis: relative to the largest energy part
    assert any("max|part|" in a.get_ylabel() for a in b.child_axes)
    assert plot.plot_energies(ts, energy, conservative=False).axes[1].get_title().startswith("energy change")
    matplotlib.pyplot.close("all")


def test_tip_path_coloured_by_time(motion):
    ts, phi, _ = motion
    fig = plot.plot_tip(ts, phi)
    _colourbar(fig)
    path = fig.axes[1]
    assert path.get_xlabel() == "x (m)" and path.get_ylabel() == "z (m)"  # the plane of the motion
    matplotlib.pyplot.close(fig)


def test_animation_frames_have_axes_scale_and_field_arrow(motion, tmp_path):
    ts, phi, R = motion
    fig, ax, idx, draw = plot._animation(ts, phi, R, frames=4, field=np.array([0.02, 0.0, 0.0]))
    assert len(idx) == 4
    draw(2)
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)" and ax.get_zlabel() == "z (m)"
    spans = [np.diff(lim)[0] for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    np.testing.assert_allclose(spans, spans[0])  # equal scale on the three axes
    assert f"t = {ts[idx[2]]:.4g} s" in ax.get_title() and "50 mm" in ax.get_title()
    compass = [a for a in fig.axes if a is not ax]
    assert len(compass) == 1 and "B" in [t.get_text() for t in compass[0].texts]
    draw(3)  # redrawing replaces the compass instead of stacking them
    assert len(fig.axes) == 2
    matplotlib.pyplot.close(fig)
    out = plot.animate(ts, phi, R, tmp_path / "rod.gif", frames=3, field=np.array([0.02, 0.0, 0.0]))
    from PIL import Image

    with Image.open(out) as im:
        assert im.n_frames == 3
