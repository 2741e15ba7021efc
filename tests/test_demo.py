"""The demo figure and what `pathgraph demo` prints: every legend entry drawn, the joint legend off the
curves, and a sentence a newcomer can read."""

import re

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")

from pathgraph import Robot, SplinePath, reach_avoid_set  # noqa: E402
from pathgraph.faces.cli import main  # noqa: E402
from pathgraph.faces.demo import DEMO_WAYPOINTS  # noqa: E402


@pytest.fixture(scope="module")
def demo_set():
    robot = Robot.from_example("panda")
    ras = reach_avoid_set(robot, SplinePath(DEMO_WAYPOINTS), target=(0.0, 0.0), n_grid=200)
    return robot, ras


def _line(ax, label):
    lines = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert lines, f"no line labelled {label!r}"
    return lines[0]


def test_phase_plane_draws_every_legend_entry(demo_set):
    import matplotlib.pyplot as plt
    from pathgraph.faces.plotting import plot_phase_plane

    _, ras = demo_set
    fig, ax = plt.subplots()
    plot_phase_plane(ras, [ras.time_optimal(0.0)], ax=ax)
    top = ax.get_ylim()[1]
    bound = _line(ax, "admissible bound (eq. 4)")
    y = np.asarray(bound.get_ydata(), dtype=float)
    assert np.nanmax(y) <= top  # the bound's top is in view (no spike in this set)
    assert bound.get_zorder() > 2  # drawn over the band's edge, where the two coincide
    target = _line(ax, "target X_T")
    assert np.ptp(target.get_ydata()) == 0.0  # at rest: a segment of length zero ...
    assert target.get_marker() not in (None, "", "None") and not target.get_clip_on()  # ... so a marker
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "admissible bound (eq. 4)" in labels and "target X_T" in labels
    plt.close(fig)


def test_joint_legend_is_beside_the_curves(demo_set):
    import matplotlib.pyplot as plt
    from pathgraph.faces.plotting import plot_limits

    robot, ras = demo_set
    traj = ras.time_optimal(0.0).trajectory(dt=0.01)
    fig, axes = plt.subplots(2, 1, sharex=True)
    plot_limits(traj, robot, axes=list(axes))
    fig.canvas.draw()
    legend = axes[0].get_legend().get_window_extent()
    assert legend.x0 >= axes[0].get_window_extent().x1 - 1e-6  # outside the q̇ axes, to their right
    plt.close(fig)


def test_demo_prints_plain_sentences(tmp_path, capsys):
    out = tmp_path / "demo.png"
    assert main(["demo", "--out", str(out), "--n-grid", "200"]) == 0
    text = capsys.readouterr().out
    assert out.stat().st_size > 0
    assert "largest limit ratio" not in text
    assert re.search(
        r"^time-optimal duration \d+\.\d{4} s; λ = 0\.5: \d+\.\d{4} s; "
        r"W\(R, 0\.5\) = \[\d+\.\d{4}, \d+\.\d{4}\] 1/s$",
        text,
        re.M,
    ), text
    assert re.search(
        r"^between grid points \(sampled 10 times finer\) the time-optimal motion reaches "
        r"\d+\.\d{4} × its limits at most: (\d+\.\d % over, since the sets check the limits at "
        r"the grid points only \(overshoot\.safe_margin removes it\)|within them)$",
        text,
        re.M,
    ), text
