/* RODAS4 (Hairer & Wanner, Solving ODEs II, 1996): 6-stage, order-4, stiffly accurate,
 * L-stable linearly implicit Rosenbrock method with an embedded order-3 error estimate.
 * Stiff friction (eq 7 has slope 7e5 Ns/m at zero velocity) is integrated without
 * microsecond steps; step sizes are chosen by the error estimate. */
#ifndef ROSENBROCK_H
#define ROSENBROCK_H

#define ROS_MAX_N 8

typedef void (*RosRhs)(const void *ctx, double t, const double *y, double *f, double *J,
                       double *ft);

typedef struct {
    double rtol, atol;
    double h_max;          /* 0: no limit */
    long max_steps;        /* per call */
    long n_steps, n_rejected;
    /* n each, or NULL: set to the smallest and largest value of each state over [t0, t1],
     * the extrema of the cubic Hermite interpolant of (y, f) over every accepted step
     * (one more right-hand side at t1) */
    double *ext_min, *ext_max;
    /* with ext_min / ext_max and ros_integrate_sens, n x m each or NULL: the rows of the
     * sensitivities S (sens->dz layout) at those extrema, S linearly interpolated within
     * the step (by the envelope theorem the derivative of an interior extremum of z_i is
     * row i of S at its time) */
    double *ext_min_s, *ext_max_s;
} RosOptions;

/* Integrate y from t0 to t1 (t1 > t0). *h is the step size to try first and, on return,
 * the step size to continue with. Returns 0 on success, -1 when the step size underflows,
 * -2 when max_steps is exceeded, -3 for a singular iteration matrix, -4 non-finite state. */
int ros_integrate(RosRhs rhs, const void *ctx, int n, double *y, double t0, double t1,
                  double *h, RosOptions *opt);

/* ---- sensitivities: the variational equations integrated with the states ----
 * With parameters p (np of them, held constant), S = dz(t)/d(z0, p) (n x m, m = n + np,
 * row-major): S' = J(t, z) S + [0 | df/dp]. RODAS4 is applied to the augmented system
 * (z, S) with its block-lower-triangular Jacobian [[J, 0], [d(J~ S~)/dz, J]]
 * (J~ = [J | df/dp], S~ = [S; 0 I]): every stage reuses the LU of I/(h gamma) - J (for S
 * as the explicit inverse times the m columns). df/dp: central differences (RosParamRhs),
 * or (t / p) df/dt for a parameter that is a frequency (phase); dJ~/dz and dJ~/dt: forward
 * differences of J~.
 * The step size is chosen by the error of the states alone, so the states are computed
 * operation for operation as by ros_integrate (the same steps, the same values). */
#define ROS_MAX_P 2
#define ROS_MAX_M (ROS_MAX_N + ROS_MAX_P)

/* f(t, y) with parameter k displaced by side * dp[k] (side = +1 or -1) */
typedef void (*RosParamRhs)(const void *ctx, int k, int side, double t, const double *y,
                            double *f);

typedef struct {
    int np;                 /* parameters, <= ROS_MAX_P */
    RosParamRhs prhs;
    const double *dp;       /* np displacements of the central differences */
    /* np flags: parameter k enters f only through a phase p_k t (a forcing frequency),
     * so df/dp_k = (t / p_k) df/dt exactly, from the right-hand side's ft; p: the values */
    const int *phase;
    const double *p;
    const double *nominal;  /* n state scales (differences of J in z_k: 1e-7 max(|z_k|, nominal)) */
    /* n flags, NULL for all: J~ depends on z_k; a 0 promises dJ~/dz_k = 0 (the model's
     * equations, not a numerical finding), so that difference is not formed */
    const unsigned char *depends;
    double *dz;             /* S: n x m, updated in place */
    long n_evaluations;     /* right-hand side and Jacobian evaluations, accumulated */
} RosSensitivity;

/* ros_integrate for y and sens->dz together (return codes as ros_integrate; -4 also for a
 * non-finite S). */
int ros_integrate_sens(RosRhs rhs, const void *ctx, int n, double *y, double t0, double t1,
                       double *h, RosOptions *opt, RosSensitivity *sens);

#endif
