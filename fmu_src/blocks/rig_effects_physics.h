/* Opt-in effects for the sim-to-real gap diagnosis (docs/diagnosis.md), as pure functions
 * of plain parameters. Composed by fmu_src/rig_effects/model.c with the blocks tmd_physics
 * (eqs 10-13) and structure_physics (eq 14). Every effect is off at its default parameter
 * value and then adds an exact zero, so the nominal arithmetic is CoupledRig's. */
#ifndef RIG_EFFECTS_PHYSICS_H
#define RIG_EFFECTS_PHYSICS_H

#include <stddef.h>

typedef struct {
    int tmd_attached;         /* 0: no TMD (eq 14 alone), its states relax to zero */
    double b;                 /* backlash half gap [m]; 0 = rigid rack-and-pinion */
    double k_c, c_c, eps;     /* contact stiffness [N/m], damping [N s/m], smoothing [m] */
    double omega_b;           /* belt mode frequency sqrt(k_t / I_2) [rad/s]; 0 = rigid */
    double F_s, v_s;          /* support dry friction [N], regularising velocity [m/s] */
    double h3, k;             /* spring hardening h [-]: k3 = h k / U_REF^2; TMD k [N/m] */
    double delta;             /* ratio offset: true r = r_set (1 + delta) */
} EffectParams;

#define EFFECT_PARAMS(V)                                                               \
    ((EffectParams){.tmd_attached = (V)->tmd_attached, .b = (V)->backlash_half_gap,    \
                    .k_c = (V)->backlash_contact_stiffness,                            \
                    .c_c = (V)->backlash_contact_damping, .eps = (V)->backlash_smoothing, \
                    .omega_b = (V)->belt_mode_frequency,                               \
                    .F_s = (V)->support_friction_force,                                \
                    .v_s = (V)->support_friction_velocity,                             \
                    .h3 = (V)->tmd_spring_hardening, .k = (V)->tmd_stiffness, .delta = (V)->ratio_offset})

/* Name of the first invalid effect parameter (and why, into `why`), or NULL. */
const char *effects_invalid_parameter(const EffectParams *p, char *why, size_t n);

/* Smooth dead-zone contact of the backlash: relative rack-minus-pinion travel s and its
 * rate sd. Returns the force on the pinion; partials into dF_ds, dF_dsd. */
double backlash_contact(const EffectParams *p, double s, double sd, double *dF_ds,
                        double *dF_dsd);

/* Support dry friction force on the main mass (opposes v), with dF/dv. */
double support_friction(const EffectParams *p, double v, double *dF_dv);

#define U_REF 0.01 /* [m] reference travel of the spring hardening */

/* Cubic spring force k3 u^3 (k3 = h k / U_REF^2) and its derivative. */
double cubic_spring(const EffectParams *p, double u, double *dF_du);

/* Rack-equivalent belt stiffness k_b = I_b omega_b^2 [N/m] for the driven rack-equivalent
 * inertance I_b = r^2 I_2 / d_p^2 (k_t r^2 / d_p^2 with k_t = I_2 omega_b^2). */
double belt_stiffness(const EffectParams *p, double I_b);

#endif
