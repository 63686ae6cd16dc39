"""The physical floor: one verification plus one KKT solve at the optimum, and its report line."""

import json
import math
import types

import numpy as np
import pytest

from uvms_gym.eval import floor as floor_mod
from uvms_gym.eval.floor import kkt_point, physical_floor
from uvms_gym.eval.report import BEGIN, END, floor_line, update_readme
from uvms_gym.optim import HoverProblem
from uvms_gym.optim.polish import TOL, interior_point
from uvms_gym.spec import DEFAULT_SPEC, load_spec
from uvms_gym.tasks import sample_tasks


@pytest.fixture(scope="module")
def solved():
    problem = HoverProblem(load_spec(DEFAULT_SPEC))
    pairs = []
    for task in sample_tasks(6, seed=1):
        for solver in ("auto", "ipopt"):  # interior-point and IPOPT multipliers alike
            sol = problem.solve(task.pose, start="policy", solver=solver, w=task.w, force_axis=task.force_axis)
            if sol.success:
                pairs.append((sol, task))
    assert len(pairs) >= 3
    return problem, [p[0] for p in pairs[:4]], [p[1] for p in pairs[:4]]


def test_floor_is_positive_finite_and_its_medians_are_what_they_say(solved):
    problem, sols, tasks = solved
    f = physical_floor(problem, sols, tasks, repeat=3)
    assert f["n"] == len(sols) == len(f["verify_times_s"]) == len(f["kkt_times_s"]) and f["repeat"] == 3
    for key in ("verify_s", "kkt_s", "total_s"):
        assert math.isfinite(f[key]) and f[key] > 0
    a, b = np.array(f["verify_times_s"]), np.array(f["kkt_times_s"])
    assert np.all(a > 0) and np.all(b > 0)
    assert f["verify_s"] == np.median(a) and f["kkt_s"] == np.median(b)
    assert f["total_s"] == np.median(a + b)  # the median of each optimum's sum
    assert f["kkt_size"] == interior_point(problem).n + interior_point(problem).m
    json.dumps(f)  # plain JSON types


def test_per_optimum_fastest_run_and_median_of_sums(solved, monkeypatch):
    """Under a clock that makes every run's duration known: the fastest of each optimum's runs is
    kept, and total_s is the median of the per-optimum sums, not the sum of the medians."""
    problem, sols, tasks = solved
    sols, tasks = (sols * 3)[:3], (tasks * 3)[:3]
    verify = [(5.0, 1.0), (2.0, 3.0), (10.0, 12.0)]  # per optimum, per run: fastest 1, 2, 10
    kkt = [(10.0, 11.0), (4.0, 1.0), (2.0, 6.0)]  # fastest 10, 1, 2
    stamps, now = [], 0.0
    for dv, dk in zip(verify, kkt, strict=True):
        for tv, tk in zip(dv, dk, strict=True):
            stamps += [now, now + tv, now + tv + tk]
            now += tv + tk + 0.5
    clock = iter(stamps)
    monkeypatch.setattr(floor_mod, "time", types.SimpleNamespace(perf_counter=lambda: next(clock)))
    f = physical_floor(problem, sols, tasks, repeat=2)
    assert f["verify_times_s"] == [1.0, 2.0, 10.0] and f["kkt_times_s"] == [10.0, 1.0, 2.0]
    assert (f["verify_s"], f["kkt_s"], f["total_s"]) == (2.0, 2.0, 11.0)  # sums 11, 3, 12


def test_kkt_point_carries_the_optimum_multipliers_on_the_central_path(solved):
    problem, sols, tasks = solved
    ip = interior_point(problem)
    for sol, task in zip(sols, tasks, strict=True):
        P = problem.parameters(task.pose, task.w, task.force_axis, task.moment_axis)
        x, y, v, s, mu = kkt_point(problem, sol, P)
        assert mu == TOL / 10 and np.all(s > 0) and np.all(v > 0)
        np.testing.assert_allclose(s * v, mu, rtol=1e-9)
        # The solution's multipliers on the scaled NLP the loop runs on, in CasADi's convention; on each
        # inequality row, the solution's own multiplier v_sol and value c.
        lam = ip.loop_multipliers(sol.lam_x, sol.lam_g)
        v_sol = np.maximum(0.0, -ip.sgn * lam[ip.rows])
        c = np.maximum(ip.constraints(x, P), 0.0)
        # A row counted inactive (v_sol <= c) keeps its slack and takes mu / c: the solution's multiplier
        # there need not be reproduced, but must be complementary to that slack to the certificate's
        # tolerance (a solver leaves a small multiplier on a bound it nearly touches, on its central path).
        inactive = v_sol <= c
        assert np.all(v_sol[inactive] * c[inactive] <= TOL)
        # Everything else is reproduced: lam_[g; x] = E_y y + E_v v (the fixed variables' are not in the system).
        keep = np.ones(lam.size, bool)
        keep[problem.ng + np.flatnonzero(ip.fixed)] = False
        keep[ip.rows[inactive & (v_sol > 0)]] = False
        np.testing.assert_allclose((ip._Ey @ y + ip._Ev @ v)[keep], lam[keep], atol=1e-8 * (1 + np.abs(lam).max()))


def test_bad_inputs_are_refused(solved):
    problem, sols, tasks = solved
    with pytest.raises(ValueError, match="solutions for"):
        physical_floor(problem, sols, tasks[:-1])
    with pytest.raises(ValueError, match="no solutions"):
        physical_floor(problem, [], [])
    with pytest.raises(ValueError, match="repeat"):
        physical_floor(problem, sols, tasks, repeat=0)
    bad = problem.solve([0, 0, 5.0, 0, 0, 0])  # proven infeasible
    with pytest.raises(ValueError, match="not a success"):
        physical_floor(problem, [bad], tasks[:1])


def _bench(with_floor: bool) -> dict:
    summary = {
        key: {
            "n": 3,
            "success_rate": 1.0,
            "median_iterations": 9.0,
            "p90_iterations": 11.0,
            "median_time_s": t,
            "p90_time_s": 2 * t,
            "within_1pct": 1.0,
            "routes": {"interior": {"n": 3, "success": 3, "median_time_s": t}} if key.endswith("auto") else {},
        }
        for key, t in (("policy/ipopt", 6e-3), ("policy/auto", 5.5e-4))
    }
    out = {"results": [], "summary": summary, "meta": {"n_tasks": 3, "starts": ["policy"], "command": "x"}}
    if with_floor:
        out["floor"] = {"source": "policy/auto", "n": 3, "verify_s": 2e-5, "kkt_s": 3e-5, "total_s": 5.5e-5}
    return out


def test_the_report_line_appears_iff_the_json_has_a_floor(tmp_path):
    rendered = {}
    for with_floor in (False, True):
        res = tmp_path / f"b{with_floor}.json"
        res.write_text(json.dumps(_bench(with_floor)))
        readme = tmp_path / f"R{with_floor}.md"
        readme.write_text(f"# x\n{BEGIN}\nold\n{END}\ntail\n")
        update_readme(res, readme)
        rendered[with_floor] = readme.read_text()
    line = (
        "Physical floor (one verification + one KKT solve at the optimum, median over 3 optima): 0.055 ms "
        "(verification 0.020 ms, KKT solve 0.030 ms); policy/auto's median 0.55 ms is 10.0x the floor."
    )
    assert line in rendered[True] and "Physical floor" not in rendered[False]
    # after the paths table; otherwise the block is as before
    assert rendered[True].index("| policy/auto | 3 (0.6 ms)") < rendered[True].index(line)
    assert rendered[True].replace(line + "\n\n", "") == rendered[False]
    assert floor_line(_bench(False)) == ""


def test_a_malformed_floor_is_refused_and_the_readme_kept(tmp_path):
    from uvms_gym.eval.report import ReportError

    res = tmp_path / "b.json"
    res.write_text(json.dumps(_bench(True) | {"floor": {"n": 3}}))
    readme = tmp_path / "R.md"
    readme.write_text(f"# x\n{BEGIN}\nold\n{END}\n")
    with pytest.raises(ReportError, match="'floor' is malformed"):
        update_readme(res, readme)
    assert "\nold\n" in readme.read_text()
