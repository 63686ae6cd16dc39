"""optim/polish.py: the interior point's C loop (_ip_loop.c) against its numpy reference, and the fallback.

The two loops run the same algorithm with differently rounding dense solvers, so they are compared
where rounding cannot hide a difference: whole solves from the policy start (same verdict and
iteration count, points to 1e-8 relative), and every iterate (runs cut at max_iter = 1, 2, ...)
as long as the previous iterates still agree to 1e-10: a changed decision (a step length, a
perturbation, a barrier update) then shows as a jump of the iterate, which rounding alone does
not make (<= ~5e-5 seen, where chaotic cold-start paths amplify 1e-15 by ~1e3 per iteration),
except a KKT error at its own rounding floor (~tol) certifying in one loop and not the other.
The small nonconvex NLP below drives the branches this problem rarely takes (filter and Armijo
borderlines, the kappa_Sigma clip, dual scaling s_d > 1, a bound pair narrower than the bound
push, a singular KKT matrix at every iteration). Not reached by any test: a KKT matrix still
singular after delta_c ("singular KKT matrix"), and a flip of the switching condition's 2.3 that
changes a step (1 start in 200 of the small NLP).
"""

import re

import casadi as ca
import numpy as np
import pytest

from tests.cache_helpers import codegen_warnings
from uvms_gym.optim import HoverProblem, polish
from uvms_gym.optim.polish import REASONS, TOL, InteriorPoint, interior_point
from uvms_gym.tasks import sample_tasks

TASKS = sample_tasks(30, seed=2024)
RTOL_X = 1e-8  # relative to max(1, |x_i|): the loops' dense solvers round differently (~1e-9 seen)
RTOL_LAM = 1e-5  # multipliers are far worse conditioned than the point (~5e-7 seen)
AGREE, JUMP = 1e-10, 1e-3  # iterates that agree to AGREE at k - 1 differ by less than JUMP at k


@pytest.fixture(scope="module")
def problem(spec):
    return HoverProblem(spec)


@pytest.fixture(scope="module")
def ip(problem):
    ip = interior_point(problem)
    if not ip.native:
        pytest.skip("the C loop is not built here (no C compiler, or UVMS_GYM_CODEGEN=0)")
    return ip


def _params(problem, task) -> np.ndarray:
    return problem.parameters(task.pose, task.w, task.force_axis, task.moment_axis)


def _policy_start(problem, task) -> np.ndarray:
    return problem.provider("policy").start(problem, task)


def _scaled_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.maximum(np.abs(a), np.abs(b))), initial=0.0))


def _compare(c, py, tol: float = TOL) -> tuple[bool, float]:
    """(same verdict, reason and iteration count; the points' scaled distance when both certify, else 0)."""
    same = (c.certified, c.reason, c.iterations) == (py.certified, py.reason, py.iterations)
    if not (c.certified and py.certified):
        return same, 0.0
    assert c.kkt_error <= tol and py.kkt_error <= tol
    assert _scaled_diff(c.lam_x, py.lam_x) <= RTOL_LAM and _scaled_diff(c.lam_g, py.lam_g) <= RTOL_LAM
    return same, _scaled_diff(c.x, py.x)


def test_the_c_loop_is_the_numpy_loop_from_the_policy_start(problem, ip):
    rows = []
    for task in TASKS:
        x0, P = _policy_start(problem, task), _params(problem, task)
        rows.append(_compare(ip.solve(x0, P), ip._solve_numpy(x0, P)))
    same = [s for s, _ in rows]
    assert sum(same) >= len(rows) - 1, same  # rounding may flip one borderline iteration count
    assert max(d for _, d in rows) <= RTOL_X, [d for _, d in rows]
    assert sum(ip.solve(_policy_start(problem, t), _params(problem, t)).certified for t in TASKS) >= 25


@pytest.mark.parametrize("tol, mu_init", [(TOL, polish.MU_INIT), (1e-6, 1e-1)])
def test_the_c_loop_is_the_numpy_loop_from_the_cold_start(problem, ip, tol, mu_init):
    """The cold start needs the Hessian perturbation and long backtracking on nearly every task."""
    rows = []
    for task in TASKS[:12]:
        x0, P = problem.cold_start(), _params(problem, task)
        rows.append(_compare(ip.solve(x0, P, tol, mu_init), ip._solve_numpy(x0, P, tol, mu_init), tol))
    assert sum(s for s, _ in rows) >= len(rows) - 1, rows
    assert max(d for _, d in rows) <= (RTOL_X if tol == TOL else 1e-6), rows


def _distance(a, b) -> float:
    return max(_scaled_diff(a.x, b.x), _scaled_diff(a.lam_x, b.lam_x), _scaled_diff(a.lam_g, b.lam_g))


def _jump(ip, x0, P) -> float:
    """The largest distance of the loops' k-th iterates (max_iter = k) while the (k-1)-th still agreed to AGREE."""
    worst = 0.0
    for k in range(1, polish.MAX_ITER + 1):
        c, py = ip.solve(x0, P, max_iter=k), ip._solve_numpy(x0, P, max_iter=k)
        if c.certified != py.certified and max(c.kkt_error, py.kkt_error) <= 10 * TOL:
            break  # a KKT error at its rounding floor: either verdict is rounding (whole solves pin termination)
        d = _distance(c, py)
        worst = max(worst, d)
        if d > AGREE or py.certified:
            break
    return worst


@pytest.mark.parametrize("start", ["policy", "cold", "random"])
def test_every_iterate_is_the_numpy_loops(problem, ip, start):
    rng = np.random.default_rng(1)
    jumps = []
    for task in TASKS[: 30 if start == "policy" else 15]:
        if start == "policy":
            x0 = _policy_start(problem, task)
        else:
            x0 = problem.cold_start() if start == "cold" else problem.random_start(task.pose, rng)
        jumps.append(_jump(ip, x0, _params(problem, task)))
    assert max(jumps) <= JUMP, jumps


class _Toy:
    """A small nonconvex NLP in the shape InteriorPoint reads (nlp, bounds): two Rosenbrock valleys on
    a sphere, a bilinear and a cubic row, a fixed variable, a bound pair narrower than the bound push;
    ``scale`` scales the objective (hence the multipliers: s_d > 1 for large scales); ``constant_row`` adds
    the infeasible equality p0 = 0, whose zero Jacobian row makes every KKT matrix singular (delta_c)."""

    def __init__(self, scale: float, constant_row: bool):
        x, p = ca.SX.sym("x", 8), ca.SX.sym("p", 2)
        f = 100 * (x[1] - x[0] ** 2) ** 2 + (1 - x[0]) ** 2 + 50 * (x[3] - x[2] ** 2) ** 2 + (p[0] - x[2]) ** 2
        f += x[4] ** 4 + ca.exp(x[5]) - p[1] * x[5] + x[6] * x[0] + 10 * (x[7] - 0.2) ** 2
        g = [x[0] ** 2 + x[1] ** 2 + x[2] ** 2 - 2, x[3] * x[4] - p[0], ca.sin(x[0]) + x[5] ** 3]
        lbg, ubg = [0, -1, -0.5], [0, 1, np.inf]
        if constant_row:
            g, lbg, ubg = g + [p[0]], lbg + [0], ubg + [0]
        self.nlp = {"x": x, "p": p, "f": scale * f, "g": ca.vertcat(*g)}
        self.lbx = np.array([-2, -np.inf, 0, -np.inf, -3, -np.inf, 0.3, 0.1])
        self.ubx = np.array([2, np.inf, 3, 5, 3, np.inf, 0.3, 0.12])
        self.lbg, self.ubg = np.array(lbg, float), np.array(ubg, float)


@pytest.mark.parametrize("scale, constant_row", [(1e-3, False), (1.0, False), (1e3, False), (1.0, True)])
def test_every_iterate_is_the_numpy_loops_on_a_small_nonconvex_nlp(scale, constant_row):
    ip = InteriorPoint(_Toy(scale, constant_row))
    if not ip.native:
        pytest.skip("the C loop is not built here")
    rng = np.random.default_rng(0)
    jumps, certified = [], 0
    for _ in range(60 if not constant_row else 20):
        P, x0 = np.array([rng.uniform(-1, 1), rng.uniform(-2, 2)]), rng.normal(0.0, 1.5, 8)
        jumps.append(_jump(ip, x0, P))
        full_c, full_py = ip.solve(x0, P), ip._solve_numpy(x0, P)
        certified += full_c.certified
        assert full_c.certified == full_py.certified
        if full_c.certified:
            assert full_c.iterations == full_py.iterations and _scaled_diff(full_c.x, full_py.x) <= RTOL_X
    assert max(jumps) <= JUMP, jumps
    assert certified > 0 if not constant_row else certified == 0


def test_failure_reasons_round_trip(problem, ip):
    task = TASKS[0]
    x0, P = _policy_start(problem, task), _params(problem, task)
    for max_iter in (0, 2):
        c, py = ip.solve(x0, P, max_iter=max_iter), ip._solve_numpy(x0, P, max_iter=max_iter)
        assert c.reason == py.reason == f"no KKT point after {max_iter} iterations"
        assert not c.certified and c.iterations == py.iterations == max_iter
        assert _scaled_diff(c.x, py.x) <= RTOL_X and abs(c.kkt_error - py.kkt_error) <= 1e-8 * py.kkt_error
        assert _scaled_diff(c.lam_g, py.lam_g) <= RTOL_X
    for i, where in ((7, "x0"), (0, "P"), (3, "P")):  # NaN in a joint angle, the EE position, its roll
        bad_x0, bad_P = x0.copy(), P.copy()
        (bad_x0 if where == "x0" else bad_P)[i] = np.nan
        c, py = ip.solve(bad_x0, bad_P), ip._solve_numpy(bad_x0, bad_P)
        assert c.reason == py.reason == "non-finite evaluation"
        assert (c.certified, c.kkt_error) == (py.certified, py.kkt_error) == (False, np.inf)
        assert c.iterations == py.iterations and np.array_equal(c.x, py.x, equal_nan=True)


def test_the_c_reason_codes_are_pythons():
    source = polish.LOOP_SOURCE.read_text()
    codes = re.search(r"enum \{([^}]*)\}", source).group(1)
    names = [name.split("=")[0].strip() for name in codes.split(",")]
    values = [int(name.split("=")[1]) for name in codes.split(",")]
    assert names == ["IPL_KKT", "IPL_NONFINITE", "IPL_SINGULAR", "IPL_MAX_ITER"] and values == list(range(len(REASONS)))
    assert [polish.REASON_KKT, polish.REASON_NON_FINITE, polish.REASON_SINGULAR, polish.REASON_MAX_ITER] == values


def _same_results(problem, a: InteriorPoint, b: InteriorPoint, tasks) -> None:
    for task in tasks:
        x0, P = _policy_start(problem, task), _params(problem, task)
        same, dist = _compare(a.solve(x0, P), b.solve(x0, P))
        assert same and dist <= RTOL_X


def test_without_a_compiler_the_numpy_loop_runs(problem, ip, monkeypatch):
    monkeypatch.setenv("UVMS_GYM_CODEGEN", "0")  # neither the loop nor its functions are compiled
    fallback = InteriorPoint(problem)
    assert not fallback.native
    _same_results(problem, fallback, ip, TASKS[:3])


def test_a_loop_that_does_not_build_falls_back_with_one_warning(problem, ip, monkeypatch, tmp_path, caplog):
    broken = tmp_path / "_ip_loop.c"
    broken.write_text(polish.LOOP_SOURCE.read_text() + "\n#error deliberately broken\n")
    monkeypatch.setattr(polish, "LOOP_SOURCE", broken)
    fallback = InteriorPoint(problem)
    assert not fallback.native
    warnings = codegen_warnings(caplog)
    assert len(warnings) == 1 and "uvms_ip_loop" in warnings[0] and "using the numpy loop" in warnings[0]
    _same_results(problem, fallback, ip, TASKS[:3])
