/* CVTController sampled logic. Why a zero-crossing period estimate (and not a PLL or an
 * adaptive notch): the forcing is a single slowly varying harmonic, the time between zero
 * crossings measures its period directly with a lag of about one period and no loop
 * dynamics to tune or lose lock; the Schmitt trigger (threshold trigger_fraction of the
 * tracked amplitude) makes it insensitive to noise below the threshold, and the median of
 * the last period_window periods rejects the odd spurious crossing. See docs/controller.md. */
#include <math.h>
#include <stdio.h>

#include "fmu_common.h"
#include "controller_logic.h"

static double clampd(double x, double lo, double hi) {
    return x < lo ? lo : (x > hi ? hi : x);
}

const char *ctl_invalid_parameter(const ModelVariables *v, char *why, size_t n) {
#define BAD(name, ...) do { snprintf(why, n, __VA_ARGS__); return name; } while (0)
    if (!(v->cvt_ratio_min > 0.0 && v->cvt_ratio_min < v->cvt_ratio_max))
        BAD("cvt_ratio_min", "cvt_ratio_min = %g must be > 0 and below cvt_ratio_max = %g",
            v->cvt_ratio_min, v->cvt_ratio_max);
    if (v->initial_cvt_ratio < v->cvt_ratio_min || v->initial_cvt_ratio > v->cvt_ratio_max)
        BAD("initial_cvt_ratio", "initial_cvt_ratio = %g is outside [%g, %g]",
            v->initial_cvt_ratio, v->cvt_ratio_min, v->cvt_ratio_max);
    if (!(v->sample_period > 0.0))
        BAD("sample_period", "sample_period = %g must be > 0", v->sample_period);
    if (!(v->actuator_rate > 0.0))
        BAD("actuator_rate", "actuator_rate = %g must be > 0", v->actuator_rate);
    if (!(v->actuator_rate_decrease >= 0.0))
        BAD("actuator_rate_decrease", "actuator_rate_decrease = %g must be >= 0 (0: "
            "actuator_rate)", v->actuator_rate_decrease);
    if (!(v->ratio_deadband >= 0.0))
        BAD("ratio_deadband", "ratio_deadband = %g must be >= 0", v->ratio_deadband);
    if (!(v->speed_hysteresis_rpm >= 0.0))
        BAD("speed_hysteresis_rpm", "speed_hysteresis_rpm = %g must be >= 0",
            v->speed_hysteresis_rpm);
    if (!(v->highpass_cutoff > 0.0 && v->highpass_cutoff < v->lowpass_cutoff))
        BAD("highpass_cutoff", "highpass_cutoff = %g must be > 0 and below lowpass_cutoff = %g",
            v->highpass_cutoff, v->lowpass_cutoff);
    if (!(v->trigger_fraction >= 0.0 && v->trigger_fraction < 1.0))
        BAD("trigger_fraction", "trigger_fraction = %g must be in [0, 1)", v->trigger_fraction);
    if (!(v->trigger_min > 0.0))
        BAD("trigger_min", "trigger_min = %g must be > 0", v->trigger_min);
    if (!(v->amplitude_decay_time > 0.0))
        BAD("amplitude_decay_time", "amplitude_decay_time = %g must be > 0",
            v->amplitude_decay_time);
    if (!(v->jump_threshold > 0.0))
        BAD("jump_threshold", "jump_threshold = %g must be > 0", v->jump_threshold);
    if (!(v->jump_hold_time >= 0.0))
        BAD("jump_hold_time", "jump_hold_time = %g must be >= 0", v->jump_hold_time);
    if (!(v->gate_rpm > 0.0))
        BAD("gate_rpm", "gate_rpm = %g must be > 0", v->gate_rpm);
    if (!(v->max_speed_rate >= 0.0))
        BAD("max_speed_rate", "max_speed_rate = %g must be >= 0 (0: no slew limit)",
            v->max_speed_rate);
    if (v->reacquire_count < 1)
        BAD("reacquire_count", "reacquire_count = %d must be >= 1", (int)v->reacquire_count);
    if (!(v->speed_min_rpm > 0.0 && v->speed_min_rpm < v->speed_max_rpm))
        BAD("speed_min_rpm", "speed_min_rpm = %g must be > 0 and below speed_max_rpm = %g",
            v->speed_min_rpm, v->speed_max_rpm);
    if (v->period_window < 1 || v->period_window > CTL_MAX_PERIODS)
        BAD("period_window", "period_window = %d must be in [1, %d]", (int)v->period_window,
            CTL_MAX_PERIODS);
    const int np = (int)v->ratio_table_points;
    if (np < 2 || np > CTL_MAX_TABLE)
        BAD("ratio_table_points", "ratio_table_points = %d must be in [2, %d]", np,
            CTL_MAX_TABLE);
    const double *speed = v->ratio_table_speed, *ratio = v->ratio_table_ratio;
    for (int i = 0; i < np; i++) {
        if (ratio[i] < v->cvt_ratio_min || ratio[i] > v->cvt_ratio_max)
            BAD("ratio_table_ratio", "ratio_table_ratio_%02d = %g is outside [%g, %g]", i,
                ratio[i], v->cvt_ratio_min, v->cvt_ratio_max);
        if (i > 0 && !(speed[i] > speed[i - 1]))
            BAD("ratio_table_speed", "ratio_table_speed_%02d = %g is not above "
                "ratio_table_speed_%02d = %g", i, speed[i], i - 1, speed[i - 1]);
    }
#undef BAD
    return NULL;
}

double ctl_table_ratio(const ModelVariables *v, double s) {
    const int np = (int)v->ratio_table_points;
    if (s <= v->ratio_table_speed[0]) return v->ratio_table_ratio[0];
    for (int i = 1; i < np; i++) {
        const double s1 = v->ratio_table_speed[i];
        if (s <= s1) {
            const double s0 = v->ratio_table_speed[i - 1];
            const double w = (s - s0) / (s1 - s0);
            return (1.0 - w) * v->ratio_table_ratio[i - 1] + w * v->ratio_table_ratio[i];
        }
    }
    return v->ratio_table_ratio[np - 1];
}

double ctl_median(const double *x, int n) {
    double a[CTL_MAX_PERIODS];
    for (int i = 0; i < n; i++) {
        int j = i;
        while (j > 0 && a[j - 1] > x[i]) { a[j] = a[j - 1]; j--; }
        a[j] = x[i];
    }
    return n % 2 ? a[n / 2] : 0.5 * (a[n / 2 - 1] + a[n / 2]);
}

void ctl_start(ModelVariables *v) {
    v->ctl_started = 0.0;
    v->ctl_trigger_side = 0.0;
    /* a time that is not known yet is 0 with its *_valid flag 0 (no variable holds NaN:
     * importers record every variable) */
    v->ctl_up_candidate = v->ctl_down_candidate = 0.0;
    v->ctl_up_candidate_valid = v->ctl_down_candidate_valid = 0.0;
    v->ctl_last_up = v->ctl_last_down = 0.0;
    v->ctl_last_up_valid = v->ctl_last_down_valid = 0.0;
    v->ctl_period_count = v->ctl_period_next = 0.0;
    for (int i = 0; i < CTL_MAX_PERIODS; i++) v->ctl_period[i] = 0.0;
    v->ctl_lookup_speed = 0.0;
    v->ctl_lookup_valid = 0.0;
    v->ctl_moving = 0.0;
    v->ctl_rejected = 0.0;
    v->ctl_trend = 0.0;
    v->ctl_jump_side = 0.0;
    v->ctl_jump_time = 0.0;
    v->ctl_jump_valid = 0.0;
    v->ctl_amplitude = 0.0;
    v->ctl_velocity_amplitude = 0.0;
    v->cvt_ratio = clampd(v->initial_cvt_ratio, v->cvt_ratio_min, v->cvt_ratio_max);
    v->target_cvt_ratio = v->cvt_ratio;
    v->estimated_speed_rpm = 0.0;
    v->locked = fmi2False;
}

static void push_period(ModelVariables *v, double T) {
    if (!(T >= 60.0 / v->speed_max_rpm && T <= 60.0 / v->speed_min_rpm)) return;
    if (v->locked && fabs(60.0 / T - v->estimated_speed_rpm) > v->gate_rpm) {
        /* gate: not the forcing (a free vibration or a beat); re-acquire if it persists */
        v->ctl_rejected += 1.0;
        if (v->ctl_rejected >= (double)v->reacquire_count) {
            v->locked = fmi2False;
            v->ctl_period_count = v->ctl_period_next = 0.0;
            v->ctl_rejected = 0.0;
        }
        return;
    }
    v->ctl_rejected = 0.0;
    const int w = (int)v->period_window;
    int next = (int)v->ctl_period_next;
    if (next >= w) next = 0;
    v->ctl_period[next] = T;
    v->ctl_period_next = (double)((next + 1) % w);
    v->ctl_period_count = fmin(v->ctl_period_count + 1.0, (double)w);
}

/* The first jump of the table (nodes i, i+1 with |r_{i+1} - r_i| > jump_threshold), or -1. */
static int table_jump(const ModelVariables *v) {
    for (int i = 0; i + 1 < (int)v->ratio_table_points; i++)
        if (fabs(v->ratio_table_ratio[i + 1] - v->ratio_table_ratio[i]) > v->jump_threshold)
            return i;
    return -1;
}

/* Speed to look up so that the command stays on its side of the jump for jump_hold_time
 * after crossing it. */
static double guard_jump(ModelVariables *v, double t, double s) {
    const int i = table_jump(v);
    if (i < 0) return s;
    const double s_lo = v->ratio_table_speed[i], s_hi = v->ratio_table_speed[i + 1];
    const double side_now = s > 0.5 * (s_lo + s_hi) ? 1.0 : -1.0;
    if (v->ctl_jump_side == 0.0) {
        v->ctl_jump_side = side_now;
    } else if (side_now != v->ctl_jump_side &&
               (v->ctl_jump_valid == 0.0 || !(t - v->ctl_jump_time < v->jump_hold_time))) {
        /* the first crossing is always allowed */
        v->ctl_jump_side = side_now;
        v->ctl_jump_time = t;
        v->ctl_jump_valid = 1.0;
    }
    return v->ctl_jump_side > 0.0 ? fmax(s, s_hi) : fmin(s, s_lo);
}

void ctl_sample(ModelVariables *v, double t, double y, double w) {
    if (v->ctl_started == 0.0) {
        v->ctl_started = 1.0;
        v->ctl_prev_time = t;
        v->ctl_prev_signal = y;
        v->ctl_amplitude = fabs(y);
        return;
    }
    const double t0 = v->ctl_prev_time, y0 = v->ctl_prev_signal;
    const double dt = t - t0;
    if (!(dt > 0.0)) return;
    const double decay = exp(-dt / v->amplitude_decay_time);
    v->ctl_amplitude = fmax(fabs(y), v->ctl_amplitude * decay);
    v->ctl_velocity_amplitude = fmax(fabs(w), v->ctl_velocity_amplitude * decay);
    const double thr = fmax(v->trigger_min, v->trigger_fraction * v->ctl_amplitude);
    /* zero crossings, timed by linear interpolation between the samples */
    if (y0 <= 0.0 && y > 0.0) {
        v->ctl_up_candidate = t0 + dt * (-y0) / (y - y0);
        v->ctl_up_candidate_valid = 1.0;
    }
    if (y0 >= 0.0 && y < 0.0) {
        v->ctl_down_candidate = t0 + dt * y0 / (y0 - y);
        v->ctl_down_candidate_valid = 1.0;
    }
    /* Schmitt trigger: a crossing counts once the signal has gone beyond the threshold */
    if (v->ctl_trigger_side <= 0.0 && y > thr && v->ctl_up_candidate_valid != 0.0) {
        v->ctl_trigger_side = 1.0;
        if (v->ctl_last_up_valid != 0.0)
            push_period(v, v->ctl_up_candidate - v->ctl_last_up);
        v->ctl_last_up = v->ctl_up_candidate;
        v->ctl_last_up_valid = 1.0;
        v->ctl_up_candidate = v->ctl_up_candidate_valid = 0.0;
    } else if (v->ctl_trigger_side >= 0.0 && y < -thr && v->ctl_down_candidate_valid != 0.0) {
        v->ctl_trigger_side = -1.0;
        if (v->ctl_last_down_valid != 0.0)
            push_period(v, v->ctl_down_candidate - v->ctl_last_down);
        v->ctl_last_down = v->ctl_down_candidate;
        v->ctl_last_down_valid = 1.0;
        v->ctl_down_candidate = v->ctl_down_candidate_valid = 0.0;
    }
    v->ctl_prev_time = t;
    v->ctl_prev_signal = y;
    /* no confirmed crossing for two of the longest plausible periods: signal lost */
    const double last = fmax(v->ctl_last_up_valid != 0.0 ? v->ctl_last_up : -INFINITY,
                             v->ctl_last_down_valid != 0.0 ? v->ctl_last_down : -INFINITY);
    if (v->locked && t - last > 2.0 * 60.0 / v->speed_min_rpm) {
        v->locked = fmi2False;
        v->ctl_period_count = v->ctl_period_next = 0.0;
        v->ctl_last_up = v->ctl_last_down = 0.0;
        v->ctl_last_up_valid = v->ctl_last_down_valid = 0.0;
    }
    const int n = (int)fmin(v->ctl_period_count, (double)CTL_MAX_PERIODS);
    if (n >= (int)v->period_window) {
        double buf[CTL_MAX_PERIODS] = {0.0};
        for (int i = 0; i < n; i++) buf[i] = v->ctl_period[i];
        const double measured = 60.0 / ctl_median(buf, n);
        const double s_old = v->estimated_speed_rpm;
        const int was_locked = v->locked != fmi2False;
        if (was_locked && v->max_speed_rate > 0.0) {
            /* the servo cannot change speed faster than max_speed_rate: slew-limit */
            const double ds = v->max_speed_rate * dt;
            v->estimated_speed_rpm += fmax(-ds, fmin(ds, measured - v->estimated_speed_rpm));
        } else {
            v->estimated_speed_rpm = measured;
        }
        v->locked = fmi2True;
        if (was_locked) {
            const double a = dt / fmax(v->trend_time, dt);
            v->ctl_trend += a * ((v->estimated_speed_rpm - s_old) / dt - v->ctl_trend);
        } else {
            v->ctl_trend = 0.0;
        }
        /* play (backlash) between the look-ahead estimate and the looked-up speed */
        const double b = v->speed_hysteresis_rpm;
        const double s = v->estimated_speed_rpm + v->ctl_trend * v->lag_compensation;
        if (v->ctl_lookup_valid == 0.0) {
            v->ctl_lookup_speed = s;
            v->ctl_lookup_valid = 1.0;
        }
        else if (s > v->ctl_lookup_speed + b) v->ctl_lookup_speed = s - b;
        else if (s < v->ctl_lookup_speed - b) v->ctl_lookup_speed = s + b;
        v->target_cvt_ratio = clampd(ctl_table_ratio(v, guard_jump(v, t, v->ctl_lookup_speed)),
                                     v->cvt_ratio_min, v->cvt_ratio_max);
    } else if (!v->locked) {
        v->target_cvt_ratio = v->cvt_ratio; /* hold until locked */
    }
    /* deadband hysteresis and actuator rate limit */
    const double err = v->target_cvt_ratio - v->cvt_ratio;
    if (v->ctl_moving == 0.0 && fabs(err) > v->ratio_deadband) v->ctl_moving = 1.0;
    /* energy gate: lower the ratio (and I) only near the TMD's turning points */
    const int gate_closed = err < 0.0 && v->energy_gate_fraction > 0.0 &&
                            v->ctl_velocity_amplitude > 0.0 &&
                            fabs(w) >= v->energy_gate_fraction * v->ctl_velocity_amplitude;
    if (v->ctl_moving != 0.0 && !gate_closed) {
        const double rate = err < 0.0 && v->actuator_rate_decrease > 0.0
                                ? v->actuator_rate_decrease : v->actuator_rate;
        const double step = rate * dt;
        if (fabs(err) <= step) {
            v->cvt_ratio = v->target_cvt_ratio;
            v->ctl_moving = 0.0;
        } else {
            v->cvt_ratio += copysign(step, err);
        }
    }
    v->cvt_ratio = clampd(v->cvt_ratio, v->cvt_ratio_min, v->cvt_ratio_max);
}
