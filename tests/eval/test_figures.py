"""Figure properties (not pixels): every benchmark series is told apart, the valve-sweep title is
readable."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from uvms_gym.eval import plots  # noqa: E402


@pytest.fixture
def captured(monkeypatch):
    """The figures plots.save_figure and plt.close are handed (kept open for the test)."""
    figs = []

    def save(fig, path, dpi=120):
        figs.append(fig)
        return path

    monkeypatch.setattr(plots, "save_figure", save)
    monkeypatch.setattr(plt, "close", lambda fig=None: figs.append(fig))
    yield figs
    monkeypatch.undo()
    plt.close("all")


def _results(starts, solvers):
    rows = []
    for task in range(4):
        for a in starts:
            for b in solvers:
                rows.append(
                    {"task": task, "start": a, "solver": b, "success": True, "solve_time_s": 0.01 * (task + 1)}
                    | {"objective": 1.0, "iterations": 5, "route": "", "proven_infeasible": False}
                )
    return {"results": rows}


def test_every_cdf_series_has_its_own_colour_and_line_style(captured, tmp_path):
    starts, solvers = ["cold", "policy", "nearest", "multistart", "floor"], ["ipopt", "sqp", "auto"]
    plots.benchmark_plots(_results(starts, solvers), tmp_path)
    cdf = captured[0].axes[0]
    lines = [ln for ln in cdf.get_lines() if not ln.get_label().startswith("_")]
    assert len(lines) == 15
    styles = {(ln.get_color(), ln.get_linestyle()) for ln in lines}
    assert len(styles) == 15  # no two series drawn alike
    by_start = {}
    for ln in lines:  # one colour per start, one line style per solver
        a, b = ln.get_label().split("/")
        by_start.setdefault(a, set()).add(ln.get_color())
    assert all(len(c) == 1 for c in by_start.values()) and len({c.pop() for c in by_start.values()}) == 5


def test_series_styles_are_unique():
    keys = [(f"s{i}", f"v{j}") for i in range(12) for j in range(4)]
    st = plots.series_styles(keys)
    assert len({v[:2] for v in st.values()}) == len(keys)


def test_the_valve_sweep_title_is_of_normal_size(captured, tmp_path):
    from uvms_gym.control.experiments import sweep_plot

    row = {"configuration": "optimal", "valve_friction": 1.0, "success_rate": 1.0, "max_thrust_fraction": 0.5}
    out = {"rows": [row], "summary": {"optimal": {"predicted_margin": 2.0, "predicted_margin_free": 2.5}}}
    sweep_plot(out, tmp_path / "sweep.png")
    (fig,) = [f for f in captured if f is not None]
    title = fig._suptitle
    assert title is not None and "Valve sweep" in title.get_text()
    assert title.get_fontsize() >= matplotlib.rcParams["font.size"]
    small = [ax.title.get_text() for ax in fig.axes if ax.title.get_text() and ax.title.get_fontsize() < 10]
    assert not small
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "predicted margin (level)" in labels and "predicted margin (free attitude)" in labels
