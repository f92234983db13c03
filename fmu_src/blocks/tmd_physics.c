#include "tmd_physics.h"

#include <math.h>
#include <stdio.h>

#include "constants.h"
#include "param_check.h"

const char *tmd_invalid_parameter(const TmdParams *p, char *why, size_t n) {
    const NonNegative pos[] = {
        {"tmd_mass", p->m, 1},         {"tmd_stiffness", p->k, 1},
        {"pinion_diameter", p->d_p, 1}, {"inertia_drive", p->I_1, 0},
        {"inertia_driven", p->I_2, 0}, {"c_const", p->c_const, 0},
        {"c_I", p->c_I, 0},            {"c_m", p->c_m, 0},
        {"c_1", p->c_1, 0},            {"c_2", p->c_2, 0},
        {"friction_force", p->d, 0},   {"friction_sharpness", p->sigma, 0},
        {"cvt_ratio_min", p->r_min, 0}, {"cvt_ratio_max", p->r_max, 1}};
    const char *bad = first_negative_parameter(pos, PARAM_COUNT(pos), why, n);
    if (bad) return bad;
    if (p->r_min > p->r_max) {
        snprintf(why, n, "cvt_ratio_min = %g must not exceed cvt_ratio_max = %g", p->r_min,
                 p->r_max);
        return "cvt_ratio_min";
    }
    if (p->damping_model != 0 && p->damping_model != 1) {
        snprintf(why, n, "damping_model = %d must be 0 (fitted) or 1 (detailed)",
                 p->damping_model);
        return "damping_model";
    }
    return NULL;
}

double tmd_clamp_ratio(const TmdParams *p, double r) {
    return r < p->r_min ? p->r_min : (r > p->r_max ? p->r_max : r);
}

TmdRatio tmd_ratio_terms(const TmdParams *p, double r) {
    TmdRatio t;
    const double rc = tmd_clamp_ratio(p, r);
    const int inside = rc == r;
    const double dp2 = p->d_p * p->d_p;
    t.I = (p->I_1 + rc * rc * p->I_2) / dp2;                      /* eq 10 */
    t.dI_dr = inside ? 2.0 * rc * p->I_2 / dp2 : 0.0;
    if (p->damping_model == 0) {                                   /* eq 11, fitted */
        t.c = p->c_const + p->c_I * t.I;
        t.dc_dr = p->c_I * t.dI_dr;
    } else {                                                       /* eq 11, detailed */
        t.c = p->c_m + (p->c_1 + rc * rc * p->c_2) / dp2;
        t.dc_dr = inside ? 2.0 * rc * p->c_2 / dp2 : 0.0;
    }
    return t;
}

TmdSplit tmd_split_terms(const TmdParams *p, double r) {
    TmdSplit s;
    const double rc = tmd_clamp_ratio(p, r);
    const double dp2 = p->d_p * p->d_p;
    s.I_a = p->I_1 / dp2;
    s.I_b = rc * rc * p->I_2 / dp2;
    if (p->damping_model == 0) {
        s.c_u = p->c_const;
        s.c_a = p->c_I * s.I_a;
        s.c_b = p->c_I * s.I_b;
    } else {
        s.c_u = p->c_m;
        s.c_a = p->c_1 / dp2;
        s.c_b = rc * rc * p->c_2 / dp2;
    }
    return s;
}

double tmd_friction(const TmdParams *p, double w, double *dF_dw) {
    const double sw = p->sigma * w;
    *dF_dw = p->d * TWO_OVER_PI * p->sigma / (1.0 + sw * sw);
    return p->d * TWO_OVER_PI * atan(sw);
}

void tmd_eval(const TmdParams *p, double r, double u, double w, TmdEval *e) {
    const TmdRatio rt = tmd_ratio_terms(p, r);
    double friction_w;
    const double friction = tmd_friction(p, w, &friction_w);
    /* g: spring + dashpot + dry friction acting on u (eq 13) */
    const double g = p->k * u + rt.c * w + friction;
    const double g_w = rt.c + friction_w;
    const double g_r = w * rt.dc_dr;
    const double D = p->m + rt.I;
    const double D2 = D * D;
    e->rt = rt;
    e->W0 = -g / D;
    e->W1 = -p->m / D;
    e->F0 = p->m * g / D;
    e->F1 = -p->m * rt.I / D;
    e->dW0_du = -p->k / D;
    e->dW0_dw = -g_w / D;
    e->dW0_dr = -g_r / D + g * rt.dI_dr / D2;
    e->dW1_dr = p->m * rt.dI_dr / D2;
    e->dF0_du = p->m * p->k / D;
    e->dF0_dw = p->m * g_w / D;
    e->dF0_dr = p->m * g_r / D - p->m * g * rt.dI_dr / D2;
    e->dF1_dr = -p->m * p->m * rt.dI_dr / D2;
}

void tmd_ratio_jump(const TmdParams *p, double r_old, double r_new, double M_base, double *v,
                    double *w) {
    const double I_old = tmd_ratio_terms(p, r_old).I, I_new = tmd_ratio_terms(p, r_new).I;
    const double m = p->m;
    if (isinf(M_base)) {
        *w *= (m + I_old) / (m + I_new);
        return;
    }
    const double P = (M_base + m) * *v + m * *w;   /* p_x: total linear momentum */
    const double Pu = m * *v + (m + I_old) * *w;   /* p_u */
    const double det = (M_base + m) * (m + I_new) - m * m;
    *v = (P * (m + I_new) - m * Pu) / det;
    *w = ((M_base + m) * Pu - m * P) / det;
}
