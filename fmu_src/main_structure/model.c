/* MainStructure: the crank-excited main oscillator, eq 14 plus the TMD force. */
#include "fmu_common.h"
#include "structure_physics.h"

fmi2Status model_validate(ModelInstance *comp) {
    char why[200];
    const StructureParams p = STRUCTURE_PARAMS(&comp->s.v);
    return fmu_invalid_parameter(comp, structure_invalid_parameter(&p, why, sizeof why), why);
}

fmi2Status model_check_inputs(ModelInstance *comp, int cosim_step) {
    (void)comp;
    (void)cosim_step;
    return fmi2OK;
}

void model_rhs(const ModelInstance *comp, double t, const double *x, double *dx, double *J,
               double *ft) {
    const StructureParams p = STRUCTURE_PARAMS(&comp->s.v);
    StructureEval e;
    structure_eval(&p, t, x[SX_x], x[SX_v], &e);
    const double F = input_value(comp, IN_tmd_force, t);
    dx[SX_x] = x[SX_v];
    dx[SX_v] = (e.R + F) / p.M;
    if (J) {
        J[0] = 0.0;
        J[1] = 1.0;
        J[2] = e.dR_dx / p.M;
        J[3] = e.dR_dv / p.M;
    }
    if (ft) {
        ft[0] = 0.0;
        ft[1] = (e.dR_dt + input_rate(comp, IN_tmd_force, t)) / p.M;
    }
}

void model_update(ModelInstance *comp) {
    ModelVariables *v = &comp->s.v;
    const StructureParams p = STRUCTURE_PARAMS(v);
    StructureEval e;
    structure_eval(&p, comp->s.time, v->x, v->v, &e);
    v->forcing_frequency = structure_omega(&p);
    v->der_x = v->v;
    v->a = (e.R + input_value(comp, IN_tmd_force, comp->s.time)) / p.M;
    v->der_v = v->a;
    v->excitation_force = e.excitation;
    v->crank_position = e.crank_position;
    v->current_speed_rpm = e.speed_rpm;
}

void model_jacobian(const ModelInstance *comp, double *J) {
    const StructureParams p = STRUCTURE_PARAMS(&comp->s.v);
    StructureEval e;
    structure_eval(&p, comp->s.time, comp->s.v.x, comp->s.v.v, &e);
    for (int i = 0; i < N_JAC_ROWS * N_JAC_COLS; i++) J[i] = 0.0;
#define SETJ(row, col, val) J[JROW_##row * N_JAC_COLS + JCOL_##col] = (val)
    SETJ(der_x, v, 1.0);
    SETJ(der_v, x, e.dR_dx / p.M);
    SETJ(der_v, v, e.dR_dv / p.M);
    SETJ(der_v, tmd_force, 1.0 / p.M);
    SETJ(x, x, 1.0);
    SETJ(v, v, 1.0);
    SETJ(a, x, e.dR_dx / p.M);
    SETJ(a, v, e.dR_dv / p.M);
    SETJ(a, tmd_force, 1.0 / p.M);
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
    /* eq 14 is linear in the states: J is constant, the speed column (t / s) df/dt does
     * not involve the states; d f / d s of a run-up (central differences) may */
    const int all = !model_speed_is_phase(comp);
    for (int k = 0; k < N_STATES; k++) depends[k] = (unsigned char)all;
}
