#include "structure_physics.h"

#include <math.h>

#include "constants.h"
#include "param_check.h"

const char *structure_invalid_parameter(const StructureParams *p, char *why, size_t n) {
    const NonNegative pos[] = {
        {"main_mass", p->M, 1}, {"main_stiffness", p->K, 1}, {"main_damping", p->C, 0},
        {"crank_amplitude", p->A, 0}, {"speed_rpm", p->s_rpm, 0},
        {"speed_end_rpm", p->s_end_rpm, 0}, {"runup_start_time", p->t_ramp, 0},
        {"runup_duration", p->T_ramp, 0}};
    return first_negative_parameter(pos, PARAM_COUNT(pos), why, n);
}

double structure_omega(const StructureParams *p) {
    return p->s_rpm * PI / 30.0;
}

static const double RPM_TO_RAD_S = PI / 30.0;

double structure_speed_rpm(const StructureParams *p, double t) {
    if (!(p->T_ramp > 0.0) || t <= p->t_ramp) return p->s_rpm;
    if (t >= p->t_ramp + p->T_ramp) return p->s_end_rpm;
    return p->s_rpm + (p->s_end_rpm - p->s_rpm) * (t - p->t_ramp) / p->T_ramp;
}

double structure_phase(const StructureParams *p, double t) {
    if (!(p->T_ramp > 0.0) || t <= p->t_ramp) return p->s_rpm * RPM_TO_RAD_S * t;
    const double tau = fmin(t - p->t_ramp, p->T_ramp);
    const double slope = (p->s_end_rpm - p->s_rpm) / p->T_ramp;
    double phase = p->s_rpm * RPM_TO_RAD_S * (p->t_ramp + tau) +
                   0.5 * slope * RPM_TO_RAD_S * tau * tau;
    if (t > p->t_ramp + p->T_ramp) phase += p->s_end_rpm * RPM_TO_RAD_S * (t - p->t_ramp - p->T_ramp);
    return phase;
}

void structure_eval(const StructureParams *p, double t, double x, double v, StructureEval *e) {
    const double w = structure_speed_rpm(p, t) * RPM_TO_RAD_S;
    const double phase = structure_phase(p, t);
    const double c = cos(phase), s = sin(phase);
    e->speed_rpm = structure_speed_rpm(p, t);
    e->crank_position = p->A * c;
    e->excitation = p->K * p->A * c;                 /* eq 14, force K A as printed */
    e->R = e->excitation - 7.0 * p->K * x - p->C * v;
    e->dR_dx = -7.0 * p->K;
    e->dR_dv = -p->C;
    e->dR_dt = -p->K * p->A * w * s;
}
