/* CVTController: automatic CVT ratio control from the measured main-mass displacement.
 * Continuous part: the band-pass (two first-order states), integrated by the shared solver.
 * Sampled part (controller_logic.c): at the start of every Co-Simulation step the band-passed
 * signal is sampled and the command updated; the command is the output for the next step
 * (a sampled controller: no direct feed-through, ModelStructure dependencies are empty).
 * In Model Exchange the same sampling happens at time events every sample_period, the
 * first at the event that ends initialization (model_time_event). */
#include <math.h>
#include <stdio.h>

#include "fmu_common.h"
#include "controller_logic.h"

fmi2Status model_validate(ModelInstance *comp) {
    char why[200];
    return fmu_invalid_parameter(comp, ctl_invalid_parameter(&comp->s.v, why, sizeof why), why);
}

fmi2Status model_check_inputs(ModelInstance *comp, int cosim_step) {
    ModelVariables *v = &comp->s.v;
    if (v->ctl_started == 0.0 && !cosim_step) {
        ctl_start(v);
        return fmi2OK;
    }
    if (cosim_step) {
        if (v->ctl_started == 0.0) ctl_start(v);
        ctl_sample(v, comp->s.time, v->signal_lowpass - v->signal_baseline,
                   v->tmd_relative_velocity);
    }
    return fmi2OK;
}

double model_time_event(ModelInstance *comp) {
    ModelVariables *v = &comp->s.v;
    const double t = comp->s.time;
    const double tol = 1e-9 * fmax(1.0, fabs(t));
    if (v->ctl_started == 0.0 || t >= v->ctl_next_sample - tol) {
        const double base = v->ctl_started == 0.0 ? t : v->ctl_next_sample;
        ctl_sample(v, t, v->signal_lowpass - v->signal_baseline, v->tmd_relative_velocity);
        /* on the grid base + k sample_period, the first point after t */
        double k = floor((t + tol - base) / v->sample_period) + 1.0;
        v->ctl_next_sample = base + k * v->sample_period;
    }
    return v->ctl_next_sample;
}

void model_rhs(const ModelInstance *comp, double t, const double *x, double *dx, double *J,
               double *ft) {
    const ModelVariables *v = &comp->s.v;
    const double wl = v->lowpass_cutoff, wh = v->highpass_cutoff;
    const double in = input_value(comp, IN_main_displacement, t);
    dx[SX_signal_lowpass] = wl * (in - x[SX_signal_lowpass]);
    dx[SX_signal_baseline] = wh * (x[SX_signal_lowpass] - x[SX_signal_baseline]);
    if (J) {
        J[SX_signal_lowpass * N_STATES + SX_signal_lowpass] = -wl;
        J[SX_signal_lowpass * N_STATES + SX_signal_baseline] = 0.0;
        J[SX_signal_baseline * N_STATES + SX_signal_lowpass] = wh;
        J[SX_signal_baseline * N_STATES + SX_signal_baseline] = -wh;
    }
    if (ft) {
        ft[SX_signal_lowpass] = wl * input_rate(comp, IN_main_displacement, t);
        ft[SX_signal_baseline] = 0.0;
    }
}

void model_update(ModelInstance *comp) {
    ModelVariables *v = &comp->s.v;
    const double in = input_value(comp, IN_main_displacement, comp->s.time);
    v->der_signal_lowpass = v->lowpass_cutoff * (in - v->signal_lowpass);
    v->der_signal_baseline = v->highpass_cutoff * (v->signal_lowpass - v->signal_baseline);
    v->filtered_displacement = v->signal_lowpass - v->signal_baseline;
}

void model_jacobian(const ModelInstance *comp, double *J) {
    const ModelVariables *v = &comp->s.v;
    for (int i = 0; i < N_JAC_ROWS * N_JAC_COLS; i++) J[i] = 0.0;
#define SETJ(row, col, val) J[JROW_##row * N_JAC_COLS + JCOL_##col] = (val)
    SETJ(der_signal_lowpass, signal_lowpass, -v->lowpass_cutoff);
    SETJ(der_signal_lowpass, main_displacement, v->lowpass_cutoff);
    SETJ(der_signal_baseline, signal_lowpass, v->highpass_cutoff);
    SETJ(der_signal_baseline, signal_baseline, -v->highpass_cutoff);
    SETJ(signal_lowpass, signal_lowpass, 1.0);
    SETJ(signal_baseline, signal_baseline, 1.0);
    SETJ(filtered_displacement, signal_lowpass, 1.0);
    SETJ(filtered_displacement, signal_baseline, -1.0);
#undef SETJ
    /* cvt_ratio, target_cvt_ratio, estimated_speed_rpm: sampled, no dependencies */
}

/* ctl_* fields drive counts and indices of ctl_period and the ratio table */
const char *model_validate_state(const InstanceState *st, char *why, size_t n) {
    const ModelVariables *v = &st->v;
#define BAD(name, ...) do { snprintf(why, n, __VA_ARGS__); return name; } while (0)
    const double w = (double)v->period_window; /* in [1, CTL_MAX_PERIODS]: checked by range */
    if (!(v->ctl_period_count >= 0.0 && v->ctl_period_count <= w &&
          v->ctl_period_count == floor(v->ctl_period_count)))
        BAD("ctl_period_count", "%g is not a count in [0, %g]", v->ctl_period_count, w);
    if (!(v->ctl_period_next >= 0.0 && v->ctl_period_next < w &&
          v->ctl_period_next == floor(v->ctl_period_next)))
        BAD("ctl_period_next", "%g is not an index in [0, %g)", v->ctl_period_next, w);
    for (int i = 0; i < CTL_MAX_PERIODS; i++)
        if (!(isfinite(v->ctl_period[i]) && v->ctl_period[i] >= 0.0))
            BAD("ctl_period", "ctl_period_%d = %g must be finite and >= 0", i, v->ctl_period[i]);
    if (!(v->ctl_rejected >= 0.0 && v->ctl_rejected <= (double)v->reacquire_count &&
          v->ctl_rejected == floor(v->ctl_rejected)))
        BAD("ctl_rejected", "%g is not a count in [0, reacquire_count]", v->ctl_rejected);
    if (v->ctl_started != 0.0 && v->ctl_started != 1.0)
        BAD("ctl_started", "%g is neither 0 nor 1", v->ctl_started);
    if (v->ctl_moving != 0.0 && v->ctl_moving != 1.0)
        BAD("ctl_moving", "%g is neither 0 nor 1", v->ctl_moving);
    if (v->ctl_trigger_side != 0.0 && fabs(v->ctl_trigger_side) != 1.0)
        BAD("ctl_trigger_side", "%g is not -1, 0 or 1", v->ctl_trigger_side);
    if (v->ctl_jump_side != 0.0 && fabs(v->ctl_jump_side) != 1.0)
        BAD("ctl_jump_side", "%g is not -1, 0 or 1", v->ctl_jump_side);
    if (!(v->ctl_amplitude >= 0.0) || !(v->ctl_velocity_amplitude >= 0.0))
        BAD("ctl_amplitude", "amplitudes %g, %g must be >= 0", v->ctl_amplitude,
            v->ctl_velocity_amplitude);
    if (st->life & (ST_EVENT | ST_CONTINUOUS | ST_STEP_COMPLETE | ST_TERMINATED)) {
        /* initialized: the parameters passed exitInitializationMode */
        const char *bad = ctl_invalid_parameter(v, why, n);
        if (bad) return bad;
    }
#undef BAD
    return NULL;
}
