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
} RosOptions;

/* Integrate y from t0 to t1 (t1 > t0). *h is the step size to try first and, on return,
 * the step size to continue with. Returns 0 on success, -1 when the step size underflows,
 * -2 when max_steps is exceeded, -3 for a singular iteration matrix, -4 non-finite state. */
int ros_integrate(RosRhs rhs, const void *ctx, int n, double *y, double t0, double t1,
                  double *h, RosOptions *opt);

#endif
