#include "rig_effects_physics.h"

#include <math.h>
#include <stdio.h>

#include "constants.h"
#include "param_check.h"

const char *effects_invalid_parameter(const EffectParams *p, char *why, size_t n) {
    const NonNegative pos[] = {
        {"backlash_half_gap", p->b, 0},
        {"backlash_contact_stiffness", p->k_c, 1},
        {"backlash_contact_damping", p->c_c, 0},
        {"backlash_smoothing", p->eps, 1},
        {"belt_mode_frequency", p->omega_b, 0},
        {"support_friction_force", p->F_s, 0},
        {"support_friction_velocity", p->v_s, 1},
        {"tmd_spring_hardening", p->h3, 0}};
    const char *bad = first_negative_parameter(pos, PARAM_COUNT(pos), why, n);
    if (bad) return bad;
    if (!isfinite(p->delta) || p->delta <= -1.0) {
        snprintf(why, n, "ratio_offset = %g must be finite and > -1", p->delta);
        return "ratio_offset";
    }
    return NULL;
}

static double softplus(double z) { return fmax(z, 0.0) + log1p(exp(-fabs(z))); }
static double sigmoid(double z) {
    if (z >= 0.0) return 1.0 / (1.0 + exp(-z));
    const double e = exp(z);
    return e / (1.0 + e);
}

double backlash_contact(const EffectParams *p, double s, double sd, double *dF_ds,
                        double *dF_dsd) {
    /* penetration beyond the gap, smoothed over eps: eps [sp((s-b)/eps) - sp((-s-b)/eps)];
     * engagement e = d(penetration)/ds in [0, 1] also switches the contact damping on */
    const double zp = (s - p->b) / p->eps, zn = (-s - p->b) / p->eps;
    const double pen = p->eps * (softplus(zp) - softplus(zn));
    const double gp = sigmoid(zp), gn = sigmoid(zn);
    const double e = gp + gn;
    const double de = (gp * (1.0 - gp) - gn * (1.0 - gn)) / p->eps;
    *dF_ds = p->k_c * e + p->c_c * de * sd;
    *dF_dsd = p->c_c * e;
    return p->k_c * pen + p->c_c * e * sd;
}

double support_friction(const EffectParams *p, double v, double *dF_dv) {
    const double z = v / p->v_s;
    *dF_dv = p->F_s * TWO_OVER_PI / (p->v_s * (1.0 + z * z));
    return p->F_s * TWO_OVER_PI * atan(z);
}

double cubic_spring(const EffectParams *p, double u, double *dF_du) {
    const double k3 = p->h3 * p->k / (U_REF * U_REF);
    *dF_du = 3.0 * k3 * u * u;
    return k3 * u * u * u;
}

double belt_stiffness(const EffectParams *p, double I_b) {
    return I_b * p->omega_b * p->omega_b;
}
