/* TMDCVT: the TMD with the CVT inerter on a moving base (eqs 8-13 in u = y - x).
 * Input: base acceleration x'' (the only way the base motion enters eq 13 in relative
 * coordinates) and the CVT ratio. Output: the force on the structure, F = -m y''. */
#include <math.h>

#include "fmu_common.h"
#include "ratio_input.h"
#include "tmd_physics.h"

fmi2Status model_validate(ModelInstance *comp) {
    char why[200];
    const TmdParams p = TMD_PARAMS(&comp->s.v);
    return fmu_invalid_parameter(comp, tmd_invalid_parameter(&p, why, sizeof why), why);
}

fmi2Status model_check_inputs(ModelInstance *comp, int cosim_step) {
    double vb = 0.0; /* the base velocity is prescribed: unchanged */
    return ratio_input_apply(comp, cosim_step, INFINITY, &vb, &comp->s.v.relative_velocity);
}

void model_rhs(const ModelInstance *comp, double t, const double *x, double *dx, double *J,
               double *ft) {
    const ModelVariables *v = &comp->s.v;
    const TmdParams p = TMD_PARAMS(v);
    const double a = input_value(comp, IN_base_acceleration, t);
    TmdEval e;
    tmd_eval(&p, v->applied_cvt_ratio, x[SX_relative_displacement], x[SX_relative_velocity], &e);
    dx[SX_relative_displacement] = x[SX_relative_velocity];
    dx[SX_relative_velocity] = e.W0 + e.W1 * a;
    if (J) {
        J[0] = 0.0;
        J[1] = 1.0;
        J[2] = e.dW0_du;
        J[3] = e.dW0_dw;
    }
    if (ft) {
        ft[0] = 0.0;
        ft[1] = e.W1 * input_rate(comp, IN_base_acceleration, t);
    }
}

void model_update(ModelInstance *comp) {
    ModelVariables *v = &comp->s.v;
    const TmdParams p = TMD_PARAMS(v);
    v->applied_cvt_ratio = tmd_clamp_ratio(&p, v->cvt_ratio);
    const double a = input_value(comp, IN_base_acceleration, comp->s.time);
    TmdEval e;
    tmd_eval(&p, v->applied_cvt_ratio, v->relative_displacement, v->relative_velocity, &e);
    v->inertance = e.rt.I;
    v->damping = e.rt.c;
    v->der_relative_displacement = v->relative_velocity;
    v->der_relative_velocity = e.W0 + e.W1 * a;
    v->relative_force = e.F0 + e.F1 * a;
    v->tmd_acceleration = a + v->der_relative_velocity;
}

void model_jacobian(const ModelInstance *comp, double *J) {
    const ModelVariables *v = &comp->s.v;
    const TmdParams p = TMD_PARAMS(v);
    const double a = input_value(comp, IN_base_acceleration, comp->s.time);
    const int inside = tmd_clamp_ratio(&p, v->cvt_ratio) == v->cvt_ratio;
    TmdEval e;
    tmd_eval(&p, v->applied_cvt_ratio, v->relative_displacement, v->relative_velocity, &e);
    for (int i = 0; i < N_JAC_ROWS * N_JAC_COLS; i++) J[i] = 0.0;
#define SETJ(row, col, val) J[JROW_##row * N_JAC_COLS + JCOL_##col] = (val)
    SETJ(der_relative_displacement, relative_velocity, 1.0);
    SETJ(der_relative_velocity, relative_displacement, e.dW0_du);
    SETJ(der_relative_velocity, relative_velocity, e.dW0_dw);
    SETJ(der_relative_velocity, cvt_ratio, e.dW0_dr + a * e.dW1_dr);
    SETJ(der_relative_velocity, base_acceleration, e.W1);
    SETJ(relative_displacement, relative_displacement, 1.0);
    SETJ(relative_velocity, relative_velocity, 1.0);
    SETJ(relative_force, relative_displacement, e.dF0_du);
    SETJ(relative_force, relative_velocity, e.dF0_dw);
    SETJ(relative_force, cvt_ratio, e.dF0_dr + a * e.dF1_dr);
    SETJ(relative_force, base_acceleration, e.F1);
    SETJ(tmd_acceleration, relative_displacement, e.dW0_du);
    SETJ(tmd_acceleration, relative_velocity, e.dW0_dw);
    SETJ(tmd_acceleration, cvt_ratio, e.dW0_dr + a * e.dW1_dr);
    SETJ(tmd_acceleration, base_acceleration, 1.0 + e.W1);
    SETJ(inertance, cvt_ratio, e.rt.dI_dr);
    SETJ(damping, cvt_ratio, e.rt.dc_dr);
    SETJ(applied_cvt_ratio, cvt_ratio, inside ? 1.0 : 0.0);
#undef SETJ
}

const char *model_validate_state(const InstanceState *st, char *why, size_t n) {
    /* no discrete fields: the generic checks of core_state_valid() cover every field */
    (void)st; (void)why; (void)n;
    return NULL;
}

void model_jacobian_dependence(const ModelInstance *comp, unsigned char *depends) {
    /* J depends on the states only through the dry friction's slope in the relative
     * velocity; d f / d r (ratio sensitivity) involves both states */
    for (int k = 0; k < N_STATES; k++)
        depends[k] = (unsigned char)(comp->s.v.solver_ratio_sensitivity != 0);
    depends[SX_relative_velocity] = 1;
}
