"""Plot helpers: peak refinement against an analytic curve, the difference panel, the
titles stored in the PNG, and the paper figures' layout."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib.image
import numpy as np
import pytest

from pyfmu_wrapper import plots
from pyfmu_wrapper.apps import paper_plots


def lorentz(s: np.ndarray, s0: float = 201.37, w: float = 0.8) -> np.ndarray:
    """A sharp resonance peak of height 1 at s0 (off every integer grid point)."""
    return 1.0 / (1.0 + ((s - s0) / w) ** 2)


def test_peak_speeds_draw_the_analytic_peak():
    s = np.arange(180.0, 221.0, 1.0)
    a = lorentz(s)
    fine = plots.peak_speeds(s, a, points=41)
    assert fine.size == 38 and not np.isin(fine, s).any()
    assert fine.min() > 200.0 and fine.max() < 202.0      # between the grid neighbours
    ms, ma = plots.merge_curve(s, a, fine, lorentz(fine))
    assert np.all(np.diff(ms) > 0)
    assert 1.0 - a.max() > 0.05                           # the grid cuts the peak flat
    assert 1.0 - ma.max() < 1e-3                          # the refined curve reaches it
    assert ms[np.argmax(ma)] == pytest.approx(201.37, abs=0.05)


def test_peak_speeds_pick_the_highest_interior_maxima_only():
    s = np.arange(0.0, 50.0, 1.0)
    a = lorentz(s, 10.3, 1.0) + 0.5 * lorentz(s, 30.6, 1.0) + 0.2 * lorentz(s, 40.4, 1.0)
    one = plots.peak_speeds(s, a, points=11, max_peaks=1)
    assert one.min() > 9.0 and one.max() < 11.0
    two = plots.peak_speeds(s, a, points=11, max_peaks=2)
    assert two.size == 16 and (two > 29.0).sum() == 8
    assert plots.peak_speeds(s, s ** 2).size == 0          # monotone: no interior peak
    with pytest.raises(ValueError, match="amplitude_m"):
        plots.peak_speeds(s, a[:-1])


def test_comparison_has_a_difference_panel_and_stores_its_titles(tmp_path):
    t = np.linspace(0.0, 1.0, 200)
    ref = np.sin(2 * np.pi * 3 * t)
    x = ref + 1e-6 * np.cos(2 * np.pi * 3 * t)
    png = tmp_path / "c.png"
    plots.comparison(png, t, x, ref, ("co-sim", "CoupledRig"), "x [m]", "my title")
    title = plots.png_title(png)
    assert "my title" in title and "co-sim - CoupledRig" in title and "1e-06" in title
    assert matplotlib.image.imread(png).shape[0] > 300
    with pytest.raises(ValueError, match="shapes"):
        plots.comparison(png, t, x[:-1], ref, ("a", "b"), "x", "t")


def test_png_title_refuses_other_formats(tmp_path):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.set_title("t")
    fig.savefig(tmp_path / "f.jpg")
    plt.close(fig)
    with pytest.raises(ValueError, match="not a PNG"):
        plots.png_title(tmp_path / "f.jpg")


def fake_sweep(inertances: list[float], speeds: np.ndarray) -> SimpleNamespace:
    amp = np.array([0.01 + 0.1 * lorentz(speeds, 250.0 - 5.0 * I, 1.5) for I in inertances])
    return SimpleNamespace(inertances_kg=inertances, amplitude_m=amp, speeds_rpm=speeds)


def test_paper_figures_name_the_convention_and_do_not_collide(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    s = np.arange(150.0, 250.5, 0.5)
    six = fake_sweep([2.4, 4.2, 5.2, 7.2, 9.3, 12.0], s)
    figs: list = []
    real_save, real_close = plots.save, plt.close

    def keep(fig, path, dpi=None):
        figs.append(fig)
        return real_save(fig, path, dpi)

    monkeypatch.setattr(plots, "save", keep)
    monkeypatch.setattr(plt, "close", lambda fig=None: None)
    label = "A/2, paper scale (0.014775 m)"
    paper_plots.fig5(tmp_path / "f5.png", six, label)
    f5 = figs[-1]
    axes = np.array(f5.axes).reshape(2, 3)
    assert all(ax.get_shared_y_axes().joined(axes[0, 0], ax) for ax in axes.flat)
    assert [bool(ax.get_xlabel()) for ax in axes.flat] == [False] * 3 + [True] * 3
    assert [bool(ax.get_ylabel()) for ax in axes.flat] == [True, False, False] * 2
    assert label in plots.png_title(tmp_path / "f5.png")

    no_tmd = 0.5 * lorentz(s, 225.5, 1.0) + 0.004
    env = np.full(s.size, 0.004)
    numbers = {"no_tmd_m": {"220": 0.044, "resonance": 0.256, "230": 0.051},
               "envelope_m": {"220": 0.0038, "resonance": 0.0035, "230": 0.0033},
               "reduction": {"220": 11.6, "resonance": 73.1, "230": 15.5}}
    paper_plots.fig6(tmp_path / "f6.png", six, s, no_tmd, s, env, numbers, 225.5, label)
    f6 = figs[-1]
    f6.canvas.draw()
    texts = [t for t in f6.axes[1].texts if t.get_text().startswith("x")]
    assert len(texts) == 3
    boxes = [t.get_window_extent() for t in texts]
    assert not any(boxes[i].overlaps(boxes[j]) for i in range(3) for j in range(i + 1, 3))
    assert label in plots.png_title(tmp_path / "f6.png")

    wide = {14.5: (s, six.amplitude_m[0]), 17.0: (s, six.amplitude_m[1]),
            19.5: (s, six.amplitude_m[2])}
    paper_plots.fig7(tmp_path / "f7.png", six, wide, s, no_tmd, s, env, 0.9 * env, numbers,
                     225.5, label)
    f7 = figs[-1]
    f7.canvas.draw()
    handles, names = f7.axes[0].get_legend_handles_labels()
    styles = {n: h.get_linestyle() for h, n in zip(handles, names, strict=True)
              if n.startswith("I = 1")}
    assert set(styles) == {"I = 14.5 kg", "I = 17 kg", "I = 19.5 kg"}
    assert len(set(styles.values())) == 3
    texts = [t for t in f7.axes[1].texts if t.get_text().startswith("x")]
    assert len(texts) == 3
    assert label in plots.png_title(tmp_path / "f7.png")
    for f in figs:
        real_close(f)
