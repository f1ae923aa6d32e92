"""The paper's figures (posforce.report.figures): file names, Fig. 5's styles and units."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import posforce.report.figures as figures


def _run(unknowns, a_true, n=201, seed=0):
    """A made-up run with the signals the figures read (not a simulation)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, n)
    zeta_d = np.column_stack([1.5 * np.sin(t), 1.5 * np.cos(t), np.pi / 4 * (1 - np.cos(t))])
    e = 0.1 * np.exp(-t)[:, None] * rng.standard_normal(3)
    a_hat = np.column_stack([a * (1 - 0.5 * np.exp(-3 * t)) for a in a_true]) if a_true \
        else np.zeros((n, 0))
    signals = {"zeta": zeta_d + e, "zeta_d": zeta_d, "e": e,
               "e_lambda": 0.8 + np.exp(-t)[:, None], "a_hat": a_hat}
    return SimpleNamespace(t=t, signals=signals, unknowns=list(unknowns), a_true=list(a_true))


@pytest.fixture
def saved(monkeypatch):
    """The figures saved, by file name, kept open for inspection."""
    kept = {}
    save = figures._save

    def keep(fig, plt, path):
        kept[path.name] = [(ax.get_ylabel(), [(ln.get_label(), ln.get_color(), ln.get_linestyle())
                                              for ln in ax.get_lines()])
                           for ax in fig.axes]
        save(fig, plt, path)

    monkeypatch.setattr(figures, "_save", keep)
    return kept


def test_fig5_draws_each_estimate_in_its_own_style_and_unit(tmp_path, saved):
    runs = {"nonadaptive": _run([], []), "adaptive": _run(["b", "a"], [6.667, 10.0])}
    figures.paper_figures(runs, tmp_path)
    axes = saved["fig5_parameter_estimate.png"]
    assert len(axes) == 4  # a row per parameter: first second, whole run
    (b_label, b_lines), _, (a_label, a_lines), _ = axes
    assert "kg m$^2$" in b_label and "hat{b}" in b_label
    assert "kg m]" in a_label and "^2" not in a_label and "hat{a}" in a_label
    b_estimate, b_true = b_lines
    a_estimate, a_true = a_lines
    assert b_estimate[1] != a_estimate[1]  # one colour per estimate
    assert b_true[1] == b_estimate[1] and a_true[1] == a_estimate[1]  # truth in its colour
    assert b_estimate[2] != b_true[2]  # estimate solid, truth dotted
    assert "true b = 6.667 kg m^2" in b_true[0] and "true a = 10 kg m" in a_true[0]


def test_fig5_of_a_mass_is_in_kg(tmp_path, saved):
    figures.paper_figures({"adaptive": _run(["m1"], [20.0])}, tmp_path)
    (label, _), _ = saved["fig5_parameter_estimate.png"]
    assert label.endswith("[kg]"), label


def test_figures_carry_the_suffix_and_leave_no_temporary_file(tmp_path):
    runs = {"nonadaptive": _run([], []), "adaptive": _run(["b"], [6.667])}
    paths = figures.paper_figures(runs, tmp_path, suffix="-3")
    assert paths == figures.figure_paths(tmp_path, "-3", adaptive=True)
    assert [p.name for p in paths] == [f"{s}-3.png" for s in figures.FIGURE_STEMS]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert figures.paper_figures({"nonadaptive": runs["nonadaptive"]}, tmp_path / "n") == \
        figures.figure_paths(tmp_path / "n", adaptive=False)


def test_a_failed_save_leaves_neither_the_figure_nor_a_temporary_file(tmp_path, monkeypatch):
    import matplotlib.figure

    def broken(self, fname, **kwargs):
        with open(fname, "wb") as fh:
            fh.write(b"\x89PNG half")  # as if interrupted while writing
        raise KeyboardInterrupt

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", broken)
    with pytest.raises(KeyboardInterrupt):
        figures.paper_figures({"nonadaptive": _run([], [])}, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_fig5s_transient_panel_shows_a_swing_between_output_samples(tmp_path, monkeypatch):
    run = _run(["b"], [6.667])
    # a solver step between two grid samples where the estimate swings to -900
    run.dense_t = np.array([0.0151, 0.0152])
    run.dense = {"a_hat": np.array([[-900.0], [-400.0]])}
    drawn = {}
    save = figures._save

    def keep(fig, plt, path):
        drawn[path.name] = [[ln.get_ydata() for ln in ax.get_lines()] for ax in fig.axes]
        save(fig, plt, path)

    monkeypatch.setattr(figures, "_save", keep)
    figures.paper_figures({"adaptive": run}, tmp_path)
    transient, whole = drawn["fig5_parameter_estimate.png"]
    assert min(transient[0]) == -900.0  # the dense swing is drawn in the first second
    assert min(whole[0]) > 0  # the whole-run panel is the output grid
