"""The sensitivity tracker's linearisation: the active-set KKT system factorised once (thesis Fig. 3.2).

Where :func:`~uvms_gym.planning.kkt_sensitivities` reports every degeneracy, :func:`linearize`
keeps what a tracker can still use at a KKT point: an independent subset of the active rows
where LICQ fails (at a degenerate vertex, one on which the multipliers keep their signs),
re-fitted multipliers, and a proximal term on zero-curvature directions. The resulting
:class:`Linearization` holds U^-1 and S = -U^-1 V (eq. 3.82) and runs the chord-Newton corrector
on them (compiled C through :mod:`._chord` when available, else numpy).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .kkt import (
    TOL_ACTIVE,
    TOL_MULT,
    ActiveSet,
    KKTFunctions,
    active_jacobian,
    active_rows,
    constraint_name,
    kkt_functions,
    mult_tol,
)
from .sensitivity import COND_MAX, kkt_matrix, parameter_matrix, reduced_hessian, solve_kkt

__all__ = ["TOL_INDEPENDENT", "FLAT_TOL", "FLAT_PROXIMAL", "Linearization", "linearize"]

TOL_INDEPENDENT = 1e-8  # a normalised active row closer than this to the span of the others is dependent
FLAT_TOL = 1e-8  # reduced-Hessian eigenvalues within this (relative) of zero are flat directions
FLAT_PROXIMAL = 1e-3  # relative weight of the proximal term on flat directions


@dataclass
class Linearization:
    """The active-set KKT system at a KKT point, factorised once: a tracker's predictor and corrector.

    Where :func:`kkt_sensitivities` reports every degeneracy, this keeps what a tracker can still
    use: LICQ-dependent active rows are left out (``dropped``; the kept rows determine the same
    tangent space), weakly active constraints and interior-point residue multipliers count as
    inactive (``inactive_at_bound``), the multipliers are re-fitted on the kept rows, and
    zero-curvature directions of the reduced Hessian (a continuum of optima) are pinned by a
    proximal term, so predictions follow the optimum nearest the last point. Each
    tracked step is checked against all constraints and verified independently afterwards, so
    nothing here can make an unverified step count.

    Attributes:
        active: the kept active set J.
        x, mu, P: the point, the multipliers of J and the parameters.
        S: d[x; mu]/dP, shape (nx + |J|, 14) (thesis eq. 3.82: S = -U^-1 V).
        sign: +1/-1 for an inequality held at its upper/lower bound, 0 for an equality row.
        dropped, inactive_at_bound: names of the rows left out of J, for the record.
    """

    active: ActiveSet
    x: np.ndarray
    mu: np.ndarray
    P: np.ndarray
    S: np.ndarray
    sign: np.ndarray
    dropped: tuple[str, ...]
    inactive_at_bound: tuple[str, ...]
    flat: int  # zero-curvature directions pinned by a proximal term
    scaling: np.ndarray = field(repr=False)  # the symmetric equilibration of U
    _U_inv: np.ndarray = field(repr=False)
    _fn: KKTFunctions = field(repr=False)
    _chord_ctx: tuple | None = field(default=None, init=False, repr=False)  # (tol, compiled buffers)

    def __post_init__(self):
        nx, kg = self.x.size, self.active.g_rows.size
        ng = self._fn.ng
        # z = [x; mu] -> the residual's multiplier input [lam_g; lam_x], and its output [grad L; g; x]
        # -> r = [grad L; g_J - b_g; x_J - b_x] (the active-set KKT system, eq. 3.79).
        self._mu_pos = np.concatenate([self.active.g_rows, ng + self.active.x_rows])
        self._sel = np.concatenate([np.arange(nx), nx + self.active.g_rows, nx + ng + self.active.x_rows])
        self._b = np.concatenate([np.zeros(nx), self.active.g_values, self.active.x_values])
        self._nx, self._ng, self._kg = nx, ng, kg

    @property
    def z(self) -> np.ndarray:
        return np.concatenate([self.x, self.mu])

    def newton_step(self, r: np.ndarray) -> np.ndarray:
        """dz = -U^-1 r with U factorised at this linearization's point (a chord step elsewhere)."""
        return -(self._U_inv @ r)

    def chord(
        self, z: np.ndarray, P: np.ndarray, tol: np.ndarray, kmin: int, kmax: int
    ) -> tuple[int, np.ndarray, np.ndarray, float]:
        """Chord-Newton steps from z: (k, z_k, g(z_k), max |r(z_k)| when k == -1, else 0).

        k >= kmin is the number of steps after which every |r_i| <= tol_i held; -1 if that had
        not happened after kmax steps, -2 on a non-finite residual. In compiled C when a compiler
        is available (one call per pose), else the same loop in numpy.
        """
        lib = self._fn.chord
        if lib is not None:
            ctx = self._chord_ctx
            if ctx is None or ctx[0] is not tol:
                ctx = self._chord_ctx = (tol, lib.context(self._mu_pos, self._sel, self._b, tol, self._U_inv))
            c = ctx[1]
            k = c.run(z, P, kmin, kmax)
            if k == -3:
                raise RuntimeError("the compiled KKT residual failed")
            rmax = float(np.max(np.abs(c.r))) if k == -1 else 0.0  # only a failure reports it
            return k, c.z.copy(), c.out[self._nx : self._nx + self._ng].copy(), rmax
        k = 0
        while True:
            r, g = self.residual(z, P)
            if k >= kmin and np.all(np.abs(r) <= tol):
                return k, z, g.copy(), 0.0
            if not np.all(np.isfinite(r)):
                return -2, z, g.copy(), float("inf")
            if k >= kmax:
                return -1, z, g.copy(), float(np.max(np.abs(r)))
            z = z + self.newton_step(r)
            k += 1

    def residual(self, z: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The active-set KKT residual r(z, P) and all constraint values g (a view, valid until the next call)."""
        fun, nx = self._fn.residual, self._nx
        x_in, p_in, lam_in = fun.args
        x_in[:] = z[:nx]
        p_in[:] = P
        lam_in[:] = 0.0
        lam_in[self._mu_pos] = z[nx:]
        fun.evaluate()
        out = fun.out
        return out[self._sel] - self._b, out[nx : nx + self._ng]

    def multipliers(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lam_x, lam_g) of z = [x; mu] in CasADi's layout (zeros off the active set)."""
        return self.active.full_multipliers(z[self._nx :], self._nx, self._ng)


def _independent(A: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Rows of A kept by greedy Gram-Schmidt in ``order`` (a maximal linearly independent subset)."""
    basis: list[np.ndarray] = []
    keep = []
    for i in order:
        a = A[i] / max(np.linalg.norm(A[i]), 1e-300)
        for b in basis:
            a = a - (b @ a) * b
        n = np.linalg.norm(a)
        if n > TOL_INDEPENDENT:
            basis.append(a / n)
            keep.append(i)
    return np.sort(np.array(keep, dtype=int))


def _null_multipliers(A: np.ndarray) -> np.ndarray:
    """A basis (columns) of the multiplier directions n with A^T n = 0: the dependencies of A's rows.

    Rank from the singular values of the row-normalised A (a gap-free greedy test can keep a row
    whose distance to the others' span is ~TOL_INDEPENDENT and produce meaningless multipliers).
    """
    norms = np.maximum(np.linalg.norm(A, axis=1), 1e-300)
    u, s, _ = np.linalg.svd(A / norms[:, None])
    rank = int(np.sum(s > TOL_INDEPENDENT))
    return u[:, rank:] / norms[:, None]  # (D A)^T u = 0  <=>  A^T (D u) = 0


def _ratio_drops(mu: np.ndarray, n: np.ndarray, sign: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """Rows that can leave a dependent set while its multipliers keep their signs: (row, multipliers).

    mu + t n fits the same gradient for every t (A^T n = 0). Moving t from 0 either way, the
    first active inequality whose multiplier reaches zero bounds the step (the simplex ratio
    test); that inequality, or an equality whose multiplier reaches zero before it, leaves the
    set with multipliers that are sign-consistent, and the rows left keep A's span.
    """
    nn = n / max(float(np.max(np.abs(n))), 1e-300)
    usable = np.abs(nn) > np.sqrt(TOL_INDEPENDENT)  # barely in the dependency: the rest stay nearly dependent
    ineq = sign != 0
    out: list[tuple[int, float, np.ndarray]] = []
    for d in (nn, -nn):
        toward = ineq & usable & (sign * d < 0)
        t = np.full(mu.size, np.inf)
        t[usable] = -mu[usable] / d[usable]
        bound = float(np.min(t[toward])) if toward.any() else np.inf
        for i in np.flatnonzero(usable & (t >= 0) & (t <= bound) & (toward | ~ineq)):
            out.append((int(i), float(t[i]), d))
    out.sort(key=lambda c: (sign[c[0]] == 0, abs(c[1])))  # inequalities first: equalities stay enforced
    res: list[tuple[int, np.ndarray]] = []
    for row, step, d in out:
        m = mu + step * d
        m[row] = 0.0
        res.append((row, m))
    return res


def _sign_consistent_subsets(A: np.ndarray, mu: np.ndarray, sign: np.ndarray, limit: int = 6) -> list[np.ndarray]:
    """Independent subsets of A's rows on which multipliers of the KKT point's signs exist.

    At a degenerate vertex (more active rows than their rank) the multipliers form a polyhedron;
    starting from the solver's sign-consistent ones, each dependent row is removed by a ratio
    test (:func:`_ratio_drops`), which keeps the signs and the span. The first removal branches
    over every admissible row (at most ``limit``); further ones take the first choice.
    """
    N = _null_multipliers(A)
    if not N.shape[1]:
        return []
    out = []
    for i, m in _ratio_drops(mu, N[:, -1], sign)[:limit]:
        keep = np.delete(np.arange(A.shape[0]), i)
        m = np.delete(m, i)
        while keep.size:
            N = _null_multipliers(A[keep])
            if not N.shape[1]:
                out.append(keep)
                break
            drops = _ratio_drops(m, N[:, -1], sign[keep])
            if not drops:
                break
            j, m = drops[0]
            keep, m = np.delete(keep, j), np.delete(m, j)
    return out


def _candidates(problem, k, x, lam_x, lam_g, tol_active, tol_mult):
    """Independent active subsets to try, as (active, sign, dropped names); or a KKT failure string.

    Dependent rows are dropped greedily: first keeping equalities and then inequalities by
    decreasing |multiplier|; if that leaves a flat direction, keeping the inequalities first.
    At a degenerate vertex, where neither may admit sign-consistent multipliers, the subsets a
    ratio test reaches from the point's own multipliers follow (:func:`_sign_consistent_subsets`).
    """
    tm = mult_tol(k["grad_f"], tol_mult)
    gr, gv, gs, gweak, gbad = active_rows(k["g"], problem.lbg, problem.ubg, lam_g, tol_active, tm)
    xr, xv, xs, xweak, xbad = active_rows(x, problem.lbx, problem.ubx, lam_x, tol_active, tm)
    if gbad.size or xbad.size:
        bad = [f"g:{constraint_name(problem, 'g', i)}" for i in gbad]
        return "not a KKT point: " + ", ".join(bad + [f"x:{constraint_name(problem, 'x', i)}" for i in xbad])
    weak = tuple(f"g:{constraint_name(problem, 'g', i)}" for i in gweak) + tuple(
        f"x:{constraint_name(problem, 'x', i)}" for i in xweak
    )
    A = active_jacobian(k["jac_g"], gr, xr)
    sign_all = np.concatenate([gs, xs])
    mu = np.concatenate([np.asarray(lam_g, float)[gr], np.asarray(lam_x, float)[xr]])
    size = np.abs(mu)
    kg, out, seen = gr.size, [], set()
    greedy = [
        _independent(A, order) if A.shape[0] else np.zeros(0, int)
        for order in (np.lexsort((-size, sign_all != 0)), np.lexsort((-size, sign_all == 0)))
    ]
    for keep in greedy + (_sign_consistent_subsets(A, mu, sign_all) if A.shape[0] else []):
        keep = np.sort(keep)
        if tuple(keep) in seen:
            continue
        seen.add(tuple(keep))
        g_keep, x_keep = keep[keep < kg], keep[keep >= kg] - kg
        active = ActiveSet(gr[g_keep], gv[g_keep], gs[g_keep] != 0, xr[x_keep], xv[x_keep], xs[x_keep] != 0, weak, ())
        dropped = [i for i in range(A.shape[0]) if i not in set(keep)]
        names = tuple(
            f"g:{constraint_name(problem, 'g', gr[i])}" if i < kg else f"x:{constraint_name(problem, 'x', xr[i - kg])}"
            for i in dropped
        )
        out.append((active, sign_all[keep], names))
    return out


def linearize(
    problem,
    x,
    lam_x,
    lam_g,
    P,
    active: ActiveSet | None = None,
    sign: np.ndarray | None = None,
    tol_active: float = TOL_ACTIVE,
    tol_mult: float = TOL_MULT,
    cond_max: float = COND_MAX,
    scaling: np.ndarray | None = None,
) -> Linearization | str:
    """The tracker's linearization at a KKT point, or the reason it cannot be formed.

    With ``active`` (and its ``sign``, optionally the ``scaling`` of an earlier linearization)
    given, that active set is kept and ``lam_x``/``lam_g`` are taken as they are: a cheaper
    re-linearization along a tracked path, without the conditioning check.
    """
    nx, ng = problem.nx, problem.ng
    x, P = np.asarray(x, float).copy(), np.asarray(P, float)
    lam_x, lam_g = np.asarray(lam_x, float), np.asarray(lam_g, float)
    fn = kkt_functions(problem)
    k = fn(x, P, lam_g)
    if active is not None:  # a refresh along a tracked path: the active set was checked at its start
        return _factorise(fn, nx, k, x, active.multipliers(lam_x, lam_g), P, active, sign, (), None, scaling)
    found = _candidates(problem, k, x, lam_x, lam_g, tol_active, tol_mult)
    if isinstance(found, str):
        return found
    reasons = []
    for active, sign, dropped in found:
        A = active.jacobian(k["jac_g"])
        # Multipliers re-fitted on the kept rows (grad f + A^T mu = 0): unique once LICQ holds.
        mu = np.linalg.lstsq(A.T, -k["grad_f"], rcond=None)[0] if A.shape[0] else np.zeros(0)
        wrong = (sign != 0) & (mu * sign < -mult_tol(k["grad_f"], tol_mult))
        if wrong.any():
            names = [n for n, f in zip(active.names(problem), wrong, strict=True) if f]
            reasons.append("no sign-consistent multipliers on an independent active subset: " + ", ".join(names))
            continue
        k_mu = fn(x, P, active.full_multipliers(mu, nx, ng)[1])
        lin = _factorise(fn, nx, k_mu, x, mu, P, active, sign, dropped, cond_max)
        if not isinstance(lin, str):
            return lin
        reasons.append(lin)
    return reasons[0]


def _factorise(
    fn: KKTFunctions, nx: int, k, x, mu, P, active, sign, dropped, cond_max: float | None, scaling=None
) -> Linearization | str:
    """Second-order and conditioning checks, then U^-1 and S = -U^-1 V (eqs. 3.80-3.82).

    ``cond_max=None`` skips the condition estimate (an SVD, the costliest part); ``scaling``
    reuses an equilibration computed for the same active set.
    """
    A, U = kkt_matrix(k, active, nx)
    m, flat = A.shape[0], 0
    if m > nx:
        return f"LICQ fails: {m} independent active rows for {nx} variables"
    red = reduced_hessian(k["hess"], A, vectors=True)  # second-order sufficiency on the null space of A
    if red is not None:
        if red.min_eig < -FLAT_TOL * red.scale:
            return f"reduced Hessian not positive semidefinite (min eig {red.min_eig:.2e}): not a strict local optimum"
        # Zero-curvature directions: the optima form a continuum there. A proximal term pins them, so
        # the tracker follows the optimum nearest to its last point.
        Zf = red.flat(FLAT_TOL)
        flat = Zf.shape[1]
        U[:nx, :nx] += FLAT_PROXIMAL * red.scale * (Zf @ Zf.T)
    # An explicit inverse of the equilibrated U: a corrector step is then one small matrix product.
    sol = solve_kkt(U, parameter_matrix(k, active, P.size), scaling, condition=cond_max is not None, inverse=True)
    if cond_max is not None and sol.ill_conditioned(cond_max):
        return f"U singular or ill-conditioned (cond {sol.condition:.2e})"
    if sol.U_inv is None:
        return "U singular"
    return Linearization(
        active=active,
        x=x,
        mu=np.asarray(mu, float).copy(),
        P=P.copy(),
        S=sol.S,
        sign=np.asarray(sign, float),
        dropped=tuple(dropped),
        inactive_at_bound=active.weak,
        flat=flat,
        scaling=sol.scaling,
        _U_inv=sol.U_inv,
        _fn=fn,
    )
