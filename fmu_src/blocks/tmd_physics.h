/* Physics of the TMD with the CVT inerter (paper Sec 3, eqs 2-13), as pure functions of
 * plain parameters. Used by the TMDCVT, CoupledRig and RigEffects models; written once. */
#ifndef TMD_PHYSICS_H
#define TMD_PHYSICS_H

#include <stddef.h>

typedef struct {
    double m, k;                  /* TMD mass, spring stiffness */
    int damping_model;            /* 0 fitted c_const + c_I I, 1 detailed eq 11 */
    double c_const, c_I;          /* fitted damping (eq 11, right) */
    double c_m, c_1, c_2;         /* detailed damping (eq 11, left) */
    double d, sigma;              /* dry friction amplitude and sharpness (eq 7) */
    double d_p, I_1, I_2;         /* pinion diameter, shaft inertias (eq 10) */
    double r_min, r_max;          /* CVT ratio range */
    int momentum_consistent;      /* ratio changes keep the generalized momentum */
} TmdParams;

/* Works for any generated ModelVariables struct that carries the TMD parameters. */
#define TMD_PARAMS(V)                                                                  \
    ((TmdParams){.m = (V)->tmd_mass, .k = (V)->tmd_stiffness,                          \
                 .damping_model = (V)->damping_model, .c_const = (V)->c_const,         \
                 .c_I = (V)->c_I, .c_m = (V)->c_m, .c_1 = (V)->c_1, .c_2 = (V)->c_2,   \
                 .d = (V)->friction_force, .sigma = (V)->friction_sharpness,           \
                 .d_p = (V)->pinion_diameter, .I_1 = (V)->inertia_drive,               \
                 .I_2 = (V)->inertia_driven, .r_min = (V)->cvt_ratio_min,              \
                 .r_max = (V)->cvt_ratio_max,                                          \
                 .momentum_consistent = (V)->momentum_consistent})

/* Name of the first invalid parameter (and why, into `why`), or NULL. */
const char *tmd_invalid_parameter(const TmdParams *p, char *why, size_t n);

/* r clamped to [r_min, r_max] (a physical CVT saturates). */
double tmd_clamp_ratio(const TmdParams *p, double r);

typedef struct {
    double I, c;          /* inertance (eq 10), viscous damping (eq 11) */
    double dI_dr, dc_dr;  /* zero when r is outside the range (clamped) */
} TmdRatio;

TmdRatio tmd_ratio_terms(const TmdParams *p, double r);

/* Eqs 10-11 split over the bodies of the drivetrain, for a model that gives the shafts their
 * own degrees of freedom (rack-equivalent units; r clamped as in tmd_ratio_terms):
 * I_a = I_1/d_p^2 (pinion + drive shaft), I_b = r^2 I_2/d_p^2 (driven shaft + flywheel),
 * and the damping on u, on the drive side and on the driven side (fitted model: c_const,
 * c_I I_a, c_I I_b; detailed: c_m, c_1/d_p^2, r^2 c_2/d_p^2). I_a + I_b and
 * c_u + c_a + c_b are tmd_ratio_terms' I and c (up to rounding). */
typedef struct {
    double I_a, I_b;
    double c_u, c_a, c_b;
} TmdSplit;

TmdSplit tmd_split_terms(const TmdParams *p, double r);

/* Dry friction on the TMD, d (2/pi) atan(sigma w) at relative velocity w (eq 7; odd in
 * x' - y'), and its derivative into dF_dw. */
double tmd_friction(const TmdParams *p, double w, double *dF_dw);

/* The TMD is linear in the acceleration a of its attachment point:
 *   u''  = W0 + W1 a        (eq 13 in u = y - x)
 *   F    = F0 + F1 a        force on the structure, F = -m y'' (eq 12 with eq 13)
 * with partial derivatives for Jacobians and the coupled (algebraic-loop) solve. */
typedef struct {
    TmdRatio rt;
    double W0, W1, F0, F1;
    double dW0_du, dW0_dw, dW0_dr, dW1_dr;
    double dF0_du, dF0_dw, dF0_dr, dF1_dr;
} TmdEval;

void tmd_eval(const TmdParams *p, double r, double u, double w, TmdEval *e);

/* A ratio change from r_old to r_new keeps the generalized momenta of
 * T = 1/2 M_base v^2 + 1/2 m (v + w)^2 + 1/2 I(r) w^2 continuous (Lagrange, d/dt(I u')).
 * M_base = INFINITY: the base velocity v is prescribed and unchanged. */
void tmd_ratio_jump(const TmdParams *p, double r_old, double r_new, double M_base, double *v,
                    double *w);

#endif
