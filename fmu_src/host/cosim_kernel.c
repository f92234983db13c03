/* Macro-step loop of the co-simulation master (pyfmu_wrapper.master.CoSimPair) at a
 * constant CVT ratio, in C: the same arithmetic in the same order as the Python loop, so the
 * two give bitwise the same trajectories (compiled with -ffp-contract=off), at ~1/8 of its
 * cost per macro step (the Python loop spends ~13 us per step on interpreter and ctypes
 * overhead, the two FMUs' doSteps ~1-2 us).
 *
 * This is host code, not an FMU: it drives two FMI 2.0 Co-Simulation instances through the
 * function pointers the importer (fmpy) resolved from their shared libraries, and owns no
 * memory and no global state. Every FMI call's status is checked; on a status worse than
 * fmi2Warning the loop stops, the state written back is that of the last completed macro step
 * and the failed call is reported (cosim_error) for the caller's error message.
 *
 * Schemes (docs/cosimulation.md): Jacobi, Gauss-Seidel, iterative (waveform iteration from
 * saved FMU states); friction reversals redone in sub-steps; the coupling loop solved in
 * closed form with the feed-through gains Js = da/dF (structure) and Jt = dF/da (TMD). */

#include <math.h>
#include <stddef.h>
#include <stdint.h>

typedef int (*do_step_fn)(void *c, double t, double h, int no_set_prior);
typedef int (*set_real_fn)(void *c, const unsigned int *vr, size_t n, const double *v);
typedef int (*get_real_fn)(void *c, const unsigned int *vr, size_t n, double *v);
typedef int (*set_der_fn)(void *c, const unsigned int *vr, size_t n, const int *order,
                          const double *v);
typedef int (*get_state_fn)(void *c, void **state);
typedef int (*set_state_fn)(void *c, void *state);

#if defined(_WIN32)
#define KERNEL_API __declspec(dllexport)
#else
#define KERNEL_API __attribute__((visibility("default")))
#endif

/* One FMU instance as the master sees it. out: the output values read at a communication
 * point (fmi2GetReal of out_vr); in_val: the value of its one coupling input; state: the
 * saved FMU state (fmi2GetFMUstate reuses it). All pointers belong to the caller. */
typedef struct {
    void *component;
    do_step_fn do_step;
    set_real_fn set_real;
    get_real_fn get_real;
    set_der_fn set_der;
    get_state_fn get_state;
    set_state_fn set_state;
    const unsigned int *out_vr;
    size_t n_out;
    double *out;
    unsigned int in_vr;
    double *in_val;
    void **state;
} cosim_fmu;

/* switching = switching * SWITCH_MUL + 2 (n + 1) + restarted, for every step n that was refined
 * or restarted the history (unsigned 64-bit arithmetic, as in master.CoSimPair) */
#define SWITCH_MUL UINT64_C(1000003)

enum { SCHEME_JACOBI = 0, SCHEME_GAUSS_SEIDEL = 1, SCHEME_ITERATIVE = 2 };
enum { CALL_DO_STEP = 1, CALL_SET_REAL, CALL_GET_REAL, CALL_SET_DER, CALL_GET_STATE,
       CALL_SET_STATE };

/* The loop's settings and its state between calls (read and written by the caller). */
typedef struct {
    /* settings */
    double t0, h;        /* communication points t0 + n h */
    int scheme;          /* SCHEME_* */
    int p_max;           /* input polynomial order (extrapolation) */
    int refine;          /* sub-steps at a friction reversal (1: none) */
    int restart;         /* restart the input history after a reversal */
    double Js, Jt;       /* feed-through gains */
    double M;            /* structure mass 1/Js: residual weight of the iterative scheme */
    double tol;          /* iterative: tolerance on |dF| + M |da| [N] */
    int max_iter;        /* iterative: passes per step */
    double relaxation;   /* iterative: relaxation of the end-point guess */
    int s_a, t_F, t_w;   /* indices in the out arrays: a, relative_force, relative_velocity */
    int s_x, s_v, t_u, t_ratio; /* ... x, v, relative_displacement, applied_cvt_ratio */
    /* state */
    long n;              /* communication point index of the last completed step */
    double ha[3], hF[3]; /* consistent a, F at t_{n-2}, t_{n-1}, t_n */
    int nhist;           /* usable past points beyond the current one */
    double w;            /* relative velocity at t_n */
    double a, F;         /* consistent coupling values at t_n */
    /* counters (added to) */
    long fmu_steps, refined_steps, iterations, max_iterations, not_converged;
    double max_step_residual;
    /* which steps were refined and after which the input history restarted: the discrete
     * choices that make the macro-step map piecewise smooth (SWITCH_* below) */
    uint64_t switching;
    /* the failed call, when the return value is nonzero */
    int err_fmu;         /* 0 structure, 1 TMD */
    int err_call;        /* CALL_* */
    int err_status;
    double err_t, err_h;
} cosim_loop;

#define CHECK(k, which, call, rc, t, h)                                                   \
    do {                                                                                  \
        int rc_ = (rc);                                                                   \
        if (rc_ > 1) {                                                                    \
            (k)->err_fmu = (which);                                                       \
            (k)->err_call = (call);                                                       \
            (k)->err_status = rc_;                                                        \
            (k)->err_t = (t);                                                             \
            (k)->err_h = (h);                                                             \
            return 1;                                                                     \
        }                                                                                 \
    } while (0)

static int read_out(cosim_loop *k, const cosim_fmu *f, int which) {
    CHECK(k, which, CALL_GET_REAL, f->get_real(f->component, f->out_vr, f->n_out, f->out),
          0.0, 0.0);
    return 0;
}

static int set_input(cosim_loop *k, const cosim_fmu *f, int which, double value) {
    f->in_val[0] = value;
    CHECK(k, which, CALL_SET_REAL, f->set_real(f->component, &f->in_vr, 1, f->in_val), 0.0,
          0.0);
    return 0;
}

/* Setting the input value clears its derivatives in the FMU: zeros need no call. */
static int set_derivatives(cosim_loop *k, const cosim_fmu *f, int which, double d1,
                           double d2) {
    if (d1 == 0.0 && d2 == 0.0) return 0;
    const unsigned int vr[2] = {f->in_vr, f->in_vr};
    const int order[2] = {1, 2};
    const double v[2] = {d1, d2};
    CHECK(k, which, CALL_SET_DER, f->set_der(f->component, vr, 2, order, v), 0.0, 0.0);
    return 0;
}

static int do_step(cosim_loop *k, const cosim_fmu *f, int which, double t, double h) {
    CHECK(k, which, CALL_DO_STEP, f->do_step(f->component, t, h, 0), t, h);
    return 0;
}

static int save(cosim_loop *k, const cosim_fmu *f, int which) {
    CHECK(k, which, CALL_GET_STATE, f->get_state(f->component, f->state), 0.0, 0.0);
    return 0;
}

static int restore(cosim_loop *k, const cosim_fmu *f, int which) {
    CHECK(k, which, CALL_SET_STATE, f->set_state(f->component, *f->state), 0.0, 0.0);
    return 0;
}

/* Slope and curvature at t_n of the polynomial through the last p + 1 points. */
static void extrapolate(const double hist[3], int p, double h, double *d1, double *d2) {
    if (p <= 0) {
        *d1 = 0.0;
        *d2 = 0.0;
        return;
    }
    const double v2 = hist[0], v1 = hist[1], v0 = hist[2];
    if (p == 1) {
        *d1 = (v0 - v1) / h;
        *d2 = 0.0;
        return;
    }
    *d1 = (3.0 * v0 - 4.0 * v1 + v2) / (2.0 * h);
    *d2 = (v0 - 2.0 * v1 + v2) / (h * h);
}

/* Slope and curvature at t_n of the polynomial through (t_{n-1},) t_n and t_{n+1}. */
static void interpolate(const double hist[3], double end, int p, double h, double *d1,
                        double *d2) {
    const double v1 = hist[1], v0 = hist[2];
    if (p <= 1) {
        *d1 = (end - v0) / h;
        *d2 = 0.0;
        return;
    }
    *d1 = (end - v1) / (2.0 * h);
    *d2 = (end - 2.0 * v0 + v1) / (h * h);
}

static void loop_solve(const cosim_loop *k, double a_s, double F_t, double a_in, double F_in,
                       double *a, double *F) {
    const double Js = k->Js, Jt = k->Jt;
    *a = (a_s + Js * (F_t - Jt * a_in - F_in)) / (1.0 - Js * Jt);
    *F = F_t + Jt * (*a - a_in);
}

static int step_jacobi(cosim_loop *k, const cosim_fmu *s, const cosim_fmu *t, double tn,
                       double hs, const double ha[3], const double hF[3], int p) {
    double d1, d2;
    extrapolate(hF, p, hs, &d1, &d2);
    if (set_derivatives(k, s, 0, d1, d2)) return 1;
    extrapolate(ha, p, hs, &d1, &d2);
    if (set_derivatives(k, t, 1, d1, d2)) return 1;
    if (do_step(k, s, 0, tn, hs) || do_step(k, t, 1, tn, hs)) return 1;
    k->fmu_steps += 2;
    return 0;
}

static int step_gs(cosim_loop *k, const cosim_fmu *s, const cosim_fmu *t, double tn,
                   double hs, const double ha[3], const double hF[3], int p) {
    double d1, d2, e1, e2;
    extrapolate(hF, p, hs, &d1, &d2);
    if (set_derivatives(k, s, 0, d1, d2) || do_step(k, s, 0, tn, hs) || read_out(k, s, 0))
        return 1;
    const double F_pred = hF[2] + d1 * hs + 0.5 * d2 * hs * hs;
    const double a_end = s->out[k->s_a] + k->Js * (F_pred - s->in_val[0]);
    interpolate(ha, a_end, p > 1 ? p : 1, hs, &e1, &e2);
    if (set_derivatives(k, t, 1, e1, e2) || do_step(k, t, 1, tn, hs)) return 1;
    k->fmu_steps += 2;
    return 0;
}

static int step_iterative(cosim_loop *k, const cosim_fmu *s, const cosim_fmu *t, double tn,
                          double hs, const double ha[3], const double hF[3], int p) {
    if (save(k, s, 0) || save(k, t, 1)) return 1;
    double da1, da2, dF1, dF2, d1, d2;
    extrapolate(ha, p, hs, &da1, &da2);
    extrapolate(hF, p, hs, &dF1, &dF2);
    double a_g = ha[2] + da1 * hs + 0.5 * da2 * hs * hs;
    double F_g = hF[2] + dF1 * hs + 0.5 * dF2 * hs * hs;
    const int pi = p > 1 ? p : 1;
    const double a_in = t->in_val[0], F_in = s->in_val[0];
    double res = HUGE_VAL;
    int it;
    int converged = 0;
    for (it = 1; it <= k->max_iter; it++) {
        if (it > 1 && (restore(k, s, 0) || restore(k, t, 1))) return 1;
        interpolate(hF, F_g, pi, hs, &d1, &d2);
        if (set_derivatives(k, s, 0, d1, d2)) return 1;
        interpolate(ha, a_g, pi, hs, &d1, &d2);
        if (set_derivatives(k, t, 1, d1, d2)) return 1;
        if (do_step(k, s, 0, tn, hs) || do_step(k, t, 1, tn, hs)) return 1;
        if (read_out(k, s, 0) || read_out(k, t, 1)) return 1;
        double a, F;
        loop_solve(k, s->out[k->s_a], t->out[k->t_F], a_in, F_in, &a, &F);
        res = fabs(F - F_g) + k->M * fabs(a - a_g);
        if (res <= k->tol) {
            converged = 1;
            break;
        }
        a_g += k->relaxation * (a - a_g);
        F_g += k->relaxation * (F - F_g);
    }
    if (!converged) {
        k->not_converged += 1;
        it = k->max_iter;
    }
    k->iterations += it;
    if (it > k->max_iterations) k->max_iterations = it;
    k->fmu_steps += 2L * it;
    if (res > k->max_step_residual) k->max_step_residual = res;
    return 0;
}

/* One (sub-)step of the scheme from tn over hs with history ha/hF, then the loop solve at
 * tn + hs and the consistent inputs set; (a, F) out. */
static int advance(cosim_loop *k, const cosim_fmu *s, const cosim_fmu *t, double tn,
                   double hs, const double ha[3], const double hF[3], int p, double *a,
                   double *F) {
    int rc;
    if (k->scheme == SCHEME_JACOBI)
        rc = step_jacobi(k, s, t, tn, hs, ha, hF, p);
    else if (k->scheme == SCHEME_GAUSS_SEIDEL)
        rc = step_gs(k, s, t, tn, hs, ha, hF, p);
    else
        rc = step_iterative(k, s, t, tn, hs, ha, hF, p);
    if (rc || read_out(k, s, 0) || read_out(k, t, 1)) return 1;
    loop_solve(k, s->out[k->s_a], t->out[k->t_F], t->in_val[0], s->in_val[0], a, F);
    if (set_input(k, s, 0, *F) || set_input(k, t, 1, *a)) return 1;
    return 0;
}

/* A relative-velocity reversal inside step n: back to the saved states, the step redone as
 * ``refine`` sub-steps on the grid t0 + (n refine + j) h / refine. */
static int refined_step(cosim_loop *k, const cosim_fmu *s, const cosim_fmu *t, long n,
                        double *a, double *F) {
    if (restore(k, s, 0) || restore(k, t, 1)) return 1;
    const long m = k->refine;
    const double hs = k->h / (double)m;
    double sa[3] = {k->ha[2], k->ha[2], k->ha[2]};
    double sF[3] = {k->hF[2], k->hF[2], k->hF[2]};
    for (long j = 0; j < m; j++) {
        if (advance(k, s, t, k->t0 + (double)(n * m + j) * hs, hs, sa, sF, j < 1 ? (int)j : 1,
                    a, F))
            return 1;
        sa[1] = sa[2];
        sa[2] = *a;
        sF[1] = sF[2];
        sF[2] = *F;
    }
    k->refined_steps += 1;
    return 0;
}

/* Macro steps n_start .. n_end - 1. Every record_every-th point (counted from n = 0) goes
 * into rec (rows of 8: time, x, v, a, relative_displacement, relative_velocity, F,
 * applied_cvt_ratio) from row *row, which is advanced. Returns 0, or 1 with cosim_loop.err_*
 * set (the state is that of the last completed step). */
KERNEL_API int cosim_run(const cosim_fmu *s, const cosim_fmu *t, cosim_loop *k, long n_start,
                         long n_end, long record_every, double *rec, long *row) {
    if (!s || !t || !k || !row || record_every < 1) return 2;
    const int refine = k->refine > 1;
    const int keep = refine && k->scheme != SCHEME_ITERATIVE;
    for (long n = n_start; n < n_end; n++) {
        const double w_n = k->w;
        if (keep && (save(k, s, 0) || save(k, t, 1))) return 1;
        double a, F;
        const int p = k->p_max < k->nhist ? k->p_max : k->nhist;
        if (advance(k, s, t, k->t0 + (double)n * k->h, k->h, k->ha, k->hF, p, &a, &F))
            return 1;
        const int refined = refine && w_n * t->out[k->t_w] <= 0.0;
        if (refined && refined_step(k, s, t, n, &a, &F)) return 1;
        k->n = n + 1;
        k->a = a;
        k->F = F;
        k->ha[0] = k->ha[1];
        k->ha[1] = k->ha[2];
        k->ha[2] = a;
        k->hF[0] = k->hF[1];
        k->hF[1] = k->hF[2];
        k->hF[2] = F;
        const double w = t->out[k->t_w];
        const int restarted = k->restart && w * k->w <= 0.0;
        if (restarted)
            k->nhist = 0;
        else
            k->nhist = k->nhist + 1 < 2 ? k->nhist + 1 : 2;
        if (refined || restarted)
            k->switching = k->switching * SWITCH_MUL + 2u * (uint64_t)(n + 1) +
                           (uint64_t)restarted;
        k->w = w;
        if ((n + 1) % record_every == 0) {
            if (!rec) return 2;
            double *r = rec + 8 * (*row);
            r[0] = k->t0 + (double)(n + 1) * k->h;
            r[1] = s->out[k->s_x];
            r[2] = s->out[k->s_v];
            r[3] = a;
            r[4] = t->out[k->t_u];
            r[5] = t->out[k->t_w];
            r[6] = F;
            r[7] = t->out[k->t_ratio];
            *row += 1;
        }
    }
    return 0;
}
