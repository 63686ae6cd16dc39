"""The optimal hovering configuration NLP (thesis sec. 3.3) in CasADi.

Decision vector x = [eta (6), q (n), lam_f, lam_mu, u (p, allocation model only)]
(thesis eq. 3.32 plus the thrusts). Parameter P = [pose (6), c (2), a_f (3), a_mu (3)]: the
desired EE pose, the objective weights and the wrench axes in the EE frame, so one compiled
solver serves every task.

Corrections to the thesis (README, "Where we depart from the thesis"): the wrench map uses the geometric Jacobian;
the orientation equality is vee(skew(R_d^T R_E)) = 0 with trace(R_d^T R_E) >= 1 instead of
Euler differences; lam >= 0 along the given axes (flip an axis for the opposite sense), which
makes |lam| smooth; the default actuator model is the exact thrust allocation.

Two objectives (``objective=``): "thesis" (default; eqs. 3.7-3.9 on lam in N and N m, what the
Girona500 case studies use) and "normalised", the same norms of (lam_f / F_ref, lam_mu / M_ref)
with the platform's reference wrench (:func:`uvms_gym.statics.reference.reference_wrench`), in
which a weight w means the same on any platform. ``nlp``, its functions, bounds and multipliers
are in SI; the solvers run on a scaled copy (``scaled``, :mod:`uvms_gym.optim.scaling`) and return
SI points and multipliers.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from ..codegen import check_library, compiled_nlp
from ..errors import UserInputError
from ..models.casadi_model import CasadiModel, rpy_to_matrix_sx
from ..models.pinocchio_model import PinocchioModel
from ..scene import Scene, get_scene
from ..spec import UVMSSpec
from ..statics import ACTUATORS, NORMS, box_limits, reference_wrench, wrench_norm
from ..tasks import Task
from ..validation import check_axis, check_vector, check_weight, wrap_angle
from . import auto, starts
from .reach import ReachCheck, arm_reach, hull_reach_bound
from .scaling import NLPScaling, ScaledNLP, hover_scaling
from .solution import Solution
from .solvers import SOLVERS, SolverOutput, run_solver
from .verify import VerificationReport, verify_configuration

__all__ = ["HoverProblem", "Solution", "OBJECTIVES"]

OBJECTIVES = ("thesis", "normalised")


def _vee_skew(M):
    """vee((M - M^T) / 2): zero iff M is symmetric; for M = R_d^T R_E, sin(angle) * axis."""
    return 0.5 * ca.vertcat(M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1])


def _smooth_max_below(a, b, eps: float):
    """A smooth lower bound of max(a, b), within eps / 2 of it, whose gradient never vanishes."""
    return 0.5 * (a + b + ca.sqrt((a - b) ** 2 + eps**2)) - 0.5 * eps


class HoverProblem:
    """Maximise the wrench the EE can apply at a desired pose, over the UVMS configuration.

    Args:
        spec: the UVMS.
        w: weight between force (1 - w) and moment (w) in the objective norm.
        norm: "l1" (thesis eq. 3.9, default), "l2" (eq. 3.8) or "linf" (eq. 3.7).
        actuators: "allocation" (exact: thrusts are decision variables, S_v u = g_v + E_v lam)
            or "box" (thesis eq. 4.8: tau_min <= g + E lam <= tau_max).
        force_axis, moment_axis: wrench axes in the EE frame (e_f = I_R_E a_f).
        fix_roll_pitch: hold the vehicle's roll and pitch at 0 (as in the case studies);
            otherwise they are bounded by the spec's roll/pitch limits.
        scene: "valve_panel", a :class:`Scene`, or None (no panel or seabed clearance).
        compiled: IPOPT evaluates the NLP's functions as compiled C (:mod:`uvms_gym.codegen`:
            faster solves, compiled once per problem structure and cached on disk).
            Without a C compiler it quietly stays on CasADi's virtual machine; the iterates are
            the same. SQP and SLSQP are not affected.
        objective: "thesis" (eqs. 3.7-3.9 on lam in SI: the case studies' objective) or
            "normalised" (the same norm of lam / (F_ref, M_ref), :attr:`reference`: w then weighs
            the platform's own force and moment scales, so it means the same on any platform).
    """

    def __init__(
        self,
        spec: UVMSSpec,
        w: float = 0.9,
        norm: str = "l1",
        actuators: str = "allocation",
        force_axis=(1.0, 0.0, 0.0),
        moment_axis=(1.0, 0.0, 0.0),
        fix_roll_pitch: bool = True,
        scene: str | Scene | None = "valve_panel",
        compiled: bool = False,
        objective: str = "thesis",
    ):
        if norm not in NORMS:
            raise UserInputError(f"norm: expected one of {NORMS}, got {norm!r}")
        if actuators not in ACTUATORS:
            raise UserInputError(f"actuators: expected one of {ACTUATORS}, got {actuators!r}")
        if objective not in OBJECTIVES:
            raise UserInputError(f"objective: expected one of {OBJECTIVES}, got {objective!r}")
        self.spec = spec
        self.objective = objective
        self.reference = reference_wrench(spec)  # (F_ref, M_ref): the normalisers of lam
        self.w = self.check_w(w)
        self.norm, self.actuators = norm, actuators
        self.force_axis = check_axis(force_axis, "force_axis")
        self.moment_axis = check_axis(moment_axis, "moment_axis")
        self.fix_roll_pitch = bool(fix_roll_pitch)
        self.scene = get_scene(scene)
        self.model = CasadiModel(spec)
        self.numeric = PinocchioModel(spec)
        self._build()
        self.compiled = bool(compiled)
        self._nlp_library: str | None = None
        self.providers: dict[str, starts.StartProvider] = {}  # named starts, built on first use
        self._reach: ReachCheck | None = None  # the infeasibility pre-check, made on first use

    def variant(self, **changes) -> HoverProblem:
        """The same problem with some constructor arguments changed (e.g. ``norm="l1"``)."""
        args: dict[str, Any] = {
            "w": self.w,
            "norm": self.norm,
            "actuators": self.actuators,
            "force_axis": self.force_axis,
            "moment_axis": self.moment_axis,
            "fix_roll_pitch": self.fix_roll_pitch,
            "scene": self.scene,
            "compiled": self.compiled,
            "objective": self.objective,
        }
        unknown = set(changes) - set(args)
        if unknown:
            raise UserInputError(f"variant: unknown argument(s) {sorted(unknown)}")
        other = HoverProblem(self.spec, **(args | changes))
        other.providers = dict(self.providers)
        return other

    def nlp_source(self) -> dict | str:
        """What IPOPT's ``casadi.nlpsol`` gets: the scaled symbolic NLP (``scaled.nlp``), or
        (``compiled``) its compiled library."""
        if not self.compiled:
            return self.scaled.nlp
        if self._nlp_library is None or (self._nlp_library and check_library(self._nlp_library) is not None):
            self._nlp_library = compiled_nlp("uvms_hover_nlp", self.scaled.nlp) or ""  # (re)built if damaged since
        return self._nlp_library or self.scaled.nlp

    def objective_value(self, lam, w: float) -> float:
        """The reported objective of lam at weight w: the thesis norm (eqs. 3.7-3.9) of lam, or for
        ``objective="normalised"`` the same norm of lam / (F_ref, M_ref)."""
        if self.objective == "normalised":
            lam = np.asarray(lam, float) / np.asarray(self.reference)
        return wrench_norm(lam, w, self.norm)

    # ------------------------------------------------------------------ construction
    check_w = staticmethod(check_weight)  # ``w`` as a float in [0, 1], or a ValueError naming it

    def _build(self) -> None:
        spec, n, p = self.spec, self.spec.n_joints, self.spec.n_thrusters
        nu = p if self.actuators == "allocation" else 0
        self.nx = 6 + n + 2 + nu
        self.idx = {
            "eta": slice(0, 6),
            "q": slice(6, 6 + n),
            "lam": slice(6 + n, 8 + n),
            "u": slice(8 + n, 8 + n + nu),
        }
        x = ca.SX.sym("x", self.nx)
        P = ca.SX.sym("P", 14)
        eta, q, lam, u = (x[self.idx[k]] for k in ("eta", "q", "lam", "u"))
        pose, c, a_f, a_mu = P[0:6], P[6:8], P[8:11], P[11:14]

        p_E, R_E = self.model.fk_fun(eta, q)
        J = self.model.jacobian_fun(eta, q)
        g = self.model.restoring_fun(eta, q)
        hull, links = self.model.points_fun(eta, q)
        R_V = rpy_to_matrix_sx(eta[3:6])
        # E = J^T [e_f 0; 0 e_mu] (thesis eq. 3.22) with axes fixed in the EE frame.
        E = ca.horzcat(J[:3, :].T @ (R_E @ a_f), J[3:, :].T @ (R_E @ a_mu))
        tau = g + E @ lam  # statics, thesis eq. 3.2

        blocks: list[tuple[str, ca.SX, np.ndarray, np.ndarray]] = []

        def add(name, expr, lo, hi):
            k = expr.shape[0]
            blocks.append(
                (name, expr, np.broadcast_to(lo, (k,)).astype(float), np.broadcast_to(hi, (k,)).astype(float))
            )

        R_d = rpy_to_matrix_sx(pose[3:6])
        add("position", p_E - pose[:3], 0.0, 0.0)  # eq. 3.35a
        add("orientation", _vee_skew(R_d.T @ R_E), 0.0, 0.0)  # eq. 3.35b without Euler wrap
        add("orientation_sign", ca.trace(R_d.T @ R_E), 1.0, np.inf)  # excludes the 180 deg twin
        sc = self.scene
        if sc is not None:
            # Panel: every hull corner stays behind the panel (nonlinear G(q) <= 0, eq. 3.35e).
            add("panel", hull[:, 0] - (sc.panel_x - sc.panel_clearance), -np.inf, 0.0)
            # Seabed: linear A q <= b (eq. 3.35d) with a bound valid for any roll/pitch allowed.
            add(
                "seabed",
                eta[2] + hull_reach_bound(spec, self.fix_roll_pitch),
                -np.inf,
                sc.seabed_z - sc.seabed_clearance,
            )
            # Arm links clear of the hull: every link point lies in front of or below the hull box
            # by the clearance (smoothly, and conservatively: it implies the Euclidean clearance
            # that verification checks). Unlike a distance-to-box, its gradient never vanishes,
            # so linearisations inside the box stay feasible (SQP).
            hi = spec.vehicle.hull_max
            clear = []
            for pt in self._arm_points(links):
                p_V = R_V.T @ (pt - eta[:3])
                clear.append(_smooth_max_below(p_V[0] - hi[0], p_V[2] - hi[2], eps=0.01))
            add("arm_hull", ca.vertcat(*clear), sc.arm_hull_clearance, np.inf)
            # The arm stays on the UVMS side of the panel plane (the EE, pinned to the pose, is
            # checked before solving): without this the links could pass through the wall.
            add("arm_panel", ca.vertcat(*[pt[0] for pt in self._arm_points(links)]), -np.inf, sc.panel_x)
        t = spec.arm.torque_limits
        if self.actuators == "allocation":
            add("allocation", ca.DM(spec.thrusters.tcm) @ u - tau[:6], 0.0, 0.0)
            add("joint_torque", tau[6:], -t, t)
        else:
            lo, hi = box_limits(spec)
            add("wrench_box", tau, lo, hi)  # eq. 3.35f / 4.8

        self.blocks = {}
        offset = 0
        for name, expr, _, _ in blocks:
            self.blocks[name] = slice(offset, offset + expr.shape[0])
            offset += expr.shape[0]
        self.ng = offset
        self.lbg = np.concatenate([b[2] for b in blocks])
        self.ubg = np.concatenate([b[3] for b in blocks])
        gexpr = ca.vertcat(*[b[1] for b in blocks])

        lam_o = lam  # the objective's wrench: lam itself (thesis), or lam / (F_ref, M_ref) (normalised)
        if self.objective == "normalised":
            lam_o = ca.vertcat(lam[0] / self.reference[0], lam[1] / self.reference[1])
        if self.norm == "l2":
            f = -(c[0] * lam_o[0] ** 2 + c[1] * lam_o[1] ** 2)  # same maximiser as eq. 3.8, smooth at 0
        else:
            f = -(c[0] * lam_o[0] + c[1] * lam_o[1])  # eq. 3.34 (lam >= 0); linf runs c = e_1 and e_2
        self._x, self._P, self._f, self._g = x, P, f, gexpr
        self.nlp = {"x": x, "p": P, "f": f, "g": gexpr}
        self.f_fun = ca.Function("f", [x, P], [f])
        self.g_fun = ca.Function("g", [x, P], [gexpr])
        self.grad_f_fun = ca.Function("grad_f", [x, P], [ca.gradient(f, x)])
        self.jac_g_fun = ca.Function("jac_g", [x, P], [ca.jacobian(gexpr, x)])

        lbx, ubx = np.full(self.nx, -np.inf), np.full(self.nx, np.inf)
        v = spec.vehicle
        if self.fix_roll_pitch:
            lbx[3:5] = ubx[3:5] = 0.0
        else:
            lbx[3:5] = [v.roll_limits[0], v.pitch_limits[0]]
            ubx[3:5] = [v.roll_limits[1], v.pitch_limits[1]]
        lbx[self.idx["q"]], ubx[self.idx["q"]] = spec.arm.joint_lower, spec.arm.joint_upper
        lbx[self.idx["lam"]] = 0.0
        ubx[self.idx["lam"]] = self.lam_bounds()
        if nu:
            lbx[self.idx["u"]], ubx[self.idx["u"]] = spec.thrusters.u_min, spec.thrusters.u_max
        self.lbx, self.ubx = lbx, ubx
        self.scaling: NLPScaling = hover_scaling(self)
        self.scaled = ScaledNLP.of(self.nlp, lbx, ubx, self.lbg, self.ubg, self.scaling)  # what the solvers run

    def lam_bounds(self) -> np.ndarray:
        """Physically valid upper bounds of [lam_f, lam_mu] that keep SQP iterates from running off.

        Vehicle force balance: lam_f <= sum_k |S_k,force| |u_k|max + |net hydrostatic force|.
        Moment balance about the vehicle origin adds the hydrostatic moments and the force's lever
        arm (at most the EE's reach). Loose by design: never active at an optimum.
        """
        spec = self.spec
        S = spec.thrusters.tcm
        umax = np.maximum(np.abs(spec.thrusters.u_min), np.abs(spec.thrusters.u_max))
        g, rho, veh = spec.fluid.g, spec.fluid.rho, spec.vehicle
        masses = np.concatenate([[veh.mass], spec.arm.link_mass])
        volumes = np.concatenate([[veh.volume], spec.arm.link_volume])
        reach = arm_reach(self.spec)
        f_max = float(np.linalg.norm(S[:3], axis=0) @ umax) + g * abs(float(np.sum(masses - rho * volumes)))
        hydro_moment = g * (veh.mass * np.linalg.norm(veh.cg) + rho * veh.volume * np.linalg.norm(veh.cb))
        hydro_moment += g * reach * float(np.sum(spec.arm.link_mass + rho * spec.arm.link_volume))
        m_max = float(np.linalg.norm(S[3:], axis=0) @ umax) + hydro_moment + reach * f_max
        return np.array([f_max, m_max])

    def _arm_points(self, links):
        """Arm points checked against the hull: DH origins {2..n} and the midpoints of links 2..n.

        Frames {0} and {1} sit at the mount on the hull's edge and are left out.
        """
        n = self.spec.n_joints
        pts = [links[i, :].T for i in range(2, n + 1)]
        pts += [0.5 * (links[i, :] + links[i + 1, :]).T for i in range(1, n)]
        return pts

    # ------------------------------------------------------------------ parameters and starts
    def parameters(self, pose, w=None, force_axis=None, moment_axis=None, weights=None) -> np.ndarray:
        """The NLP parameter vector P for a task."""
        pose = check_vector(pose, 6, "pose")
        w = self.w if w is None else self.check_w(w)
        a_f = self.force_axis if force_axis is None else check_axis(force_axis, "force_axis")
        a_mu = self.moment_axis if moment_axis is None else check_axis(moment_axis, "moment_axis")
        c = np.array([1 - w, w]) if weights is None else np.asarray(weights, float)
        return np.concatenate([pose, c, a_f, a_mu])

    def cold_start(self, pose=None, **task) -> np.ndarray:
        """The cold start (:func:`uvms_gym.optim.starts.cold_start`): the fixed nominal guess without a
        pose, the geometric start with one (``task``: its w, force_axis, moment_axis)."""
        return starts.cold_start(self, pose=pose, **task)

    def random_start(self, pose, rng: np.random.Generator) -> np.ndarray:
        """A random level start with the EE at the pose (:func:`uvms_gym.optim.starts.random_start`)."""
        return starts.random_start(self, pose, rng)

    def pack(self, eta, q, lam=None, thrust=None) -> np.ndarray:
        """A full NLP start vector from its parts (missing lam/thrust: zeros)."""
        return starts.pack(self, eta, q, lam, thrust)

    def provider(self, name: str) -> starts.StartProvider:
        """The start provider ``start=name`` uses ("policy", "nearest", ...), built on first use.

        Assign ``problem.providers[name]`` (or ``problem.policy`` / ``problem.memory``) to use your own.
        """
        if name not in self.providers:
            self.providers[name] = starts.start_provider(name, self)
        return self.providers[name]

    @property
    def policy(self) -> starts.StartProvider | None:
        """The warm-start policy ``start="policy"`` uses (the shipped one on first use)."""
        return self.providers.get("policy")

    @policy.setter
    def policy(self, value) -> None:
        self.providers["policy"] = value

    @property
    def memory(self) -> starts.StartProvider | None:
        """The expert memory ``start="nearest"`` uses (the shipped one on first use)."""
        return self.providers.get("nearest")

    @memory.setter
    def memory(self, value) -> None:
        self.providers["nearest"] = value

    def _start_vector(self, start, task: Task):
        """(x0, duals or None) of a start: a name, a Solution, a start provider or an array."""
        if isinstance(start, Solution):
            return start.x, (start.lam_x, start.lam_g) if start.lam_x is not None else None
        if isinstance(start, str):
            if start == "cold":
                axes = {"force_axis": task.force_axis, "moment_axis": task.moment_axis}
                return starts.cold_start(self, pose=task.pose, w=task.w, **axes), None
            return check_vector(self.provider(start).start(self, task), self.nx, "start"), None
        if hasattr(start, "start") and callable(start.start):
            return check_vector(start.start(self, task), self.nx, "start"), None
        return check_vector(start, self.nx, "start"), None

    # ------------------------------------------------------------------ solving
    def solve(
        self,
        pose,
        start="cold",
        solver: str | None = None,
        w: float | None = None,
        force_axis=None,
        moment_axis=None,
        multipliers: tuple | None = None,
        max_iter: int = 500,
    ) -> Solution:
        """Solve for the optimal hovering configuration at a desired EE pose.

        Args:
            pose: desired EE pose [x, y, z, roll, pitch, yaw] in {I} (ZYX Euler).
            start: "cold" (the geometric start behind the EE goal: :func:`~uvms_gym.optim.starts.cold_start`),
                a registered name ("policy": the learned warm start, "nearest": the expert memory;
                :func:`uvms_gym.optim.starts.register_start`), any object with ``start(problem, task) -> x0``, an x0 array of length ``nx``, or a
                previous :class:`Solution` (primal and dual warm start).
            solver: "ipopt", "sqp" (CasADi sqpmethod + qpOASES active-set QP), "slsqp" (scipy) or
                "auto" (the fastest certified path, else IPOPT: :mod:`uvms_gym.optim.auto`). Default:
                "auto" for ``start="policy"``, "ipopt" otherwise.
            w, force_axis, moment_axis: per-task overrides of the problem's defaults.
            multipliers: (lam_x, lam_g) dual start; used with an array start.
            max_iter: iteration limit.
        """
        if solver is None:
            solver = "auto" if isinstance(start, str) and start == "policy" else "ipopt"
        if solver not in SOLVERS:
            raise UserInputError(f"solver: expected one of {SOLVERS}, got {solver!r}")
        t0 = time.perf_counter()
        pose = check_vector(pose, 6, "pose")
        w_task = self.w if w is None else self.check_w(w)
        a_f = self.force_axis if force_axis is None else check_axis(force_axis, "force_axis")
        a_mu = self.moment_axis if moment_axis is None else check_axis(moment_axis, "moment_axis")
        x0, duals = self._start_vector(start, Task(pose=pose, w=w_task, force_axis=a_f, moment_axis=a_mu))
        if multipliers is not None:
            duals = (check_vector(multipliers[0], self.nx, "lam_x"), check_vector(multipliers[1], self.ng, "lam_g"))

        reason = self.unreachable_reason(pose)
        if reason:
            return self._unreachable(pose, w_task, solver, time.perf_counter() - t0, reason)

        weight_sets = [np.array([1 - w_task, w_task])]
        if self.norm == "linf":
            weight_sets = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]

        def cold_start() -> np.ndarray:  # the auto route's last path (optim/auto.py), made only if needed
            return starts.cold_start(self, pose=pose, w=w_task, force_axis=a_f, moment_axis=a_mu)

        sols = []
        for c in weight_sets:
            P = np.concatenate([pose, c, a_f, a_mu])
            cold = isinstance(start, str) and start == "cold"
            if solver == "auto":
                sol = auto.solve_weight_set(
                    self,
                    x0,
                    P,
                    duals,
                    max_iter,
                    cold,
                    lambda out, name: self._finish(out, pose, w_task, a_f, a_mu, name),
                    None if cold or duals is not None else cold_start,
                )
            else:
                out = run_solver(self, solver, x0, P, duals, max_iter, cold=cold)
                sol = self._finish(out, pose, w_task, a_f, a_mu, solver)
            sols.append(sol)
        iterations = sum(s.iterations for s in sols)
        sol = max(sols, key=lambda s: (s.success, s.objective if s.success else -s.max_violation))  # the first best
        sol.iterations = iterations
        sol.solve_time_s = time.perf_counter() - t0
        return sol

    def _finish(self, out: SolverOutput, pose, w, a_f, a_mu, solver) -> Solution:
        x = np.array(out.x, dtype=float)
        x[5] = wrap_angle(float(x[5]))
        eta, q, lam = x[self.idx["eta"]], x[self.idx["q"]], x[self.idx["lam"]]
        thrust = x[self.idx["u"]].copy() if self.actuators == "allocation" else None
        report = self.verify_point(eta, q, lam, pose, thrust, a_f, a_mu)
        ok = report.ok
        if out.converged and ok:
            status = "success"
        elif out.infeasible:
            status = "infeasible"
        else:
            status = "failed"
        message = out.message
        if out.converged and not ok:
            message = f"solver converged but verification failed: {report.worst}"
        return Solution(
            status=status,
            success=status == "success",
            eta=eta.copy(),
            q=q.copy(),
            lam=lam.copy(),
            thrust=thrust,
            joint_torque=report.joint_torque,
            objective=self.objective_value(lam, w),
            objective_kind=self.objective,
            iterations=out.iterations,
            solve_time_s=0.0,
            max_violation=report.max_violation,
            solver=solver,
            message=message,
            x=x,
            lam_x=out.lam_x,
            lam_g=out.lam_g,
            report=report,
        )

    def unreachable_reason(self, pose) -> str:
        """Why ``pose`` is provably infeasible for this problem ("" if no cheap proof applies):
        :class:`~uvms_gym.optim.reach.ReachCheck`, made on first use and kept."""
        if self._reach is None:
            self._reach = ReachCheck(self.spec, self.scene, self.fix_roll_pitch)
        return self._reach.reason(pose)

    def _unreachable(self, pose, w, solver, elapsed, reason: str) -> Solution:
        x = starts.cold_start(self, pose=pose, w=w)
        n = self.spec.n_joints
        return Solution(
            status="infeasible",
            success=False,
            eta=x[:6],
            q=x[self.idx["q"]],
            lam=np.zeros(2),
            thrust=None,
            joint_torque=np.zeros(n),
            objective=0.0,
            objective_kind=self.objective,
            iterations=0,
            solve_time_s=elapsed,
            max_violation=float("inf"),
            solver=solver,
            message=reason,
            x=x,
            proven_infeasible=True,
        )

    def verify(self, solution: Solution, pose, w=None, force_axis=None, moment_axis=None) -> VerificationReport:
        """Independently re-check a solution with the Pinocchio model."""
        return self.verify_point(
            solution.eta,
            solution.q,
            solution.lam,
            check_vector(pose, 6, "pose"),
            solution.thrust,
            force_axis,
            moment_axis,
        )

    def verify_point(self, eta, q, lam, pose, thrust=None, force_axis=None, moment_axis=None) -> VerificationReport:
        """Independently check a configuration against this problem's constraints (Pinocchio model)."""
        return verify_configuration(
            self.numeric,
            eta,
            q,
            lam,
            pose,
            thrust=thrust,
            actuators=self.actuators,
            scene=self.scene,
            force_axis=self.force_axis if force_axis is None else force_axis,
            moment_axis=self.moment_axis if moment_axis is None else moment_axis,
            fix_roll_pitch=self.fix_roll_pitch,
        )
