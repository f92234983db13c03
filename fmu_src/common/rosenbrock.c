/* RODAS4 in the W-transformed form (stage increments K_i, no matrix products):
 *   G = I/(h*gamma) - J(t0, y0)
 *   Y_i = y0 + sum_j a_ij K_j,  G K_i = f(t0 + alpha_i h, Y_i) + sum_j (c_ij/h) K_j + h gamma_i f_t
 *   y1 = y0 + sum_j m_j K_j,    err = sum_j e_j K_j
 * Coefficients: Hairer & Wanner (1996), RODAS, in this transformed form. */
#include "rosenbrock.h"

#include <math.h>
#include <string.h>

#define S 6
static const double GAMMA = 0.25;
static const double ALPHA[S] = {0.0, 0.386, 0.210, 0.630, 1.0, 1.0};
static const double GAMMA_I[S] = {0.25, -0.1043, 0.1035, -0.0362, 0.0, 0.0};
/* strictly lower triangular, row-wise */
static const double A[S][S] = {
    {0, 0, 0, 0, 0, 0},
    {1.544, 0, 0, 0, 0, 0},
    {0.9466785280815826, 0.2557011698983284, 0, 0, 0, 0},
    {3.314825187068521, 2.896124015972201, 0.9986419139977817, 0, 0, 0},
    {1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 0, 0},
    {1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0, 0}};
static const double C[S][S] = {
    {0, 0, 0, 0, 0, 0},
    {-5.6688, 0, 0, 0, 0, 0},
    {-2.430093356833875, -0.2063599157091915, 0, 0, 0, 0},
    {-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0, 0, 0},
    {7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160, 0, 0},
    {8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136,
     -6.058818238834054, 0}};
static const double M[S] = {1.221224509226641, 6.019134481288629, 12.53708332932087,
                            -0.6878860361058950, 1.0, 1.0};
static const double E[S] = {0, 0, 0, 0, 0, 1.0};
#define ELO 4.0

/* The integrator and the variational step are compiled for the state counts of the models
 * (2, 4, 8: constant loop bounds, unrolled by the compiler; the same operations in the same
 * order, so bitwise the same results): their helpers are inlined into each instance. */
#if defined(__GNUC__)
#define ROS_INLINE inline __attribute__((always_inline))
#elif defined(_MSC_VER)
#define ROS_INLINE __forceinline
#else
#define ROS_INLINE inline
#endif

/* LU with partial pivoting, in place; returns -1 if singular. */
static ROS_INLINE int lu_factor(int n, double *a, int *piv) {
    for (int k = 0; k < n; k++) {
        int p = k;
        double best = fabs(a[k * n + k]);
        for (int i = k + 1; i < n; i++) {
            if (fabs(a[i * n + k]) > best) { best = fabs(a[i * n + k]); p = i; }
        }
        if (best == 0.0 || !isfinite(best)) return -1;
        piv[k] = p;
        if (p != k) {
            for (int j = 0; j < n; j++) {
                double t = a[k * n + j]; a[k * n + j] = a[p * n + j]; a[p * n + j] = t;
            }
        }
        for (int i = k + 1; i < n; i++) {
            double l = a[i * n + k] / a[k * n + k];
            a[i * n + k] = l;
            for (int j = k + 1; j < n; j++) a[i * n + j] -= l * a[k * n + j];
        }
    }
    return 0;
}

static ROS_INLINE void lu_solve(int n, const double *a, const int *piv, double *b) {
    for (int k = 0; k < n; k++)
        if (piv[k] != k) { double t = b[k]; b[k] = b[piv[k]]; b[piv[k]] = t; }
    for (int k = 0; k < n; k++)
        for (int i = k + 1; i < n; i++) b[i] -= a[i * n + k] * b[k];
    for (int k = n - 1; k >= 0; k--) {
        for (int j = k + 1; j < n; j++) b[k] -= a[k * n + j] * b[j];
        b[k] /= a[k * n + k];
    }
}

/* ---- sensitivities (rosenbrock.h) ---- */

typedef struct {
    RosRhs rhs;
    const void *ctx;
    int n, m;
    RosSensitivity *sens;
} SensCtx;

/* J~ = [df/dz | df/dp] (n x m) at (t, y), df/dp by forward differences (for the coupling
 * blocks, which are differences of J~ themselves: the same difference at both points) or
 * exactly, (t / p) df/dt, for a phase parameter */
static void jac_forward(const SensCtx *c, double t, const double *y, double *Jx) {
    const int n = c->n, m = c->m;
    double f[ROS_MAX_N], J[ROS_MAX_N * ROS_MAX_N], ft[ROS_MAX_N], fp[ROS_MAX_N];
    c->rhs(c->ctx, t, y, f, J, ft);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) Jx[i * m + j] = J[i * n + j];
    c->sens->n_evaluations++;
    for (int k = 0; k < c->sens->np; k++) {
        if (c->sens->phase[k]) {
            const double w = t / c->sens->p[k];
            for (int i = 0; i < n; i++) Jx[i * m + n + k] = w * ft[i];
            continue;
        }
        c->sens->prhs(c->ctx, k, 1, t, y, fp);
        for (int i = 0; i < n; i++) Jx[i * m + n + k] = (fp[i] - f[i]) / c->sens->dp[k];
        c->sens->n_evaluations++;
    }
}

/* J~ (n x m) from J (n x n), ft = df/dt and df/dp at (t, y): central differences or, for
 * a phase parameter, (t / p) ft; with f = f(t, y) and Jf not NULL also J~ as jac_forward
 * forms it into Jf */
static void jac_params(const SensCtx *c, double t, const double *y, const double *J,
                       const double *ft, const double *f, double *Jx, double *Jf) {
    const int n = c->n, m = c->m;
    double fp[ROS_MAX_N], fm[ROS_MAX_N];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) Jx[i * m + j] = J[i * n + j];
    if (Jf) memcpy(Jf, Jx, sizeof(double) * (size_t)(n * m));
    for (int k = 0; k < c->sens->np; k++) {
        if (c->sens->phase[k]) {
            const double w = t / c->sens->p[k];
            for (int i = 0; i < n; i++) Jx[i * m + n + k] = w * ft[i];
            if (Jf)
                for (int i = 0; i < n; i++) Jf[i * m + n + k] = Jx[i * m + n + k];
            continue;
        }
        c->sens->prhs(c->ctx, k, 1, t, y, fp);
        c->sens->prhs(c->ctx, k, -1, t, y, fm);
        const double d = 2.0 * c->sens->dp[k];
        for (int i = 0; i < n; i++) Jx[i * m + n + k] = (fp[i] - fm[i]) / d;
        if (Jf)
            for (int i = 0; i < n; i++) Jf[i * m + n + k] = (fp[i] - f[i]) / c->sens->dp[k];
        c->sens->n_evaluations += 2;
    }
}


/* y += a x (len entries) */
static ROS_INLINE void axpy(int len, double a, const double *x, double *y) {
    for (int i = 0; i < len; i++) y[i] += a * x[i];
}

/* out (n x m) = Jm (n x m) S~, S~ = [Sv; 0 I] (m x m), row by row */
static ROS_INLINE void times_ext(int n, int m, const double *Jm, const double *Sv,
                                  double *out) {
    for (int i = 0; i < n; i++) {
        double *row = out + i * m;
        for (int j = 0; j < m; j++) row[j] = j >= n ? Jm[i * m + j] : 0.0;
        for (int l = 0; l < n; l++) axpy(m, Jm[i * m + l], Sv + l * m, row);
    }
}

/* S += the RODAS4 step of the variational equations over [t, t + h] along the accepted
 * step of the states from y with stage points Ys (stage 0: y) and increments K */
static ROS_INLINE int sens_step_nm(const SensCtx *c, const int n, const int m, double t,
                                    double h, const double *y, const double *f,
                                    const double Ys[S][ROS_MAX_N], const double K[S][ROS_MAX_N],
                                    const double Jz[S][ROS_MAX_N * ROS_MAX_N],
                                    const double Fz[S][ROS_MAX_N]) {
    const int nm = n * m;
    double *Sm = c->sens->dz;
    double Jx[ROS_MAX_N * ROS_MAX_M], Js[ROS_MAX_N * ROS_MAX_M], Jd[ROS_MAX_N * ROS_MAX_M];
    double Jf[ROS_MAX_N * ROS_MAX_M];  /* J~ at (t, y) with forward differences in p */
    double G[ROS_MAX_N * ROS_MAX_N], Gi[ROS_MAX_N * ROS_MAX_N];
    double TS[ROS_MAX_N][ROS_MAX_N * ROS_MAX_M];  /* (dJ~/dz_k) S~ */
    double JtS[ROS_MAX_N * ROS_MAX_M];            /* (dJ~/dt) S~ */
    double KS[S][ROS_MAX_N * ROS_MAX_M], Ss[ROS_MAX_N * ROS_MAX_M], rS[ROS_MAX_N * ROS_MAX_M];
    int piv[ROS_MAX_N];
    jac_params(c, t, y, Jz[0], Fz[0], f, Jx, Jf);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) G[i * n + j] = -Jx[i * m + j];
    for (int i = 0; i < n; i++) G[i * n + i] += 1.0 / (h * GAMMA);
    if (lu_factor(n, G, piv) != 0) return -3;
    for (int j = 0; j < n; j++) {     /* G^-1, applied to the m columns of S at once */
        double e[ROS_MAX_N] = {0};
        e[j] = 1.0;
        lu_solve(n, G, piv, e);
        for (int i = 0; i < n; i++) Gi[i * n + j] = e[i];
    }
    /* coupling blocks of the augmented Jacobian: forward differences of J~ (df/dp forward
     * too; these blocks enter the iteration matrix only) */
    const unsigned char *dep = c->sens->depends;
    for (int k = 0; k < n; k++) {
        if (dep && !dep[k]) continue;
        double yk[ROS_MAX_N];
        memcpy(yk, y, sizeof(double) * (size_t)n);
        yk[k] += 1e-7 * fmax(fabs(y[k]), c->sens->nominal[k]);
        const double de = yk[k] - y[k];
        jac_forward(c, t, yk, Jd);
        for (int i = 0; i < nm; i++) Jd[i] = (Jd[i] - Jf[i]) / de;
        times_ext(n, m, Jd, Sm, TS[k]);
    }
    const double tau = 1e-7 * fmax(1.0, fabs(t));
    jac_forward(c, t + tau, y, Jd);
    const double dtau = (t + tau) - t;
    for (int i = 0; i < nm; i++) Jd[i] = (Jd[i] - Jf[i]) / dtau;
    times_ext(n, m, Jd, Sm, JtS);

    for (int s = 0; s < S; s++) {
        /* G KS_s = J~(Y_s) S~_s + sum_j (c_sj/h) KS_j + h gamma_s (dJ~/dt) S~
         *          + sum_k K_s[k] (dJ~/dz_k) S~,   S~_s = S~ + sum_j a_sj KS_j */
        const double *Jstage = Jx;
        if (s > 0) {
            jac_params(c, t + ALPHA[s] * h, Ys[s], Jz[s], Fz[s], NULL, Js, NULL);
            Jstage = Js;
        }
        memcpy(Ss, Sm, sizeof(double) * (size_t)nm);
        for (int j = 0; j < s; j++) axpy(nm, A[s][j], KS[j], Ss);
        times_ext(n, m, Jstage, Ss, rS);
        axpy(nm, h * GAMMA_I[s], JtS, rS);
        for (int j = 0; j < s; j++) axpy(nm, C[s][j] / h, KS[j], rS);
        for (int k = 0; k < n; k++)
            if (!dep || dep[k]) axpy(nm, K[s][k], TS[k], rS);
        for (int i = 0; i < n; i++) {
            double *row = KS[s] + i * m;
            for (int j = 0; j < m; j++) row[j] = 0.0;
            for (int l = 0; l < n; l++) axpy(m, Gi[i * n + l], rS + l * m, row);
        }
    }
    double Snew[ROS_MAX_N * ROS_MAX_M];
    memcpy(Snew, Sm, sizeof(double) * (size_t)nm);
    for (int s = 0; s < S; s++) axpy(nm, M[s], KS[s], Snew);
    for (int q = 0; q < nm; q++)
        if (!isfinite(Snew[q])) return -4;
    memcpy(Sm, Snew, sizeof(double) * (size_t)nm);
    return 0;
}

static int sens_step(const SensCtx *c, double t, double h, const double *y, const double *f,
                     const double Ys[S][ROS_MAX_N], const double K[S][ROS_MAX_N],
                     const double Jz[S][ROS_MAX_N * ROS_MAX_N], const double Fz[S][ROS_MAX_N]) {
#define SENS_CASE(N, MM) \
    case (N) * 16 + (MM): return sens_step_nm(c, N, MM, t, h, y, f, Ys, K, Jz, Fz)
    switch (c->n * 16 + c->m) {
#if defined(ROS_STATES)
        SENS_CASE(ROS_STATES, ROS_STATES); SENS_CASE(ROS_STATES, ROS_STATES + 1);
        SENS_CASE(ROS_STATES, ROS_STATES + 2);
#else
        SENS_CASE(2, 2); SENS_CASE(2, 3); SENS_CASE(2, 4);
        SENS_CASE(4, 4); SENS_CASE(4, 5); SENS_CASE(4, 6);
        SENS_CASE(8, 8); SENS_CASE(8, 9); SENS_CASE(8, 10);
#endif
        default: return sens_step_nm(c, c->n, c->m, t, h, y, f, Ys, K, Jz, Fz);
    }
#undef SENS_CASE
}

/* the stage loop of one step of size h from (t, y), f = f(t, y), ft = df/dt there, G
 * factored: K_s for s = 0..S-1; stage points into Ys[s] (Ys[0] left unset), with Jz and Fz
 * not NULL also J and df/dt at the stage points s > 0 */
static ROS_INLINE void ros_stages(RosRhs rhs, const void *ctx, int n, double t, double h,
                       const double *y, const double *f, const double *ft, const double *G,
                       const int *piv, double K[S][ROS_MAX_N], double Ys[S][ROS_MAX_N],
                       double Jz[S][ROS_MAX_N * ROS_MAX_N], double Fz[S][ROS_MAX_N]) {
    for (int s = 0; s < S; s++) {
        double fs[ROS_MAX_N];
        if (s == 0) {
            memcpy(fs, f, sizeof(double) * (size_t)n);
        } else {
            for (int i = 0; i < n; i++) {
                double acc = y[i];
                for (int j = 0; j < s; j++) acc += A[s][j] * K[j][i];
                Ys[s][i] = acc;
            }
            rhs(ctx, t + ALPHA[s] * h, Ys[s], fs, Jz ? Jz[s] : NULL, Fz ? Fz[s] : NULL);
        }
        for (int i = 0; i < n; i++) {
            double acc = fs[i] + h * GAMMA_I[s] * ft[i];
            for (int j = 0; j < s; j++) acc += (C[s][j] / h) * K[j][i];
            K[s][i] = acc;
        }
        lu_solve(n, G, piv, K[s]);
    }
}

/* ynew = y + sum_s m_s K_s; returns the RMS error norm of sum_s e_s K_s (1e10 if anything
 * is not finite) and sets *finite to whether ynew is */
static ROS_INLINE double ros_error(int n, const double *y, const double K[S][ROS_MAX_N],
                        const RosOptions *opt, double *ynew, int *finite) {
    double enorm = 0.0;
    *finite = 1;
    for (int i = 0; i < n; i++) {
        double acc = y[i], e = 0.0;
        for (int s = 0; s < S; s++) { acc += M[s] * K[s][i]; e += E[s] * K[s][i]; }
        ynew[i] = acc;
        if (!isfinite(acc)) *finite = 0;
        double sc = opt->atol + opt->rtol * fmax(fabs(y[i]), fabs(acc));
        enorm += (e / sc) * (e / sc);
    }
    enorm = sqrt(enorm / n);
    if (!*finite || !isfinite(enorm)) enorm = 1e10;
    return enorm;
}

/* row i of out (m columns) = S at theta in [0, 1] within the step, S linearly
 * interpolated between its values S0, S1 at the step's ends */
static ROS_INLINE void sens_row(int m, int i, double theta, const double *S0,
                                const double *S1, double *out) {
    for (int j = 0; j < m; j++)
        out[i * m + j] = (1.0 - theta) * S0[i * m + j] + theta * S1[i * m + j];
}

/* the extrema of each component of the cubic Hermite interpolant over a step of size h
 * from (y0, f0) to (y1, f1) into lo / hi; with lo_s / hi_s (n x m) also the sensitivity
 * rows at a new extremum, from S0 / S1 (n x m) at the step's ends */
static ROS_INLINE void hermite_extrema(int n, double h, const double *y0, const double *f0,
                                       const double *y1, const double *f1, double *lo,
                                       double *hi, int m, const double *S0,
                                       const double *S1, double *lo_s, double *hi_s) {
    for (int i = 0; i < n; i++) {
        /* p(th) = y0 + d0 th + b th^2 + c th^3 on [0, 1]; p' = d0 + 2 b th + 3 c th^2 */
        const double d0 = h * f0[i], d1 = h * f1[i], dy = y1[i] - y0[i];
        const double b = 3.0 * dy - 2.0 * d0 - d1, c = d0 + d1 - 2.0 * dy;
        double th[4] = {0.0, 1.0, 0.0, 0.0}, val[4] = {y0[i], y1[i], 0.0, 0.0};
        int nr = 2;
        const double qa = 3.0 * c, qb = 2.0 * b, qc = d0;
        double root[2];
        int nroot = 0;
        if (fabs(qa) <= 1e-12 * (fabs(qb) + fabs(qc))) {
            if (qb != 0.0) root[nroot++] = -qc / qb;
        } else {
            const double disc = qb * qb - 4.0 * qa * qc;
            if (disc >= 0.0) {
                const double q = -0.5 * (qb + copysign(sqrt(disc), qb));
                root[nroot++] = q / qa;
                if (q != 0.0) root[nroot++] = qc / q;
            }
        }
        for (int r = 0; r < nroot; r++) {
            const double x = root[r];
            if (!(x > 0.0 && x < 1.0)) continue;
            th[nr] = x;
            val[nr++] = y0[i] + x * (d0 + x * (b + x * c));
        }
        for (int r = 0; r < nr; r++) {
            if (val[r] < lo[i]) {
                lo[i] = val[r];
                if (lo_s) sens_row(m, i, th[r], S0, S1, lo_s);
            }
            if (val[r] > hi[i]) {
                hi[i] = val[r];
                if (hi_s) sens_row(m, i, th[r], S0, S1, hi_s);
            }
        }
    }
}

/* ros_integrate, and with c not NULL ros_integrate_sens: the states' arithmetic is the same
 * operation for operation either way; c adds one sens_step per accepted step */
static ROS_INLINE int ros_drive_n(RosRhs rhs, const void *ctx, const int n, double *y,
                                  double t0, double t1, double *h_io, RosOptions *opt,
                                  const SensCtx *c) {
    double f[ROS_MAX_N], J[ROS_MAX_N * ROS_MAX_N], ft[ROS_MAX_N], G[ROS_MAX_N * ROS_MAX_N];
    double K[S][ROS_MAX_N], Ys[S][ROS_MAX_N], ynew[ROS_MAX_N];
    double Jz[S][ROS_MAX_N * ROS_MAX_N];  /* J at the stage points (sensitivities only) */
    double Fz[S][ROS_MAX_N];              /* df/dt at the stage points (sensitivities only) */
    int piv[ROS_MAX_N];
    double t = t0;
    const double span = t1 - t0;
    double h = *h_io;
    if (!(h > 0.0) || !isfinite(h)) h = span * 1e-3;
    if (opt->h_max > 0.0 && h > opt->h_max) h = opt->h_max;
    long steps = 0;
    int reject_streak = 0;
    /* extrema: the last accepted step, interpolated once f at its end is known; with
     * sensitivities also S at the extrema (S_prev: S at the start of that step) */
    const int extrema = opt->ext_min != NULL && opt->ext_max != NULL;
    const int ext_sens = extrema && c != NULL && opt->ext_min_s != NULL &&
                         opt->ext_max_s != NULL;
    const int m = c ? c->m : 0;
    double y_prev[ROS_MAX_N], f_prev[ROS_MAX_N], h_prev = 0.0;
    double S_prev[ROS_MAX_N * ROS_MAX_M];
    int pending = 0;
    if (extrema)
        for (int i = 0; i < n; i++) opt->ext_min[i] = opt->ext_max[i] = y[i];
    if (ext_sens) {
        memcpy(opt->ext_min_s, c->sens->dz, sizeof(double) * (size_t)(n * m));
        memcpy(opt->ext_max_s, c->sens->dz, sizeof(double) * (size_t)(n * m));
    }

    while (t < t1) {
        /* end exactly on t1; stretch by up to 10 % rather than leave a sliver */
        double h_try = h;
        int last = 0;
        if (t + 1.1 * h_try >= t1) { h_try = t1 - t; last = 1; }
        if (h_try <= 1e-14 * fmax(1.0, fabs(t))) return -1;
        if (++steps > opt->max_steps) return -2;

        rhs(ctx, t, y, f, J, ft);
        if (pending) {
            hermite_extrema(n, h_prev, y_prev, f_prev, y, f, opt->ext_min, opt->ext_max, m,
                            S_prev, ext_sens ? c->sens->dz : NULL,
                            ext_sens ? opt->ext_min_s : NULL,
                            ext_sens ? opt->ext_max_s : NULL);
            pending = 0;
        }
        for (int i = 0; i < n * n; i++) G[i] = -J[i];
        for (int i = 0; i < n; i++) G[i * n + i] += 1.0 / (h_try * GAMMA);
        if (lu_factor(n, G, piv) != 0) return -3;

        if (c) {
            memcpy(Ys[0], y, sizeof(double) * (size_t)n);
            memcpy(Jz[0], J, sizeof(double) * (size_t)(n * n));
            memcpy(Fz[0], ft, sizeof(double) * (size_t)n);
        }
        ros_stages(rhs, ctx, n, t, h_try, y, f, ft, G, piv, K, Ys, c ? Jz : NULL,
                   c ? Fz : NULL);
        int finite;
        const double enorm = ros_error(n, y, (const double (*)[ROS_MAX_N])K, opt, ynew, &finite);

        double fac = 0.9 * pow(fmax(enorm, 1e-12), -1.0 / ELO);
        if (enorm <= 1.0) {
            if (ext_sens) memcpy(S_prev, c->sens->dz, sizeof(double) * (size_t)(n * m));
            if (c) {
                const int rc = sens_step(c, t, h_try, y, f, (const double (*)[ROS_MAX_N])Ys,
                                         (const double (*)[ROS_MAX_N])K,
                                         (const double (*)[ROS_MAX_N * ROS_MAX_N])Jz,
                                         (const double (*)[ROS_MAX_N])Fz);
                if (rc != 0) return rc;
            }
            if (extrema) {
                memcpy(y_prev, y, sizeof(double) * (size_t)n);
                memcpy(f_prev, f, sizeof(double) * (size_t)n);
                h_prev = h_try;
                pending = 1;
            }
            memcpy(y, ynew, sizeof(double) * (size_t)n);
            t = last ? t1 : t + h_try;
            opt->n_steps++;
            reject_streak = 0;
            double grow = fmin(6.0, fmax(0.2, fac));
            /* keep the unclipped step for the next call when the last step was clipped */
            if (!(last && h_try < h)) h = h_try * grow;
        } else {
            opt->n_rejected++;
            reject_streak++;
            h = h_try * fmin(1.0, fmax(0.1, fac));
            if (reject_streak > 50 && !finite) return -4;
        }
        if (opt->h_max > 0.0 && h > opt->h_max) h = opt->h_max;
    }
    if (pending) {
        rhs(ctx, t, y, f, NULL, NULL);
        hermite_extrema(n, h_prev, y_prev, f_prev, y, f, opt->ext_min, opt->ext_max, m,
                        S_prev, ext_sens ? c->sens->dz : NULL,
                        ext_sens ? opt->ext_min_s : NULL, ext_sens ? opt->ext_max_s : NULL);
    }
    *h_io = h;
    return 0;
}

/* ros_drive_n with n a compile-time constant for the common state counts: the loops unroll.
 * A build for one model defines ROS_STATES (its state count) and compiles only that one;
 * without it (the shipped sources) 2, 4 and 8 are specialised. Any other n takes the generic
 * path, with the same arithmetic. */
static int ros_drive(RosRhs rhs, const void *ctx, int n, double *y, double t0, double t1,
                     double *h_io, RosOptions *opt, const SensCtx *c) {
    switch (n) {
#if defined(ROS_STATES)
    case ROS_STATES: return ros_drive_n(rhs, ctx, ROS_STATES, y, t0, t1, h_io, opt, c);
#else
    case 2: return ros_drive_n(rhs, ctx, 2, y, t0, t1, h_io, opt, c);
    case 4: return ros_drive_n(rhs, ctx, 4, y, t0, t1, h_io, opt, c);
    case 8: return ros_drive_n(rhs, ctx, 8, y, t0, t1, h_io, opt, c);
#endif
    default: return ros_drive_n(rhs, ctx, n, y, t0, t1, h_io, opt, c);
    }
}

int ros_integrate(RosRhs rhs, const void *ctx, int n, double *y, double t0, double t1,
                  double *h_io, RosOptions *opt) {
    return ros_drive(rhs, ctx, n, y, t0, t1, h_io, opt, NULL);
}

int ros_integrate_sens(RosRhs rhs, const void *ctx, int n, double *y, double t0, double t1,
                       double *h_io, RosOptions *opt, RosSensitivity *sens) {
    SensCtx c = {rhs, ctx, n, n + sens->np, sens};
    return ros_drive(rhs, ctx, n, y, t0, t1, h_io, opt, &c);
}
