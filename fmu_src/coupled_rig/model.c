/* CoupledRig: MainStructure and TMDCVT coupled exactly (eqs 12-13). Both blocks are linear
 * in the main-mass acceleration a: M a = R + F(a), F = F0 + F1 a, so the algebraic loop
 * through the inerter is solved in closed form, a = (R + F0)/(M - F1). */
#include <math.h>

#include "fmu_common.h"
#include "ratio_input.h"
#include "structure_physics.h"
#include "tmd_physics.h"

fmi2Status model_validate(ModelInstance *comp) {
    char why[200];
    const StructureParams sp = STRUCTURE_PARAMS(&comp->s.v);
    const TmdParams tp = TMD_PARAMS(&comp->s.v);
    const char *bad = structure_invalid_parameter(&sp, why, sizeof why);
    if (!bad) bad = tmd_invalid_parameter(&tp, why, sizeof why);
    return fmu_invalid_parameter(comp, bad, why);
}

fmi2Status model_check_inputs(ModelInstance *comp, int cosim_step) {
    ModelVariables *v = &comp->s.v;
    return ratio_input_apply(comp, cosim_step, v->main_mass, &v->v, &v->relative_velocity);
}

typedef struct {
    StructureEval se;
    TmdEval te;
    double D, a, ddot_w;
} Coupled;

static void coupled_eval(const ModelInstance *comp, double t, double x, double vx, double u,
                         double w, Coupled *c) {
    const StructureParams sp = STRUCTURE_PARAMS(&comp->s.v);
    const TmdParams tp = TMD_PARAMS(&comp->s.v);
    structure_eval(&sp, t, x, vx, &c->se);
    tmd_eval(&tp, comp->s.v.applied_cvt_ratio, u, w, &c->te);
    c->D = sp.M - c->te.F1;
    c->a = (c->se.R + c->te.F0) / c->D;
    c->ddot_w = c->te.W0 + c->te.W1 * c->a;
}

void model_rhs(const ModelInstance *comp, double t, const double *x, double *dx, double *J,
               double *ft) {
    Coupled c;
    coupled_eval(comp, t, x[SX_x], x[SX_v], x[SX_relative_displacement],
                 x[SX_relative_velocity], &c);
    dx[SX_x] = x[SX_v];
    dx[SX_v] = c.a;
    dx[SX_relative_displacement] = x[SX_relative_velocity];
    dx[SX_relative_velocity] = c.ddot_w;
    if (J) {
        const double da[4] = {c.se.dR_dx / c.D, c.se.dR_dv / c.D, c.te.dF0_du / c.D,
                              c.te.dF0_dw / c.D};
        for (int i = 0; i < 16; i++) J[i] = 0.0;
        J[SX_x * 4 + SX_v] = 1.0;
        J[SX_relative_displacement * 4 + SX_relative_velocity] = 1.0;
        for (int j = 0; j < 4; j++) {
            J[SX_v * 4 + j] = da[j];
            J[SX_relative_velocity * 4 + j] = c.te.W1 * da[j];
        }
        J[SX_relative_velocity * 4 + SX_relative_displacement] += c.te.dW0_du;
        J[SX_relative_velocity * 4 + SX_relative_velocity] += c.te.dW0_dw;
    }
    if (ft) {
        ft[SX_x] = ft[SX_relative_displacement] = 0.0;
        ft[SX_v] = c.se.dR_dt / c.D;
        ft[SX_relative_velocity] = c.te.W1 * ft[SX_v];
    }
}

void model_update(ModelInstance *comp) {
    ModelVariables *v = &comp->s.v;
    const TmdParams tp = TMD_PARAMS(v);
    v->applied_cvt_ratio = tmd_clamp_ratio(&tp, v->cvt_ratio);
    Coupled c;
    coupled_eval(comp, comp->s.time, v->x, v->v, v->relative_displacement,
                 v->relative_velocity, &c);
    v->der_x = v->v;
    v->der_v = v->a = c.a;
    v->der_relative_displacement = v->relative_velocity;
    v->der_relative_velocity = c.ddot_w;
    v->y = v->x + v->relative_displacement;
    v->relative_force = c.te.F0 + c.te.F1 * c.a;
    v->inertance = c.te.rt.I;
    v->damping = c.te.rt.c;
    v->excitation_force = c.se.excitation;
    v->current_speed_rpm = c.se.speed_rpm;
}

void model_jacobian(const ModelInstance *comp, double *J) {
    const ModelVariables *v = &comp->s.v;
    const TmdParams tp = TMD_PARAMS(v);
    const int inside = tmd_clamp_ratio(&tp, v->cvt_ratio) == v->cvt_ratio;
    Coupled c;
    coupled_eval(comp, comp->s.time, v->x, v->v, v->relative_displacement,
                 v->relative_velocity, &c);
    const TmdEval *e = &c.te;
    /* partials of a over (x, v, u, w, r) */
    const double da_x = c.se.dR_dx / c.D, da_v = c.se.dR_dv / c.D;
    const double da_u = e->dF0_du / c.D, da_w = e->dF0_dw / c.D;
    const double da_r = (e->dF0_dr + c.a * e->dF1_dr) / c.D;
    const double dw_x = e->W1 * da_x, dw_v = e->W1 * da_v;
    const double dw_u = e->dW0_du + e->W1 * da_u, dw_w = e->dW0_dw + e->W1 * da_w;
    const double dw_r = e->dW0_dr + c.a * e->dW1_dr + e->W1 * da_r;
    for (int i = 0; i < N_JAC_ROWS * N_JAC_COLS; i++) J[i] = 0.0;
#define SETJ(row, col, val) J[JROW_##row * N_JAC_COLS + JCOL_##col] = (val)
#define SET_ROW5(row, fx, fv, fu, fw, fr) \
    SETJ(row, x, fx); SETJ(row, v, fv); SETJ(row, relative_displacement, fu); \
    SETJ(row, relative_velocity, fw); SETJ(row, cvt_ratio, fr)
    SETJ(der_x, v, 1.0);
    SET_ROW5(der_v, da_x, da_v, da_u, da_w, da_r);
    SETJ(der_relative_displacement, relative_velocity, 1.0);
    SET_ROW5(der_relative_velocity, dw_x, dw_v, dw_u, dw_w, dw_r);
    SETJ(x, x, 1.0);
    SETJ(v, v, 1.0);
    SETJ(relative_displacement, relative_displacement, 1.0);
    SETJ(relative_velocity, relative_velocity, 1.0);
    SETJ(y, x, 1.0);
    SETJ(y, relative_displacement, 1.0);
    SET_ROW5(a, da_x, da_v, da_u, da_w, da_r);
    /* F = F0 + F1 a */
    SET_ROW5(relative_force, e->F1 * da_x, e->F1 * da_v, e->dF0_du + e->F1 * da_u,
             e->dF0_dw + e->F1 * da_w, e->dF0_dr + c.a * e->dF1_dr + e->F1 * da_r);
    SETJ(inertance, cvt_ratio, e->rt.dI_dr);
    SETJ(damping, cvt_ratio, e->rt.dc_dr);
    SETJ(applied_cvt_ratio, cvt_ratio, inside ? 1.0 : 0.0);
#undef SET_ROW5
#undef SETJ
}

const char *model_validate_state(const InstanceState *st, char *why, size_t n) {
    /* no discrete fields: the generic checks of core_state_valid() cover every field */
    (void)st; (void)why; (void)n;
    return NULL;
}

int model_speed_is_phase(const ModelInstance *comp) {
    /* eq 14: t enters only through the excitation K A cos(s pi t / 30) without run-up */
    return !(comp->s.v.runup_duration > 0.0);
}

void model_jacobian_dependence(const ModelInstance *comp, unsigned char *depends) {
    /* J of eqs 12-13 depends on the states only through the dry friction's slope in the
     * relative velocity; the speed column (t / s) df/dt on none. d f / d r (ratio
     * sensitivity) and d f / d s of a run-up (central differences) involve the whole
     * state. */
    const int all = comp->s.v.solver_ratio_sensitivity || !model_speed_is_phase(comp);
    for (int k = 0; k < N_STATES; k++) depends[k] = (unsigned char)all;
    depends[SX_relative_velocity] = 1;
}
