/* Opt-in effects for the sim-to-real gap diagnosis (docs/diagnosis.md), as pure functions
 * of plain parameters. Composed by fmu_src/rig_effects/model.c with the blocks tmd_physics
 * (eqs 10-13) and structure_physics (eq 14). Every effect is off at its default parameter
 * value and then adds an exact zero, so the nominal arithmetic is CoupledRig's. Each effect
 * has one magnitude and shape parameters that select its law (its family); every shape
 * parameter defaults to the simplest law, whose arithmetic is then performed exactly. */
#ifndef RIG_EFFECTS_PHYSICS_H
#define RIG_EFFECTS_PHYSICS_H

#include <stddef.h>

typedef struct {
    int tmd_attached;         /* 0: no TMD (eq 14 alone), its states relax to zero */
    double b;                 /* backlash half gap [m]; 0 = rigid rack-and-pinion */
    double k_c, c_c, eps;     /* contact stiffness [N/m], damping [N s/m], smoothing [m] */
    double e_rest;            /* coefficient of restitution; 0 = c_c applies, (0, 1] sets c_c */
    double omega_b;           /* belt mode frequency sqrt(k_t / I_2) at r = 1 [rad/s]; 0 = rigid */
    double alpha;             /* belt ratio exponent: k_b = (I_2/d_p^2) omega_b^2 r^alpha */
    double zeta_b;            /* belt damping ratio of the driven shaft's belt mode [-] */
    double F_s, v_s;          /* support dry friction [N], regularising velocity [m/s] */
    double c_s;               /* support viscous friction [N s/m] */
    double st_ratio, v_st;    /* Stribeck: F_static / F_s [-] and its velocity [m/s] */
    double h2, h3, k;         /* spring terms k u (1 + h2 u/U_REF + h3 (u/U_REF)^2); TMD k */
    double delta, beta;       /* true ratio r_set (1 + delta) + beta */
} EffectParams;

#define EFFECT_PARAMS(V)                                                               \
    ((EffectParams){.tmd_attached = (V)->tmd_attached, .b = (V)->backlash_half_gap,    \
                    .k_c = (V)->backlash_contact_stiffness,                            \
                    .c_c = (V)->backlash_contact_damping, .eps = (V)->backlash_smoothing, \
                    .e_rest = (V)->backlash_restitution,                               \
                    .omega_b = (V)->belt_mode_frequency,                               \
                    .alpha = (V)->belt_ratio_exponent,                                 \
                    .zeta_b = (V)->belt_damping_ratio,                                 \
                    .F_s = (V)->support_friction_force,                                \
                    .v_s = (V)->support_friction_velocity,                             \
                    .c_s = (V)->support_friction_viscous,                              \
                    .st_ratio = (V)->support_friction_static_ratio,                    \
                    .v_st = (V)->support_friction_stribeck_velocity,                   \
                    .h2 = (V)->tmd_spring_quadratic, .h3 = (V)->tmd_spring_hardening,  \
                    .k = (V)->tmd_stiffness, .delta = (V)->ratio_offset,               \
                    .beta = (V)->ratio_bias})

#define U_REF 0.01 /* [m] reference travel of the spring terms */
#define U_ADM 0.4 /* [m] TMD travel over which the spring law must keep a positive stiffness */

/* Name of the first invalid effect parameter (and why, into `why`), or NULL. */
const char *effects_invalid_parameter(const EffectParams *p, char *why, size_t n);

/* The true CVT ratio r_set (1 + delta) + beta (the set ratio clamped by the caller). */
double effects_true_ratio(const EffectParams *p, double r_set);

/* Smooth dead-zone contact of the backlash: relative rack-minus-pinion travel s and its
 * rate sd, contact damping c_c (backlash_contact_damping or backlash_damping_of_restitution).
 * Returns the force on the pinion; partials into dF_ds, dF_dsd. */
double backlash_contact(const EffectParams *p, double c_c, double s, double sd, double *dF_ds,
                        double *dF_dsd);

/* The contact damping of a linear spring-dashpot impact of stiffness k_c and effective
 * mass m_eff whose coefficient of restitution is e in (0, 1]:
 * c_c = 2 zeta sqrt(k_c m_eff), zeta = -ln e / sqrt(pi^2 + ln^2 e). */
double backlash_damping_of_restitution(double e, double k_c, double m_eff);

/* Support friction force on the main mass (opposes v), with dF/dv:
 * (2/pi) atan(v/v_s) [F_s + (F_st - F_s) exp(-(v/v_st)^2)] + c_s v. */
double support_friction(const EffectParams *p, double v, double *dF_dv);

/* The spring force beyond the linear k u, k u (h2 u/U_REF + h3 (u/U_REF)^2), and its
 * derivative. */
double spring_nonlinear(const EffectParams *p, double u, double *dF_du);

/* Rack-equivalent belt stiffness k_b = (I_2/d_p^2) omega_b^2 r^alpha [N/m] from the driven
 * rack-equivalent inertance I_b = r^2 I_2 / d_p^2 at ratio r > 0 (alpha = 2: I_b omega_b^2). */
double belt_stiffness(const EffectParams *p, double I_b, double r);

/* Belt dashpot c = 2 zeta_b sqrt(k_b I_b) [N s/m], parallel to the belt spring k_b. */
double belt_damping(const EffectParams *p, double k_b, double I_b);

#endif
