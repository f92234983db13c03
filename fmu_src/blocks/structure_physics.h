/* Physics of the crank-excited main oscillator (paper eq 14): M x'' = R + F_ext with
 * R = K A cos(s pi t / 30) - 7 K x - C x'. Used by MainStructure and CoupledRig. */
#ifndef STRUCTURE_PHYSICS_H
#define STRUCTURE_PHYSICS_H

#include <stddef.h>

typedef struct {
    double M, K, C, A, s_rpm;
    /* run-up: the speed ramps linearly from s_rpm to s_end_rpm over [t_ramp, t_ramp + T_ramp];
     * T_ramp = 0 keeps the speed constant. The crank phase is the integral of the speed. */
    double s_end_rpm, t_ramp, T_ramp;
} StructureParams;

#define STRUCTURE_PARAMS(V)                                                              \
    ((StructureParams){.M = (V)->main_mass, .K = (V)->main_stiffness,                   \
                       .C = (V)->main_damping, .A = (V)->crank_amplitude,               \
                       .s_rpm = (V)->speed_rpm, .s_end_rpm = (V)->speed_end_rpm,        \
                       .t_ramp = (V)->runup_start_time, .T_ramp = (V)->runup_duration})

const char *structure_invalid_parameter(const StructureParams *p, char *why, size_t n);

/* forcing frequency s pi / 30 [rad/s] at the start speed (eqs 8, 12, 14; eq 5's s pi/60 is
 * a typo) */
double structure_omega(const StructureParams *p);

/* servo speed [rpm] at time t, and the crank phase (integral of s pi / 30) */
double structure_speed_rpm(const StructureParams *p, double t);
double structure_phase(const StructureParams *p, double t);

typedef struct {
    double R, dR_dx, dR_dv, dR_dt;  /* force on M except the TMD's */
    double excitation, crank_position, speed_rpm;
} StructureEval;

void structure_eval(const StructureParams *p, double t, double x, double v, StructureEval *e);

#endif
