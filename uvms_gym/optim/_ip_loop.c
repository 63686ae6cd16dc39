/* The whole solve loop of uvms_gym.optim.polish.InteriorPoint in C: one call per solve.
 *
 * This file is appended to CasADi-generated C of three functions of one problem structure
 * (polish.py builds them and compiles the result through uvms_gym.codegen's checked cache):
 *
 *   uvms_ipl_step(x, P, y, v, s, mu) -> [M; rhs; Kaug; Jc; c; ceq; r_d; grad; r_fixed]  (dense, column-major)
 *   uvms_ipl_merit(x, P, s, mu)      -> [phi; theta]
 *   uvms_ipl_c(x, P)                 -> c
 *
 * It runs exactly the algorithm of InteriorPoint._solve_numpy (same bound push, barrier update,
 * inertia test and Hessian perturbation, delta_c retry, fraction to the boundary, filter/Armijo
 * backtracking, kappa_Sigma clip, KKT error and termination); see polish.py for the method and
 * keep the two in step. Only the dense linear algebra differs (a Cholesky and an LU with partial
 * pivoting written here instead of LAPACK's), hence rounding in the last bits.
 *
 * dims = [nx, ng, n, m, mi, nfix, free[n], fixed[nfix], eq[m], rows[mi]]
 * data = [lbx[nx], ubx[nx], bnd[mi], sgn[mi]]
 * out  = [x[nx] (clipped to its bounds), lam_x[nx], lam_g[ng], kkt_error, iterations]
 * The return value is the reason code (IPL_*); w and iw are workspaces of uvms_ipl_work's sizes.
 */
#include <math.h>
#include <string.h>

typedef long long ipl_int; /* casadi_int */

int uvms_ipl_step(const double **arg, double **res, ipl_int *iw, double *w, int mem);
int uvms_ipl_step_work(ipl_int *sz_arg, ipl_int *sz_res, ipl_int *sz_iw, ipl_int *sz_w);
int uvms_ipl_merit(const double **arg, double **res, ipl_int *iw, double *w, int mem);
int uvms_ipl_merit_work(ipl_int *sz_arg, ipl_int *sz_res, ipl_int *sz_iw, ipl_int *sz_w);
int uvms_ipl_c(const double **arg, double **res, ipl_int *iw, double *w, int mem);
int uvms_ipl_c_work(ipl_int *sz_arg, ipl_int *sz_res, ipl_int *sz_iw, ipl_int *sz_w);

enum { IPL_KKT = 0, IPL_NONFINITE = 1, IPL_SINGULAR = 2, IPL_MAX_ITER = 3 };

/* numpy's maximum/minimum: a NaN in either argument propagates */
static double nmax(double a, double b) { return (a > b || a != a) ? a : b; }
static double nmin(double a, double b) { return (a < b || a != a) ? a : b; }
static double clip(double a, double lo, double hi) { return nmin(nmax(a, lo), hi); }

typedef struct {
    ipl_int nx, ng, n, m, mi, nfix, N;
    const ipl_int *fr, *fx, *eq, *rows;
    const double *lbx, *ubx, *bnd, *sgn, *P;
    ipl_int *ciw; /* CasADi's integer work */
    double *cw;   /* CasADi's real work */
} ipl_ctx;

static ipl_int packed_size(ipl_int n, ipl_int m, ipl_int mi, ipl_int nfix)
{
    ipl_int N = n + m;
    return N * N + N + n * n + mi * n + mi + m + n + n + nfix;
}

static void casadi_sizes(ipl_int *na, ipl_int *nr, ipl_int *ni, ipl_int *nw)
{
    ipl_int a, r, i, w;
    *na = *nr = *ni = *nw = 1;
    uvms_ipl_step_work(&a, &r, &i, &w);
    *na = a > *na ? a : *na, *nr = r > *nr ? r : *nr, *ni = i > *ni ? i : *ni, *nw = w > *nw ? w : *nw;
    uvms_ipl_merit_work(&a, &r, &i, &w);
    *na = a > *na ? a : *na, *nr = r > *nr ? r : *nr, *ni = i > *ni ? i : *ni, *nw = w > *nw ? w : *nw;
    uvms_ipl_c_work(&a, &r, &i, &w);
    *na = a > *na ? a : *na, *nr = r > *nr ? r : *nr, *ni = i > *ni ? i : *ni, *nw = w > *nw ? w : *nw;
}

/* The workspace uvms_ipl_solve needs for dims: *nw doubles and *niw integers. */
int uvms_ipl_work(const ipl_int *dims, ipl_int *nw, ipl_int *niw)
{
    ipl_int nx = dims[0], n = dims[2], m = dims[3], mi = dims[4], nfix = dims[5], N = n + m;
    ipl_int na, nr, ci, cw;
    casadi_sizes(&na, &nr, &ci, &cw);
    *nw = 3 * nx + m + 5 * mi + packed_size(n, m, mi, nfix) + N * N + n * n + N + 2 + cw;
    *niw = N + ci;
    return 0;
}

static int eval_step(const ipl_ctx *k, const double *x, const double *y, const double *v, const double *s, double mu,
                     double *out)
{
    ipl_int na, nr, ni, nw;
    uvms_ipl_step_work(&na, &nr, &ni, &nw);
    const double *arg[na > 6 ? na : 6];
    double *res[nr > 1 ? nr : 1];
    arg[0] = x, arg[1] = k->P, arg[2] = y, arg[3] = v, arg[4] = s, arg[5] = &mu, res[0] = out;
    return uvms_ipl_step(arg, res, k->ciw, k->cw, 0);
}

static int eval_merit(const ipl_ctx *k, const double *x, const double *s, double mu, double *out)
{
    ipl_int na, nr, ni, nw;
    uvms_ipl_merit_work(&na, &nr, &ni, &nw);
    const double *arg[na > 4 ? na : 4];
    double *res[nr > 1 ? nr : 1];
    arg[0] = x, arg[1] = k->P, arg[2] = s, arg[3] = &mu, res[0] = out;
    return uvms_ipl_merit(arg, res, k->ciw, k->cw, 0);
}

static int eval_c(const ipl_ctx *k, const double *x, double *out)
{
    ipl_int na, nr, ni, nw;
    uvms_ipl_c_work(&na, &nr, &ni, &nw);
    const double *arg[na > 2 ? na : 2];
    double *res[nr > 1 ? nr : 1];
    arg[0] = x, arg[1] = k->P, res[0] = out;
    return uvms_ipl_c(arg, res, k->ciw, k->cw, 0);
}

/* Whether K + delta I (n x n, column-major, symmetric; its lower triangle is read) is positive
 * definite: a Cholesky factorization of its unit-diagonal scaling, into L (n x n scratch). */
static int pos_def(const double *K, ipl_int n, double delta, double *L)
{
    ipl_int i, j, q;
    for (i = 0; i < n; ++i) {
        double d = K[i + i * n] + delta;
        if (!(d > 0)) return 0;
        L[i + i * n] = 1.0 / sqrt(d); /* the scaling r_i, kept on L's diagonal until column i is factored */
    }
    for (j = 0; j < n; ++j) { /* scaled lower triangle: B_ij = (K_ij r_i) r_j */
        double rj = L[j + j * n];
        for (i = j + 1; i < n; ++i) L[i + j * n] = (K[i + j * n] * L[i + i * n]) * rj;
    }
    for (j = 0; j < n; ++j) {
        double rj = L[j + j * n];
        double a = ((K[j + j * n] + delta) * rj) * rj;
        for (q = 0; q < j; ++q) a -= L[j + q * n] * L[j + q * n];
        if (!(a > 0)) return 0;
        a = sqrt(a);
        L[j + j * n] = a;
        for (i = j + 1; i < n; ++i) {
            double b = L[i + j * n];
            for (q = 0; q < j; ++q) b -= L[i + q * n] * L[j + q * n];
            L[i + j * n] = b / a;
        }
    }
    return 1;
}

/* Solve A z = b in place (A: N x N column-major, overwritten by its LU factors; b becomes z) by
 * Gaussian elimination with partial pivoting; 0 when a pivot is exactly zero (singular). */
static int lu_solve(double *A, double *b, ipl_int N, ipl_int *piv)
{
    ipl_int i, j, k;
    for (k = 0; k < N; ++k) {
        ipl_int p = k;
        double big = fabs(A[k + k * N]);
        for (i = k + 1; i < N; ++i)
            if (fabs(A[i + k * N]) > big) big = fabs(A[i + k * N]), p = i;
        piv[k] = p;
        if (A[p + k * N] == 0.0) return 0;
        if (p != k) {
            for (j = 0; j < N; ++j) {
                double t = A[k + j * N];
                A[k + j * N] = A[p + j * N], A[p + j * N] = t;
            }
            double t = b[k];
            b[k] = b[p], b[p] = t;
        }
        double inv = 1.0 / A[k + k * N];
        for (i = k + 1; i < N; ++i) A[i + k * N] *= inv;
        for (j = k + 1; j < N; ++j) {
            double akj = A[k + j * N];
            if (akj != 0.0)
                for (i = k + 1; i < N; ++i) A[i + j * N] -= A[i + k * N] * akj;
        }
        for (i = k + 1; i < N; ++i) b[i] -= A[i + k * N] * b[k];
    }
    for (k = N - 1; k >= 0; --k) {
        double z = b[k];
        for (j = k + 1; j < N; ++j) z -= A[k + j * N] * b[j];
        b[k] = z / A[k + k * N];
    }
    return 1;
}

/* The largest alpha in (0, 1] with z + alpha dz >= (1 - tau) z (fraction to the boundary). */
static double max_step(const double *z, const double *dz, ipl_int len, double tau)
{
    double a = 1.0;
    for (ipl_int j = 0; j < len; ++j)
        if (dz[j] < 0) a = nmin(a, -tau * z[j] / dz[j]);
    return a;
}

/* The end point in CasADi's convention (polish.py's _result): x clipped to its bounds,
 * lam_[g; x] = E_y y - sum_j sgn_j v_j e_rows_j, and (at a KKT point) the fixed variables' lam_x. */
static int finish(const ipl_ctx *k, int code, const double *x, const double *y, const double *v,
                  const double *r_fixed, double err, ipl_int it, double *out)
{
    ipl_int nx = k->nx, ng = k->ng, i;
    double *xo = out, *lam_x = out + nx, *lam_g = out + 2 * nx;
    for (i = 0; i < nx; ++i) xo[i] = clip(x[i], k->lbx[i], k->ubx[i]);
    memset(lam_x, 0, (size_t)(nx + ng) * sizeof(double)); /* lam_x, lam_g contiguous: lam_[x; g] */
    for (i = 0; i < k->m; ++i) lam_g[k->eq[i]] += y[i];
    for (i = 0; i < k->mi; ++i) {
        ipl_int r = k->rows[i];
        double t = -k->sgn[i] * v[i];
        if (r < ng)
            lam_g[r] += t;
        else
            lam_x[r - ng] += t;
    }
    if (r_fixed)
        for (i = 0; i < k->nfix; ++i) lam_x[k->fx[i]] = -r_fixed[i];
    out[2 * nx + ng] = err;
    out[2 * nx + ng + 1] = (double)it;
    return code;
}

int uvms_ipl_solve(const ipl_int *dims, const double *data, const double *x0, const double *P, double tol,
                   double mu_init, ipl_int max_iter, double bound_push, double *out, double *w, ipl_int *iw)
{
    ipl_ctx k;
    ipl_int i, j, it;
    k.nx = dims[0], k.ng = dims[1], k.n = dims[2], k.m = dims[3], k.mi = dims[4], k.nfix = dims[5];
    const ipl_int nx = k.nx, n = k.n, m = k.m, mi = k.mi, nfix = k.nfix, N = n + m;
    k.N = N;
    k.fr = dims + 6, k.fx = k.fr + n, k.eq = k.fx + nfix, k.rows = k.eq + m;
    k.lbx = data, k.ubx = data + nx, k.bnd = data + 2 * nx, k.sgn = data + 2 * nx + mi, k.P = P;
    double *x = w, *dx = x + nx, *xt = dx + nx, *y = xt + nx, *v = y + m, *s = v + mi, *st = s + mi;
    double *ds = st + mi, *dv = ds + mi, *pk = dv + mi;
    double *M = pk, *rhs = M + N * N, *Kaug = rhs + N, *Jc = Kaug + n * n, *c = Jc + mi * n, *ceq = c + mi;
    double *r_d = ceq + m, *grad = r_d + n, *r_fixed = grad + n;
    double *A = pk + packed_size(n, m, mi, nfix), *L = A + N * N, *sol = L + n * n, *mer = sol + N;
    k.cw = mer + 2;
    ipl_int *piv = iw;
    k.ciw = iw + N;

    /* the start: clipped to the bounds, fixed variables at theirs, pushed off the bounds (IPOPT's bound_push) */
    for (i = 0; i < nx; ++i) x[i] = clip(x0[i], k.lbx[i], k.ubx[i]);
    for (i = 0; i < nfix; ++i) x[k.fx[i]] = k.lbx[k.fx[i]];
    for (j = 0; j < n; ++j) {
        ipl_int f = k.fr[j];
        double lo = k.lbx[f], hi = k.ubx[f], width = isfinite(hi - lo) ? hi - lo : INFINITY;
        if (isfinite(lo)) x[f] = nmax(x[f], lo + fmin(bound_push * fmax(1.0, fabs(lo)), 0.25 * width));
        if (isfinite(hi)) x[f] = nmin(x[f], hi - fmin(bound_push * fmax(1.0, fabs(hi)), 0.25 * width));
    }
    double mu = mu_init, err = INFINITY, theta_max = 0.0;
    int have_theta_max = 0;
    for (i = 0; i < m; ++i) y[i] = 0.0;
    if (eval_c(&k, x, c)) return finish(&k, IPL_NONFINITE, x, y, v, 0, INFINITY, 0, out);
    for (j = 0; j < mi; ++j) {
        s[j] = nmax(c[j], bound_push * fmax(1.0, fabs(k.bnd[j])));
        v[j] = mu / s[j];
    }

    for (it = 0; it <= max_iter; ++it) {
        if (eval_step(&k, x, y, v, s, mu, pk)) return finish(&k, IPL_NONFINITE, x, y, v, 0, INFINITY, it, out);
        for (i = 0; i < N * N; ++i)
            if (!isfinite(M[i])) return finish(&k, IPL_NONFINITE, x, y, v, 0, INFINITY, it, out);
        double sum_y = 0.0, sum_v = 0.0, e_d = 0.0, primal = 0.0, svmax = -INFINITY, svmu = 0.0;
        for (i = 0; i < m; ++i) sum_y += fabs(y[i]);
        for (j = 0; j < mi; ++j) sum_v += v[j];
        double s_d = fmax(100.0, (sum_y + sum_v) / (double)(m + mi)) / 100.0;
        for (i = 0; i < n; ++i) e_d = nmax(e_d, fabs(r_d[i]));
        e_d /= s_d;
        for (i = 0; i < m; ++i) primal = nmax(primal, fabs(ceq[i]));
        for (j = 0; j < mi; ++j) {
            primal = nmax(primal, fabs(c[j] - s[j]));
            svmax = nmax(svmax, s[j] * v[j]);
        }
        err = nmax(nmax(e_d, primal), svmax / s_d);
        if (err <= tol) return finish(&k, IPL_KKT, x, y, v, r_fixed, err, it, out);
        if (it == max_iter) break;
        double mu_was = mu;
        for (;;) { /* IPOPT's monotone barrier update */
            if (!(mu > tol / 10)) break;
            svmu = 0.0;
            for (j = 0; j < mi; ++j) svmu = nmax(svmu, fabs(s[j] * v[j] - mu));
            if (!(nmax(nmax(e_d, primal), svmu / s_d) <= 10 * mu)) break;
            mu = fmax(tol / 10, fmin(0.2 * mu, pow(mu, 1.5)));
        }
        if (mu != mu_was && eval_step(&k, x, y, v, s, mu, pk))
            return finish(&k, IPL_NONFINITE, x, y, v, 0, INFINITY, it, out);
        /* inertia: K + 1e4 Je^T Je positive definite, else IPOPT's delta I (1e-4, then x10 up to 1e8) */
        double delta = 0.0;
        if (!pos_def(Kaug, n, 0.0, L)) {
            delta = 1e-4;
            while (delta < 1e8 && !pos_def(Kaug, n, delta, L)) delta *= 10.0;
        }
        int solved = 0;
        for (int attempt = 0; attempt < 2 && !solved; ++attempt) {
            memcpy(A, M, (size_t)(N * N) * sizeof(double));
            for (i = 0; i < n; ++i) A[i + i * N] += delta;
            if (attempt) /* rank-deficient equalities: IPOPT's delta_c */
                for (i = n; i < N; ++i) A[i + i * N] -= 1e-8;
            memcpy(sol, rhs, (size_t)N * sizeof(double));
            solved = lu_solve(A, sol, N, piv);
        }
        if (!solved) return finish(&k, IPL_SINGULAR, x, y, v, 0, err, it, out);
        const double *dx_f = sol, *y_new = sol + n;
        for (j = 0; j < mi; ++j) {
            double t = 0.0;
            for (i = 0; i < n; ++i) t += Jc[j + i * mi] * dx_f[i];
            ds[j] = t + (c[j] - s[j]);
            dv[j] = (mu / s[j] - v[j]) - (v[j] / s[j]) * ds[j];
        }
        double tau = fmax(0.99, 1.0 - mu);
        double a_p = max_step(s, ds, mi, tau), a_d = max_step(v, dv, mi, tau);
        for (i = 0; i < nx; ++i) dx[i] = 0.0;
        for (i = 0; i < n; ++i) dx[k.fr[i]] = dx_f[i];
        if (eval_merit(&k, x, s, mu, mer)) return finish(&k, IPL_NONFINITE, x, y, v, 0, INFINITY, it, out);
        double phi0 = mer[0], theta0 = mer[1];
        if (!have_theta_max) theta_max = 1e4 * fmax(1.0, theta0), have_theta_max = 1;
        double gdx = 0.0, dss = 0.0;
        for (i = 0; i < n; ++i) gdx += grad[i] * dx_f[i];
        for (j = 0; j < mi; ++j) dss += ds[j] / s[j];
        double dphi = gdx - mu * dss; /* directional derivative of the barrier objective */
        double alpha = a_p;
        for (int t = 0; t < 10; ++t) { /* backtracking with the filter's acceptance test */
            for (i = 0; i < nx; ++i) xt[i] = x[i] + alpha * dx[i];
            for (j = 0; j < mi; ++j) st[j] = s[j] + alpha * ds[j];
            if (eval_merit(&k, xt, st, mu, mer)) return finish(&k, IPL_NONFINITE, x, y, v, 0, INFINITY, it, out);
            double phi = mer[0], theta = mer[1];
            if (theta <= theta_max) {
                if (dphi < 0 && alpha * pow(-dphi, 2.3) > pow(theta0, 1.1)) { /* switching: Armijo on phi */
                    if (phi <= phi0 + 1e-4 * alpha * dphi) break;
                } else if (theta <= (1 - 1e-5) * theta0 || phi <= phi0 - 1e-5 * theta0) {
                    break;
                }
            }
            alpha *= 0.5;
        }
        for (i = 0; i < nx; ++i) x[i] = x[i] + alpha * dx[i];
        for (j = 0; j < mi; ++j) s[j] = s[j] + alpha * ds[j];
        for (i = 0; i < m; ++i) y[i] = y[i] + alpha * (y_new[i] - y[i]);
        for (j = 0; j < mi; ++j) { /* IPOPT's kappa_Sigma safeguard */
            v[j] = v[j] + a_d * dv[j];
            v[j] = clip(v[j], mu / (1e10 * s[j]), 1e10 * mu / s[j]);
        }
    }
    return finish(&k, IPL_MAX_ITER, x, y, v, 0, err, max_iter, out);
}
