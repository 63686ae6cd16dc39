"""The thesis's two reach-to-grasp planners: a sequence of EE poses -> optimal UVMS configurations.

- ``resolve`` (thesis sec. 3.3 / 4.2, "1st approach"): solve the hovering NLP exactly at every
  pose, warm-started from the previous optimum.
- ``sensitivity`` (thesis sec. 3.4.2 / 4.3, "2nd approach", flowchart Fig. 3.2): one exact solve,
  then first-order predictions from the KKT sensitivities (eqs. 3.79-3.82), leaving the tracker
  for an exact re-solve when an inactive constraint would be violated, an active inequality
  multiplier changes sign, the prediction fails verification or the sensitivities are degenerate.
  Beyond the thesis, an optional corrector takes one Newton step on the active-set KKT system.

Exact solves (the first pose and every re-solve) run ``solver="auto"`` by default
(:mod:`uvms_gym.optim.auto`): the certified small interior point from the same start, IPOPT from
that start (and its duals) when it cannot certify; ``PlanStep.route`` says which produced the
point. ``solver="ipopt"`` (or "sqp", "slsqp") runs that solver alone (IPOPT was the default before).

Every step's status and violation come from the independent Pinocchio verification, so a
predicted step is "success" only if it really holds (violation <= 1e-6).
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import UserInputError
from ..optim import auto
from ..optim.solution import Solution
from ..optim.solvers import SOLVERS
from ..validation import floats, wrap_angle
from .kkt import TOL_MULT, constraint_name
from .linearization import Linearization, linearize
from .path import validate_poses
from .sensitivity import Prediction

__all__ = ["METHODS", "PlanStep", "Plan", "plan"]

METHODS = ("resolve", "sensitivity")
FEAS_TOL = 1e-8  # an inactive CasADi constraint beyond its bound by more than this has been crossed
EXTRA_NEWTON = 4  # chord steps allowed beyond ``corrector`` before the KKT matrix is refactorised
REFRESH_AFTER = 3  # chord steps beyond ``corrector`` after which the KKT matrix is refactorised
TOL_PRIMAL = 1e-7  # active constraint residual (SI units; verification allows 1e-6) at which the corrector stops
TOL_DUAL = 1e-6  # stationarity residual at which the corrector stops


@dataclass
class PlanStep:
    """One pose of a plan and the configuration chosen for it."""

    pose: np.ndarray
    eta: np.ndarray
    q: np.ndarray
    lam: np.ndarray
    thrust: np.ndarray | None
    joint_torque: np.ndarray
    status: str  # "success" only if the independent verification passed
    exact_solve: bool  # False: a (corrected) sensitivity prediction
    time_s: float
    objective: float  # the wrench norm (thesis eq. 3.9 for l1)
    max_violation: float
    note: str = ""  # why an exact solve was made, or what failed
    iterations: int = 0  # NLP solver iterations (0 for a tracked step)
    newton_steps: int = 0  # corrector steps of a tracked step (residual evaluations minus one)
    # solver "auto": the path that produced an exact step's point ("interior", "ipopt"); "" for a
    # tracked step, another solver, or a pose proven infeasible before any solve
    route: str = ""

    @property
    def success(self) -> bool:
        return self.status == "success"

    def to_dict(self) -> dict:
        mv = float(self.max_violation)
        return {
            "pose": floats(self.pose),
            "eta": floats(self.eta),
            "q": floats(self.q),
            "lam": floats(self.lam),
            "thrust": floats(self.thrust),
            "joint_torque": floats(self.joint_torque),
            "status": self.status,
            "exact_solve": bool(self.exact_solve),
            "time_s": float(self.time_s),
            "objective": float(self.objective),
            "max_violation": mv if np.isfinite(mv) else None,
            "note": self.note,
            "iterations": int(self.iterations),
            "newton_steps": int(self.newton_steps),
            "route": self.route,
        }


@dataclass
class Plan:
    """A planned sequence of hovering configurations, one :class:`PlanStep` per EE pose."""

    method: str
    w: float
    solver: str
    corrector: int  # Newton corrector steps per prediction (0: the pure predictor)
    steps: list[PlanStep] = field(default_factory=list)

    @property
    def n_exact_solves(self) -> int:
        return int(sum(s.exact_solve for s in self.steps))

    @property
    def success(self) -> bool:
        return bool(self.steps) and all(s.success for s in self.steps)

    @property
    def resolves(self) -> list[tuple[int, str]]:
        """(step, reason) of every exact solve after the first step."""
        return [(k, s.note) for k, s in enumerate(self.steps) if s.exact_solve and k > 0]

    def _stack(self, name: str) -> np.ndarray:
        return np.array([getattr(s, name) for s in self.steps], dtype=float)

    @property
    def poses(self) -> np.ndarray:
        return self._stack("pose")

    @property
    def eta(self) -> np.ndarray:
        return self._stack("eta")

    @property
    def q(self) -> np.ndarray:
        return self._stack("q")

    @property
    def lam(self) -> np.ndarray:
        return self._stack("lam")

    @property
    def objective(self) -> np.ndarray:
        return self._stack("objective")

    @property
    def time_s(self) -> np.ndarray:
        return self._stack("time_s")

    @property
    def max_violation(self) -> np.ndarray:
        return self._stack("max_violation")

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "w": float(self.w),
            "solver": self.solver,
            "corrector": int(self.corrector),
            "n_exact_solves": self.n_exact_solves,
            "success": self.success,
            "steps": [s.to_dict() for s in self.steps],
        }


# ---------------------------------------------------------------------------------------- helpers
def _step_from_solution(problem, sol: Solution, pose, w, elapsed, note) -> PlanStep:
    return PlanStep(
        pose=np.array(pose, float),
        eta=np.array(sol.eta, float),
        q=np.array(sol.q, float),
        lam=np.array(sol.lam, float),
        thrust=None if sol.thrust is None else np.array(sol.thrust, float),
        joint_torque=np.array(sol.joint_torque, float),
        status=sol.status,
        exact_solve=True,
        time_s=elapsed,
        objective=problem.objective_value(sol.lam, w),  # the problem's own objective (thesis or normalised)
        max_violation=float(sol.max_violation),
        note=note if sol.success else (f"{note}; " if note else "") + (sol.message or "exact solve failed"),
        iterations=int(sol.iterations),
        route=auto.route(sol),
    )


def _exact(problem, pose, starts, solver, w, max_iter) -> Solution:
    """Solve at ``pose`` from each start in turn until one succeeds (the last result otherwise).

    A start is "cold", an x0 array, a :class:`Solution`, or a :class:`Prediction` (primal + dual).
    """
    sol, iterations = None, 0
    for st in starts:
        if isinstance(st, Prediction):
            sol = problem.solve(
                pose, start=st.x, multipliers=(st.lam_x, st.lam_g), solver=solver, w=w, max_iter=max_iter
            )
        else:
            sol = problem.solve(pose, start=st, solver=solver, w=w, max_iter=max_iter)
        iterations += sol.iterations
        if sol.success:
            break
    sol.iterations = iterations
    return sol


def _fallback_starts(prev: Solution | Prediction | np.ndarray | None, learned: str | None = None) -> list:
    """Warm (primal + dual), then primal-only, then the learned start (if any), then the cold start."""
    last = ([learned] if learned else []) + ["cold"]
    if prev is None:
        return last
    if isinstance(prev, np.ndarray):  # the primal point of a failed solve
        return [prev, *last]
    if isinstance(prev, Solution):
        return [prev] + ([prev.x] if prev.lam_x is not None and prev.x is not None else []) + last
    return [prev, prev.x, *last]


LEARNED_STARTS = ("policy", "nearest")


# ---------------------------------------------------------------------------------------- planners
def plan(
    problem,
    poses,
    method: str = "resolve",
    start="cold",
    w: float | None = None,
    corrector: bool | int = True,
    solver: str = "auto",
    max_iter: int = 500,
) -> Plan:
    """Plan hovering configurations along a sequence of EE poses.

    Args:
        problem: a :class:`~uvms_gym.optim.HoverProblem`.
        poses: (k, 6) EE poses [x, y, z, roll, pitch, yaw] (e.g. from :func:`ee_path`).
        method: "resolve" (exact solve at every pose) or "sensitivity" (the tracker; with the linf
            norm it tracks the largest-force and the largest-moment optima and reports the better,
            and a pose counts as an exact solve when either branch re-solved).
        start: the start of the first exact solve, passed to ``problem.solve`` unchanged
            ("cold", an x0 array, a :class:`~uvms_gym.optim.Solution`, ...).
        w: objective weight (default: the problem's).
        corrector: (chord-)Newton steps after each prediction (True = 1, False = 0: the pure predictor).
            With the corrector on, steps continue until the KKT residual is below ``TOL_PRIMAL`` /
            ``TOL_DUAL``: up to ``EXTRA_NEWTON`` more with the factorised matrix, then as many again
            after refactorising at the current point, before falling back to an exact re-solve.
        solver: NLP solver of the exact solves (the first pose and every re-solve): "auto" (the
            certified interior point from each start, else IPOPT from it:
            :mod:`uvms_gym.optim.auto`; each step's ``route`` says which), "ipopt", "sqp" or "slsqp".
        max_iter: iteration limit of each exact solve (of IPOPT's part of an "auto" solve).

    Raises:
        ValueError: bad poses, method, w, corrector or solver.
    """
    poses = validate_poses(poses)
    if method not in METHODS:
        raise UserInputError(f"method: expected one of {METHODS}, got {method!r}")
    if solver not in SOLVERS:
        raise UserInputError(f"solver: expected one of {SOLVERS}, got {solver!r}")
    w = problem.w if w is None else problem.check_w(w)
    if isinstance(corrector, bool):
        n_corr = int(corrector)
    elif isinstance(corrector, int | np.integer) and corrector >= 0:
        n_corr = int(corrector)
    else:
        raise UserInputError(f"corrector: expected a bool or a non-negative int, got {corrector!r}")
    result = Plan(method=method, w=w, solver=solver, corrector=n_corr if method == "sensitivity" else 0)
    if method == "resolve":
        _plan_resolve(problem, poses, start, w, solver, max_iter, result)
    elif problem.norm == "linf":
        _plan_linf_sensitivity(problem, poses, start, n_corr, solver, max_iter, result)
    else:
        _plan_sensitivity(problem, poses, start, w, n_corr, solver, max_iter, result)
    return result


def _plan_resolve(problem, poses, start, w, solver, max_iter, result: Plan) -> None:
    """Thesis approach 1: an exact solve per pose, warm-started from the previous optimum."""
    prev: Solution | np.ndarray | None = None
    learned = start if isinstance(start, str) and start in LEARNED_STARTS else None
    for k, pose in enumerate(poses):
        t0 = time.perf_counter()
        starts = [start] if k == 0 else _fallback_starts(prev, learned)
        sol = _exact(problem, pose, starts, solver, w, max_iter)
        note = "first pose" if k == 0 else ""
        result.steps.append(_step_from_solution(problem, sol, pose, w, time.perf_counter() - t0, note))
        if sol.success:
            prev = sol
        elif not isinstance(prev, Solution) and sol.x is not None:
            prev = np.array(sol.x, float)


class _Tracker:
    """State of the sensitivity tracker (thesis Fig. 3.2) between poses.

    The active-set KKT system is linearised and factorised at an exact solution; each pose then
    costs a predictor (z += S dP, eq. 3.53), chord-Newton corrector steps with that factorisation
    (one residual evaluation each, no Hessian), the exit tests and the verification. The
    linearisation is refreshed at the current point when the chord steps stop converging fast.
    """

    def __init__(self, problem, w, n_corr):
        self.problem, self.w, self.n_corr = problem, w, n_corr
        self.lin: Linearization | None = None
        self.z = self.P = None  # the last accepted [x; mu] and its parameters
        self._last: Solution | Prediction | np.ndarray | None = None
        self._tracked = None  # (z, P, lin) of the last tracked step, turned into a Prediction on demand
        self._P_tail = problem.parameters(np.zeros(6), w=w)[6:]  # weights and wrench axes: fixed along a plan

    @property
    def last(self) -> Solution | Prediction | np.ndarray | None:
        """The last accepted point: a start for re-solves."""
        if self._tracked is not None:
            z, P, lin = self._tracked
            self._last, self._tracked = Prediction(z[: self.problem.nx], *lin.multipliers(z), P=P), None
        return self._last

    @last.setter
    def last(self, value) -> None:
        self._last, self._tracked = value, None

    def reset(self, sol: Solution, pose) -> str:
        """Linearise at an exact solution; returns why the tracker cannot use it ("" if it can)."""
        self.lin = None
        if not sol.success:
            return ""
        self.last = sol
        P = self.problem.parameters(pose, w=self.w)
        lin = linearize(self.problem, sol.x, sol.lam_x, sol.lam_g, P)
        if isinstance(lin, str):
            return "degenerate sensitivities: " + lin
        self.lin, self.z, self.P = lin, lin.z, P
        pr = self.problem
        self._tol = np.concatenate([np.full(pr.nx, TOL_DUAL), np.full(lin.mu.size, TOL_PRIMAL)])
        # Bounds of [g; x] with the active rows opened: one pass finds a crossed inactive row.
        lo, hi = np.concatenate([pr.lbg, pr.lbx]), np.concatenate([pr.ubg, pr.ubx])
        rows = np.concatenate([lin.active.g_rows, pr.ng + lin.active.x_rows])
        lo[rows], hi[rows] = -np.inf, np.inf
        self._inactive_bounds = (lo, hi)
        self._flip_tol = TOL_MULT * max(1.0, abs(P[6]), abs(P[7]))  # the weights: fixed along a plan
        return ""

    def _refresh(self, z, P) -> Linearization | str:
        lin = self.lin
        lam_x, lam_g = lin.multipliers(z)
        nx = self.problem.nx
        return linearize(self.problem, z[:nx], lam_x, lam_g, P, active=lin.active, sign=lin.sign, scaling=lin.scaling)

    def _correct(self, z, P):
        """Corrector: chord-Newton steps on the active-set KKT system; (z, g, steps) or a reason."""
        if self.n_corr == 0:  # the thesis's pure predictor
            _, g = self.lin.residual(z, P)
            return z, g.copy(), 0
        lin, done, refreshed = self.lin, 0, False
        while True:
            k, z, g, rmax = lin.chord(z, P, self._tol, max(0, self.n_corr - done), self.n_corr + EXTRA_NEWTON - done)
            if k >= 0:
                return z, g, done + k
            if k == -2:
                return "non-finite prediction"
            if refreshed:
                return f"corrector does not converge (KKT residual {rmax:.2e})"
            # Chord steps converge slowly far from the factorised point: Newton from here.
            new = self._refresh(z, P)
            if isinstance(new, str):
                return f"corrector: {new}"
            self.lin = lin = new
            refreshed, done = True, self.n_corr

    def track(self, pose) -> tuple[PlanStep | None, str, Prediction | None]:
        """Predict (and correct) at ``pose``; a verified step, or None and the reason to re-solve."""
        pr, lin = self.problem, self.lin
        nx, act = pr.nx, lin.active
        P = np.concatenate([pose, self._P_tail])  # poses were validated by plan()
        z0 = self.z + lin.S @ (P - self.P)  # first-order step from the last accepted point (eq. 3.53)

        def leave(reason: str):  # the prediction seeds the re-solve
            return None, reason, Prediction(z0[:nx], *lin.multipliers(z0), P=P)

        out = self._correct(z0, P)
        if isinstance(out, str):
            return leave(out)
        z, g, steps = out
        x, mu = z[:nx], z[nx:]
        # Active inequality multipliers must keep their sign (thesis Fig. 3.2); a weakly active row
        # kept at its bound may hover at zero, so only a sign change beyond the tolerance counts.
        signed = mu * lin.sign
        if signed.size and signed.min() < -self._flip_tol:
            names = [n for n, s in zip(act.names(pr), signed, strict=True) if s < -self._flip_tol]
            return leave("active multiplier changes sign: " + ", ".join(names))
        # Inactive constraints must not be crossed (active rows sit at their bounds: not counted).
        lo, hi = self._inactive_bounds
        v = np.concatenate([g, x])
        over = np.maximum(lo - v, v - hi)
        k = int(over.argmax())
        if not over[k] <= FEAS_TOL:
            name = f"g:{constraint_name(pr, 'g', k)}" if k < pr.ng else f"x:{constraint_name(pr, 'x', k - pr.ng)}"
            return leave(f"inactive constraint {name} would be violated")
        # Independent verification (Pinocchio): the only source of a step's status.
        idx = pr.idx
        x = x.copy()  # the step's arrays are views of this private copy
        eta, q, lam = x[idx["eta"]], x[idx["q"]], x[idx["lam"]]
        thrust = x[idx["u"]] if pr.actuators == "allocation" else None
        report = pr.verify_point(eta, q, lam, pose, thrust)
        violation = report.max_violation
        if not (violation <= report.tolerance):  # NaN fails too
            return leave(f"prediction fails verification: {report.worst}")
        self.z, self.P = z, P
        self._tracked = (z, P, self.lin)
        if steps > self.n_corr + REFRESH_AFTER:  # slow chord convergence: refactorise here for the next pose
            new = self._refresh(z, P)
            if not isinstance(new, str):
                self.lin = new
        eta[5] = wrap_angle(float(eta[5]))
        step = PlanStep(
            pose=np.array(pose, float),
            eta=eta,
            q=q,
            lam=lam,
            thrust=thrust,
            joint_torque=report.joint_torque,
            status="success",
            exact_solve=False,
            time_s=0.0,
            objective=pr.objective_value(lam, self.w),
            max_violation=violation,
            newton_steps=steps,
        )
        return step, "", None


def _plan_sensitivity(problem, poses, start, w, n_corr, solver, max_iter, result: Plan) -> None:
    """Thesis approach 2 (Fig. 3.2): track the optimum with sensitivities, re-solve when needed."""
    tr = _Tracker(problem, w, n_corr)
    # A learned start ("policy"/"nearest") seeds the first solve and every re-solve the tracker triggers.
    learned = [start] if isinstance(start, str) and start in LEARNED_STARTS else []
    for k, pose in enumerate(poses):
        t0 = time.perf_counter()
        if k == 0:
            starts, note = [start], "first pose"
        elif tr.lin is None:
            starts, note = learned + _fallback_starts(tr.last), "no usable sensitivities"
        else:
            step, note, pred = tr.track(pose)
            if step is not None:
                step.time_s = time.perf_counter() - t0
                result.steps.append(step)
                continue
            # A corrector that did not converge leaves a prediction whose multipliers are not to be
            # trusted as a dual start: the last exact optimum (a nearby pose, its own duals) goes first.
            trusted = not (note.startswith("corrector") or note == "non-finite prediction")
            starts = learned + ([pred] if trusted else []) + _fallback_starts(tr.last) + ([] if trusted else [pred])
        sol = _exact(problem, pose, starts, solver, w, max_iter)
        why = tr.reset(sol, pose)
        if why:
            note = f"{note} | here: {why}"
        if not sol.success and not isinstance(tr.last, Solution | Prediction) and sol.x is not None:
            tr.last = np.array(sol.x, float)
        result.steps.append(_step_from_solution(problem, sol, pose, w, time.perf_counter() - t0, note))


# Each linf problem's l1 variant, built once and kept for as long as the problem lives (the variant
# holds no reference to it, so an entry goes when its problem does).
_LINF_BRANCHES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _plan_linf_sensitivity(problem, poses, start, n_corr, solver, max_iter, result: Plan) -> None:
    """linf (thesis eq. 3.7): max(lam_f, lam_mu) is best at the better of two linear optima, the
    largest lam_f (c = e_1, the l1 problem at w = 0) and the largest lam_mu (c = e_2, w = 1). Both
    are tracked along the path; each pose reports the better verified one, and costs both."""
    branch = _LINF_BRANCHES.get(problem)
    if branch is None:
        branch = _LINF_BRANCHES[problem] = problem.variant(norm="l1")
    plans = [
        plan(branch, poses, "sensitivity", start=start, w=w_b, corrector=n_corr, solver=solver, max_iter=max_iter)
        for w_b in (0.0, 1.0)
    ]
    for a, b in zip(plans[0].steps, plans[1].steps, strict=True):
        for s in (a, b):
            s.objective = problem.objective_value(s.lam, result.w)
        ok = [s for s in (a, b) if s.success]
        best = max(ok, key=lambda s: s.objective) if ok else min((a, b), key=lambda s: s.max_violation)
        notes = [f"{name}: {s.note}" for name, s in (("max lam_f", a), ("max lam_mu", b)) if s.note]
        result.steps.append(
            replace(
                best,
                exact_solve=a.exact_solve or b.exact_solve,
                time_s=a.time_s + b.time_s,
                note="; ".join(notes),
                iterations=a.iterations + b.iterations,
            )
        )
