"""Run figures: the panels draw the recorded signals, titles carry the run's parameters,
a batch is overlaid with one labelled colour per member, PNGs are written."""
from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from neuroadapt.config import read, resolve
from neuroadapt.runner import execute
from neuroadapt.sim import Trajectory
from neuroadapt.viz import member_labels, plot_control_comparison, plot_run, run_title, save

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


@pytest.fixture(scope="module")
def single():
    cfg = read(CONFIGS / "wingrock_sigma.yaml")
    cfg["sim"]["T"] = 0.2
    return execute(cfg, progress=False)


@pytest.fixture(scope="module")
def sweep():
    cfg = read(CONFIGS / "wingrock_sigma.yaml")
    cfg["sim"]["T"] = 0.2
    cfg["law"]["Gamma"] = [5.0, 20.0, 80.0]
    return execute(cfg, progress=False)


def _ydata(ax):
    return [np.asarray(line.get_ydata()) for line in ax.lines]


def test_run_figure_panels_draw_the_recorded_signals(single):
    cfg, res, m = single
    tr = res.trajectory
    fig = plot_run(tr, title=run_title(cfg), labels=member_labels(cfg), metrics=m)
    axes = fig.axes
    assert len(axes) == 2 + 3  # x1, x2, error, control, weight norm
    x1 = _ydata(axes[0])
    assert np.array_equal(x1[0], tr["plant.x"][:, 0, 0]) and np.array_equal(x1[1], tr["ref.x_m"][:, 0, 0])
    assert np.array_equal(x1[2], tr["r"][:, 0, 0])
    err = _ydata(axes[2])
    assert np.array_equal(err[0], tr["e"][:, 0, 0]) and np.array_equal(err[1], tr["e"][:, 0, 1])
    u = _ydata(axes[3])
    assert np.array_equal(u[0], tr["u"][:, 0, 0]) and np.array_equal(u[1], tr["u_ad"][:, 0, 0])
    assert np.allclose(_ydata(axes[4])[0], tr["ctrl.Theta.norm"][:, 0])
    assert axes[-1].get_xlabel() == "time t (s)"


def test_title_names_plant_controller_network_law_and_run_settings():
    for name, must in (("wingrock_sigma", ("sigma(σ=0.01)",)), ("wingrock_emod", ("emod(μ=1)",)),
                       ("wingrock_ocm", ("ocm(ν=0.05", )), ("wingrock_mrac", ("Γ=10: gradient\n",))):
        cfg = resolve(CONFIGS / f"{name}.yaml")
        title = run_title(cfg) + "\n"
        for s in ("wing_rock", "mrac", "rbf(", "n=7", "width=0.8", "bias", "Γ=10", "ω_n=1", "ζ=0.707",
                  "sum_of_sines", "rk4 dt=0.001 s", "T=20 s", name) + must:
            assert s in title, (name, s, title)


def test_batch_overlays_members_with_labels_and_bands_a_large_batch(sweep):
    cfg, res, m = sweep
    labels = member_labels(cfg)
    assert labels == ["Γ=5", "Γ=20", "Γ=80"]
    fig = plot_run(res.trajectory, title=run_title(cfg), labels=labels, metrics=m)
    from matplotlib.legend import Legend

    member_legend = [t.get_text() for child in fig.axes[0].get_children() if isinstance(child, Legend)
                     for t in child.get_texts()]
    for b, lb in enumerate(labels):
        assert any(t.startswith(lb + ",") and f"{m['rms_error'][b]:.4g}"[:5] in t for t in member_legend), lb
    w = _ydata(fig.axes[4])
    assert len(w) == 3 and all(np.allclose(w[b], res.trajectory["ctrl.Theta.norm"][:, b]) for b in range(3))
    banded = plot_run(res.trajectory, title="t", labels=labels, metrics=m, max_members=2)
    e_norm = np.linalg.norm(res.trajectory["e"], axis=2)
    assert len(banded.axes) == 2 and "3 members" in banded._suptitle.get_text()
    assert np.allclose(_ydata(banded.axes[0])[0], np.median(e_norm, axis=1))
    assert np.allclose(_ydata(banded.axes[1])[0], np.median(res.trajectory["u"][:, :, 0], axis=1))


def test_control_comparison_rows_share_the_y_axis(sweep):
    cfg, res, m = sweep
    fig = plot_control_comparison(res.trajectory, member_labels(cfg), title="cmp", metrics=m, zoom=(0.05, 0.1))
    axes = np.array(fig.axes).reshape(3, 2)
    lims = {ax.get_ylim() for ax in axes.ravel()}
    assert len(lims) == 1
    u = res.trajectory["u"]
    lo, hi = lims.pop()
    assert lo <= u.min() and hi >= u.max()
    for b in range(3):
        assert np.array_equal(_ydata(axes[b, 0])[0], u[:, b, 0])
        t_zoom = np.asarray(axes[b, 1].lines[0].get_xdata())
        assert t_zoom.min() >= 0.05 - 1e-12 and t_zoom.max() <= 0.1 + 1e-12


def test_save_writes_a_png_of_the_figure_size(single, tmp_path):
    cfg, res, m = single
    fig = plot_run(res.trajectory, title=run_title(cfg), metrics=m)
    path = save(fig, tmp_path / "run.png", dpi=50)
    img = mpimg.imread(path)
    w, h = fig.get_size_inches() * 50
    assert img.shape[0] == pytest.approx(h, abs=2) and img.shape[1] == pytest.approx(w, abs=2)
    assert img[..., :3].std() > 0.05  # not a blank canvas


def test_figure_from_a_saved_trajectory(single, tmp_path):
    cfg, res, m = single
    res.trajectory.save(str(tmp_path / "t.npz"))
    tr = Trajectory.load(str(tmp_path / "t.npz"))
    fig = plot_run(tr, title=run_title(cfg))
    assert np.array_equal(_ydata(fig.axes[3])[0], res.trajectory["u"][:, 0, 0])
