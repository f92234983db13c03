#include "rig_effects_physics.h"

#include <math.h>
#include <stdio.h>

#include "constants.h"
#include "param_check.h"

/* Smallest relative stiffness 1 + 2 h2 x + 3 h3 x^2 of the spring law over |x| <= X
 * (x = u / U_REF), and where it is attained. */
static double spring_min_stiffness(double h2, double h3, double X, double *x_min) {
    double best = INFINITY;
    const double xs[3] = {-X, X, h3 > 0.0 ? -h2 / (3.0 * h3) : -X};
    for (int i = 0; i < 3; i++) {
        const double x = fmax(-X, fmin(X, xs[i]));
        const double s = 1.0 + 2.0 * h2 * x + 3.0 * h3 * x * x;
        if (s < best) {
            best = s;
            *x_min = x;
        }
    }
    return best;
}

const char *effects_invalid_parameter(const EffectParams *p, char *why, size_t n) {
    const NonNegative pos[] = {
        {"backlash_half_gap", p->b, 0},
        {"backlash_contact_stiffness", p->k_c, 1},
        {"backlash_contact_damping", p->c_c, 0},
        {"backlash_smoothing", p->eps, 1},
        {"backlash_restitution", p->e_rest, 0},
        {"belt_mode_frequency", p->omega_b, 0},
        {"belt_ratio_exponent", p->alpha, 0},
        {"belt_damping_ratio", p->zeta_b, 0},
        {"support_friction_force", p->F_s, 0},
        {"support_friction_velocity", p->v_s, 1},
        {"support_friction_viscous", p->c_s, 0},
        {"support_friction_static_ratio", p->st_ratio, 0},
        {"support_friction_stribeck_velocity", p->v_st, 1}};
    const char *bad = first_negative_parameter(pos, PARAM_COUNT(pos), why, n);
    if (bad) return bad;
    if (p->e_rest > 1.0) {
        snprintf(why, n, "backlash_restitution = %g must be in (0, 1] (0: "
                 "backlash_contact_damping applies)", p->e_rest);
        return "backlash_restitution";
    }
    if (p->alpha > 2.0) {
        snprintf(why, n, "belt_ratio_exponent = %g must be in [0, 2]", p->alpha);
        return "belt_ratio_exponent";
    }
    if (p->st_ratio < 1.0) {
        snprintf(why, n, "support_friction_static_ratio = %g must be >= 1", p->st_ratio);
        return "support_friction_static_ratio";
    }
    if (!isfinite(p->h2)) {
        snprintf(why, n, "tmd_spring_quadratic = %g must be finite", p->h2);
        return "tmd_spring_quadratic";
    }
    if (!isfinite(p->h3)) {
        snprintf(why, n, "tmd_spring_hardening = %g must be finite", p->h3);
        return "tmd_spring_hardening";
    }
    double x_min = 0.0;
    if (!(spring_min_stiffness(p->h2, p->h3, U_ADM / U_REF, &x_min) > 0.0)) {
        const char *name = p->h3 < 0.0 ? "tmd_spring_hardening" : "tmd_spring_quadratic";
        snprintf(why, n, "%s: tmd_spring_quadratic = %g with tmd_spring_hardening = %g gives a "
                 "spring stiffness <= 0 at u = %g m (it must stay > 0 for |u| <= %g m)", name,
                 p->h2, p->h3, x_min * U_REF, U_ADM);
        return name;
    }
    if (!isfinite(p->delta) || p->delta <= -1.0) {
        snprintf(why, n, "ratio_offset = %g must be finite and > -1", p->delta);
        return "ratio_offset";
    }
    if (!isfinite(p->beta)) {
        snprintf(why, n, "ratio_bias = %g must be finite", p->beta);
        return "ratio_bias";
    }
    return NULL;
}

double effects_true_ratio(const EffectParams *p, double r_set) {
    const double r = r_set * (1.0 + p->delta);
    return p->beta != 0.0 ? r + p->beta : r;
}

static double softplus(double z) { return fmax(z, 0.0) + log1p(exp(-fabs(z))); }
static double sigmoid(double z) {
    if (z >= 0.0) return 1.0 / (1.0 + exp(-z));
    const double e = exp(z);
    return e / (1.0 + e);
}

double backlash_contact(const EffectParams *p, double c_c, double s, double sd, double *dF_ds,
                        double *dF_dsd) {
    /* penetration beyond the gap, smoothed over eps: eps [sp((s-b)/eps) - sp((-s-b)/eps)];
     * engagement e = d(penetration)/ds in [0, 1] also switches the contact damping on */
    const double zp = (s - p->b) / p->eps, zn = (-s - p->b) / p->eps;
    const double pen = p->eps * (softplus(zp) - softplus(zn));
    const double gp = sigmoid(zp), gn = sigmoid(zn);
    const double e = gp + gn;
    const double de = (gp * (1.0 - gp) - gn * (1.0 - gn)) / p->eps;
    *dF_ds = p->k_c * e + c_c * de * sd;
    *dF_dsd = c_c * e;
    return p->k_c * pen + c_c * e * sd;
}

double backlash_damping_of_restitution(double e, double k_c, double m_eff) {
    const double L = log(e);
    const double zeta = -L / sqrt(PI * PI + L * L);
    return 2.0 * zeta * sqrt(k_c * m_eff);
}

double support_friction(const EffectParams *p, double v, double *dF_dv) {
    const double z = v / p->v_s;
    double F, dF;
    if (p->st_ratio != 1.0) {
        /* Stribeck: the dry level falls from F_static to F_s over v_st */
        const double y = v / p->v_st, g = exp(-y * y);
        const double dFst = p->F_s * (p->st_ratio - 1.0);
        const double level = p->F_s + dFst * g;
        const double sgn = TWO_OVER_PI * atan(z);
        F = sgn * level;
        dF = TWO_OVER_PI / (p->v_s * (1.0 + z * z)) * level
             + sgn * dFst * g * (-2.0 * y / p->v_st);
    } else {
        dF = p->F_s * TWO_OVER_PI / (p->v_s * (1.0 + z * z));
        F = p->F_s * TWO_OVER_PI * atan(z);
    }
    if (p->c_s != 0.0) {
        F += p->c_s * v;
        dF += p->c_s;
    }
    *dF_dv = dF;
    return F;
}

double spring_nonlinear(const EffectParams *p, double u, double *dF_du) {
    const double k3 = p->h3 * p->k / (U_REF * U_REF);
    double F = k3 * u * u * u, dF = 3.0 * k3 * u * u;
    if (p->h2 != 0.0) {
        const double k2 = p->h2 * p->k / U_REF;
        F += k2 * u * u;
        dF += 2.0 * k2 * u;
    }
    *dF_du = dF;
    return F;
}

double belt_stiffness(const EffectParams *p, double I_b, double r) {
    const double k2 = I_b * p->omega_b * p->omega_b;
    return p->alpha == 2.0 ? k2 : k2 * pow(r, p->alpha - 2.0);
}

double belt_damping(const EffectParams *p, double k_b, double I_b) {
    return 2.0 * p->zeta_b * sqrt(k_b * I_b);
}
