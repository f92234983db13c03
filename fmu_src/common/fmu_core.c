/* Interface-independent part of the FMI plumbing, shared by fmi2_plumbing.c and
 * fmi3_plumbing.c: inputs, life-state names, reset, settability and range checks of
 * variables, the Co-Simulation step through the internal solver, directional derivatives.
 * Logging: fmu_log/fmu_error/fmu_warning filter and format here; each plumbing file
 * delivers the text through fmu_emit(), because the FMI 2.0 and 3.0 loggers differ. */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmu_common.h"
#include "rosenbrock.h"

static void vlog(const ModelInstance *comp, fmi2Status status, const char *category,
                 const char *fmt, va_list ap) {
    if (!comp) return;
    /* errors, warnings and discards are always reported: the importer needs the reason */
    int always = status == fmi2Error || status == fmi2Warning || status == fmi2Fatal ||
                 status == fmi2Discard;
    if (!always && !comp->logging_on) return;
    char msg[1024];
    vsnprintf(msg, sizeof msg, fmt, ap);
    fmu_emit(comp, status, category, msg);
}

/* the body of a printf-like logging function with arguments (comp, ..., fmt, ...) */
#define VLOG(status, category)                  \
    do {                                        \
        va_list ap;                             \
        va_start(ap, fmt);                      \
        vlog(comp, status, category, fmt, ap);  \
        va_end(ap);                             \
    } while (0)

void fmu_log(const ModelInstance *comp, fmi2Status status, const char *category,
             const char *fmt, ...) {
    VLOG(status, category);
}

fmi2Status fmu_error(const ModelInstance *comp, const char *fmt, ...) {
    VLOG(fmi2Error, "logStatusError");
    return fmi2Error;
}

fmi2Status fmu_warning(const ModelInstance *comp, const char *fmt, ...) {
    VLOG(fmi2Warning, "logStatusWarning");
    return fmi2Warning;
}

#undef VLOG

fmi2Status fmu_invalid_parameter(const ModelInstance *comp, const char *bad, const char *why) {
    if (!bad) return fmi2OK;
    return fmu_error(comp, "fmi2ExitInitializationMode: invalid parameter %s", why);
}

double input_value(const ModelInstance *comp, int k, double t) {
    double base = *(const double *)((const char *)&comp->s.v + VAR_INFO[INPUT_VRS[k]].offset);
    double tau = t - comp->s.step_start;
    return base + comp->s.input_der[k][0] * tau + 0.5 * comp->s.input_der[k][1] * tau * tau;
}

double input_rate(const ModelInstance *comp, int k, double t) {
    double tau = t - comp->s.step_start;
    return comp->s.input_der[k][0] + comp->s.input_der[k][1] * tau;
}

int core_input_index(unsigned vr) {
    for (int k = 0; k < N_REAL_INPUTS; k++)
        if (INPUT_VRS[k] == vr) return k;
    return -1;
}

int core_unknown_category(const char *const categories[], size_t n) {
    static const char *known[] = {"logAll", "logStatusWarning", "logStatusDiscard",
                                  "logStatusError", "logSolver"};
    for (size_t i = 0; i < n; i++) {
        int ok = 0;
        for (size_t j = 0; j < sizeof known / sizeof known[0]; j++)
            if (categories[i] && strcmp(categories[i], known[j]) == 0) ok = 1;
        if (!ok) return (int)i;
    }
    return -1;
}

int core_instantiate_check(const ModelInstance *tmp, const char *fn, const char *name,
                           const char *token_name, const char *token) {
    if (!name || !name[0]) {
        fmu_error(tmp, "%s: missing instance name", fn);
        return 0;
    }
    if (!token || strcmp(token, MODEL_GUID) != 0) {
        fmu_error(tmp, "%s: wrong %s %s, expected %s", fn, token_name,
                  token ? token : "(null)", MODEL_GUID);
        return 0;
    }
    return 1;
}

const char *core_life_name(int life) {
    switch (life) {
        case ST_INSTANTIATED: return "Instantiated";
        case ST_INITIALIZATION: return "InitializationMode";
        case ST_EVENT: return "EventMode";
        case ST_CONTINUOUS: return "ContinuousTimeMode";
        case ST_STEP_COMPLETE: return "StepComplete";
        case ST_TERMINATED: return "Terminated";
        case ST_ERROR: return "Error";
        default: return "unknown";
    }
}

int core_allowed(const ModelInstance *comp, const char *fn, int mask, int kinds) {
    if (!comp || comp->s.magic != STATE_MAGIC) return 0;
    if (kinds == ME_ONLY && comp->s.is_cosim) {
        fmu_error(comp, "%s: not available, instance was instantiated for Co-Simulation", fn);
        return 0;
    }
    if (kinds == CS_ONLY && !comp->s.is_cosim) {
        fmu_error(comp, "%s: not available, instance was instantiated for Model Exchange", fn);
        return 0;
    }
    if (!(comp->s.life & mask)) {
        fmu_error(comp, "%s: illegal call in state %s", fn, core_life_name(comp->s.life));
        return 0;
    }
    return 1;
}

void core_reset(ModelInstance *comp) {
    int is_cosim = comp->s.is_cosim;
    memset(&comp->s, 0, sizeof comp->s);
    comp->s.magic = STATE_MAGIC;
    comp->s.size = (unsigned)sizeof(InstanceState);
    strncpy(comp->s.guid, MODEL_GUID, sizeof comp->s.guid - 1);
    comp->s.is_cosim = is_cosim;
    comp->s.life = ST_INSTANTIATED;
    vars_set_start(&comp->s.v);
    for (int i = 0; i < MODEL_MEMORY; i++) comp->s.memory[i] = NAN;
}

void *core_field(ModelInstance *comp, const VarInfo *vi) {
    return (char *)&comp->s.v + vi->offset;
}

/* May this variable be set in the current life state? (FMI 2.0 sec 2.2.7; FMI 3.0
 * sec 2.2.4 has the same rules for our variables; StepComplete = Step Mode) */
static int settable(const ModelInstance *comp, const VarInfo *vi) {
    if (vi->causality == CAUS_INDEPENDENT || vi->causality == CAUS_CALCULATED_PARAMETER ||
        vi->variability == VAR_CONSTANT)
        return 0;
    switch (comp->s.life) {
        case ST_INSTANTIATED:
        case ST_INITIALIZATION:
            return vi->settable_before_init;
        case ST_EVENT:
        case ST_STEP_COMPLETE:
            return vi->causality == CAUS_INPUT ||
                   (vi->causality == CAUS_PARAMETER && vi->variability == VAR_TUNABLE);
        case ST_CONTINUOUS:
            return vi->causality == CAUS_INPUT && vi->variability == VAR_CONTINUOUS;
        default:
            return 0;
    }
}

const VarInfo *core_lookup(const ModelInstance *comp, const char *fn, unsigned vr,
                           VarType type) {
    static const char *type_names[] = {"Real", "Integer", "Boolean"};
    if (vr >= N_VARIABLES) {
        fmu_error(comp, "%s: unknown value reference %u", fn, vr);
        return NULL;
    }
    const VarInfo *vi = &VAR_INFO[vr];
    if (vi->type != type) {
        fmu_error(comp, "%s: variable %s (value reference %u) is of type %s", fn, vi->name, vr,
                  type_names[vi->type]);
        return NULL;
    }
    return vi;
}

int core_check_set(const ModelInstance *comp, const char *fn, unsigned vr, VarType type,
                   double x) {
    const VarInfo *vi = core_lookup(comp, fn, vr, type);
    if (!vi) return 0;
    if (!settable(comp, vi)) {
        fmu_error(comp, "%s: variable %s cannot be set in state %s", fn, vi->name,
                  core_life_name(comp->s.life));
        return 0;
    }
    if (type == VT_REAL && !isfinite(x)) {
        fmu_error(comp, "%s: variable %s: value %g is not finite", fn, vi->name, x);
        return 0;
    }
    if (vi->has_min && x < vi->min) {
        fmu_error(comp, "%s: variable %s: value %g is below its minimum %g", fn, vi->name, x,
                  vi->min);
        return 0;
    }
    if (vi->has_max && x > vi->max) {
        fmu_error(comp, "%s: variable %s: value %g is above its maximum %g", fn, vi->name, x,
                  vi->max);
        return 0;
    }
    return 1;
}

int core_store(ModelInstance *comp, unsigned vr, double x) {
    const VarInfo *vi = &VAR_INFO[vr];
    void *p = core_field(comp, vi);
    if (vi->type == VT_REAL) {
        *(double *)p = x;
        int k = core_input_index(vr);
        if (k >= 0) {
            /* a new input value starts a new extrapolation polynomial */
            comp->s.input_der[k][0] = comp->s.input_der[k][1] = 0.0;
            return 1;
        }
    } else if (vi->type == VT_INTEGER) {
        *(fmi2Integer *)p = (fmi2Integer)x;
    } else {
        *(fmi2Boolean *)p = x != 0.0 ? fmi2True : fmi2False;
    }
    return 0;
}

void core_gather_states(const ModelInstance *comp, double *x) {
    for (int i = 0; i < N_STATES; i++)
        x[i] = *(const double *)((const char *)&comp->s.v + VAR_INFO[STATE_VRS[i]].offset);
}

void core_scatter_states(ModelInstance *comp, const double *x) {
    for (int i = 0; i < N_STATES; i++)
        *(double *)((char *)&comp->s.v + VAR_INFO[STATE_VRS[i]].offset) = x[i];
}

fmi2Status core_derivatives(const ModelInstance *comp, const char *fn, double *d, size_t n) {
    double x[N_STATES > 0 ? N_STATES : 1];
    core_gather_states(comp, x);
    model_rhs(comp, comp->s.time, x, d, NULL, NULL);
    for (size_t i = 0; i < n; i++)
        if (!isfinite(d[i]))
            return fmu_error(comp, "%s: %s = %g is not finite", fn,
                             VAR_INFO[DERIVATIVE_VRS[i]].name, d[i]);
    return fmi2OK;
}

/* ---- FMU states: identity and validation ---- */

/* The header is read field by field so that a block of another model (all models share
 * STATE_MAGIC, the sizes differ) is never read beyond its size field before the size
 * matches ours. */
int core_state_is_ours(const ModelInstance *comp, const char *fn, const void *state) {
    const InstanceState *st = (const InstanceState *)state;
    if (st->magic != STATE_MAGIC) {
        fmu_error(comp, "%s: FMUstate is not an FMU state (freed or foreign memory)", fn);
        return 0;
    }
    if (st->size != sizeof(InstanceState)) {
        fmu_error(comp, "%s: FMUstate of %u bytes belongs to another model (this model's "
                        "states have %zu bytes)", fn, st->size, sizeof(InstanceState));
        return 0;
    }
    if (strncmp(st->guid, MODEL_GUID, sizeof st->guid) != 0) {
        fmu_error(comp, "%s: FMUstate belongs to another model (GUID %.39s, expected %s)", fn,
                  st->guid, MODEL_GUID);
        return 0;
    }
    return 1;
}

int core_must_be_finite(unsigned vr) {
    return VAR_INFO[vr].type == VT_REAL;   /* no variable holds NaN as a marker */
}

static int life_valid(int life, int is_cosim) {
    const int me = ST_INSTANTIATED | ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS |
                   ST_TERMINATED | ST_ERROR;
    const int cs = ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_TERMINATED |
                   ST_ERROR;
    /* exactly one bit, and one of the interface's states */
    return life > 0 && (life & (life - 1)) == 0 && (life & (is_cosim ? cs : me)) != 0;
}

int core_state_valid(const ModelInstance *comp, const char *fn, const InstanceState *st) {
#define BAD(...) do { fmu_error(comp, __VA_ARGS__); return 0; } while (0)
    if (st->is_cosim != comp->s.is_cosim)
        BAD("%s: state was taken from a %s instance", fn,
            st->is_cosim ? "Co-Simulation" : "Model Exchange");
    if (!life_valid(st->life, st->is_cosim))
        BAD("%s: state field life = %d is not a life-cycle state of a %s instance", fn,
            st->life, st->is_cosim ? "Co-Simulation" : "Model Exchange");
    if (!isfinite(st->time)) BAD("%s: state field time = %g is not finite", fn, st->time);
    if (!isfinite(st->step_start))
        BAD("%s: state field step_start = %g is not finite", fn, st->step_start);
    if (!isfinite(st->h_solver) || st->h_solver < 0.0)
        BAD("%s: state field h_solver = %g must be finite and >= 0", fn, st->h_solver);
    for (int k = 0; k < N_REAL_INPUTS; k++)
        for (int d = 0; d < 2; d++)
            if (!isfinite(st->input_der[k][d]))
                BAD("%s: state field input_der[%d][%d] = %g is not finite", fn, k, d,
                    st->input_der[k][d]);
    for (int i = 0; i < MODEL_MEMORY; i++)
        if (isinf(st->memory[i]))  /* NaN: not set */
            BAD("%s: state field memory[%d] = %g is infinite", fn, i, st->memory[i]);
    if (st->n_solver_steps < 0 || st->n_solver_rejected < 0)
        BAD("%s: state field n_solver_steps/n_solver_rejected is negative", fn);
    for (unsigned vr = 0; vr < N_VARIABLES; vr++) {
        const VarInfo *vi = &VAR_INFO[vr];
        const void *p = (const char *)&st->v + vi->offset;
        if (vi->type == VT_REAL) {
            const double x = *(const double *)p;
            if (core_must_be_finite(vr) ? !isfinite(x) : isinf(x))
                BAD("%s: state variable %s = %g is not finite", fn, vi->name, x);
            /* settable variables keep the range their setters enforce */
            if (vi->causality == CAUS_PARAMETER || vi->causality == CAUS_INPUT) {
                if (vi->has_min && x < vi->min)
                    BAD("%s: state variable %s = %g is below its minimum %g", fn, vi->name, x,
                        vi->min);
                if (vi->has_max && x > vi->max)
                    BAD("%s: state variable %s = %g is above its maximum %g", fn, vi->name, x,
                        vi->max);
            }
        } else if (vi->type == VT_INTEGER) {
            const fmi2Integer x = *(const fmi2Integer *)p;
            if ((vi->has_min && x < vi->min) || (vi->has_max && x > vi->max))
                BAD("%s: state variable %s = %d is outside its range [%g, %g]", fn, vi->name,
                    (int)x, vi->has_min ? vi->min : -2147483648.0,
                    vi->has_max ? vi->max : 2147483647.0);
        } else {
            const fmi2Boolean x = *(const fmi2Boolean *)p;
            if (x != fmi2True && x != fmi2False)
                BAD("%s: state variable %s = %d is not a Boolean", fn, vi->name, (int)x);
        }
    }
    if (!isfinite(st->v.time) || st->v.time != st->time)
        BAD("%s: state variable time = %g differs from the state's time %g", fn, st->v.time,
            st->time);
    char why[256];
    const char *bad = model_validate_state(st, why, sizeof why);
    if (bad) BAD("%s: state field %s: %s", fn, bad, why);
#undef BAD
    return 1;
}

/* The first Real that is not a parameter or an input (outputs, states, derivatives,
 * locals) and is not finite, or -1. */
int core_first_nonfinite(const ModelInstance *comp) {
    for (unsigned vr = 0; vr < N_VARIABLES; vr++) {
        if (!core_must_be_finite(vr) || VAR_INFO[vr].causality == CAUS_PARAMETER ||
            VAR_INFO[vr].causality == CAUS_INPUT)
            continue;
        if (!isfinite(*(const double *)((const char *)&comp->s.v + VAR_INFO[vr].offset)))
            return (int)vr;
    }
    return -1;
}

typedef struct { const ModelInstance *comp; } RhsCtx;

static void cs_rhs(const void *ctx, double t, const double *y, double *f, double *J, double *ft) {
    model_rhs(((const RhsCtx *)ctx)->comp, t, y, f, J, ft);
}

/* ---- sensitivities (rosenbrock.h: ros_integrate_sens) ----
 * The model's outputs monodromy (N_STATES x N_STATES, row-major), speed_sensitivity and
 * ratio_sensitivity (N_STATES each) hold S = d z(t) / d(z0, speed_rpm, applied_cvt_ratio):
 * z0 = the states at exitInitializationMode (S = [I | 0] there), parameters at fixed t. */
#if defined(LEN_monodromy)
#define SENS_MAX_P 2
/* relative step of df/dp (central differences): truncation ~ 1e-10 |p^2 d3f/dp3| / |df/dp|,
 * rounding ~ 1e-11 |f| / |p df/dp| */
#define SENS_PARAMETER_STEP 1e-5

/* The parameters with sensitivities: speed_rpm (models with speed_sensitivity outputs),
 * applied_cvt_ratio (with ratio_sensitivity outputs, when solver_ratio_sensitivity is set):
 * their fields in v and their output arrays; returns how many. */
static int sens_parameters(const ModelInstance *comp, ModelVariables *v,
                           double *field[SENS_MAX_P], double *out[SENS_MAX_P],
                           int phase[SENS_MAX_P]) {
    int np = 0;
    (void)comp;
#ifdef LEN_speed_sensitivity
    phase[np] = model_speed_is_phase(comp);
    field[np] = &v->speed_rpm;
    out[np++] = v->speed_sensitivity;
#endif
#ifdef LEN_ratio_sensitivity
    if (v->solver_ratio_sensitivity) {
        phase[np] = 0;
        field[np] = &v->applied_cvt_ratio;
        out[np++] = v->ratio_sensitivity;
    }
#endif
    (void)v; (void)field; (void)out; (void)phase;
    return np;
}

typedef struct {
    const ModelInstance *comp;
    ModelInstance shifted[SENS_MAX_P][2]; /* parameter k at p + dp, p - dp */
} SensRhsCtx;

static void sens_prhs(const void *ctx, int k, int side, double t, const double *y,
                      double *f) {
    const SensRhsCtx *c = (const SensRhsCtx *)ctx;
    model_rhs(&c->shifted[k][side > 0 ? 0 : 1], t, y, f, NULL, NULL);
}

static void sens_rhs(const void *ctx, double t, const double *y, double *f, double *J,
                     double *ft) {
    model_rhs(((const SensRhsCtx *)ctx)->comp, t, y, f, J, ft);
}

/* monodromy = I, parameter sensitivities = 0 */
static void sens_identity(ModelVariables *v) {
    for (int i = 0; i < N_STATES * N_STATES; i++) v->monodromy[i] = 0.0;
    for (int i = 0; i < N_STATES; i++) v->monodromy[i * N_STATES + i] = 1.0;
#ifdef LEN_speed_sensitivity
    for (int i = 0; i < N_STATES; i++) v->speed_sensitivity[i] = 0.0;
#endif
#ifdef LEN_ratio_sensitivity
    for (int i = 0; i < N_STATES; i++) v->ratio_sensitivity[i] = 0.0;
#endif
}

static int sens_integrate(ModelInstance *comp, double *x, double t0, double t1,
                          RosOptions *opt) {
    SensRhsCtx ctx;
    ctx.comp = comp;
    double *field[SENS_MAX_P], *out[SENS_MAX_P];
    int phase[SENS_MAX_P];
    const int np = sens_parameters(comp, &comp->s.v, field, out, phase);
    const int m = N_STATES + np;
    double dp[SENS_MAX_P], p_value[SENS_MAX_P], nominal[N_STATES];
    for (int i = 0; i < N_STATES; i++) nominal[i] = STATE_NOMINALS[i];
    for (int k = 0; k < np; k++) {
        const double p = *field[k];
        p_value[k] = p;
        if (phase[k] && !(p != 0.0)) phase[k] = 0;   /* (t / p) df/dt needs p != 0 */
        const size_t offset = (size_t)((char *)field[k] - (char *)&comp->s.v);
        double *shifted[2];
        for (int side = 0; side < 2; side++) {
            ctx.shifted[k][side] = *comp;
            shifted[side] = (double *)((char *)&ctx.shifted[k][side].s.v + offset);
            *shifted[side] = p + (side == 0 ? 1.0 : -1.0) * SENS_PARAMETER_STEP *
                                     fmax(fabs(p), 1.0);
        }
        dp[k] = 0.5 * (*shifted[0] - *shifted[1]);  /* as represented in double precision */
    }
    double S[N_STATES * (N_STATES + SENS_MAX_P)];
    for (int i = 0; i < N_STATES; i++) {
        for (int j = 0; j < N_STATES; j++) S[i * m + j] = comp->s.v.monodromy[i * N_STATES + j];
        for (int k = 0; k < np; k++) S[i * m + N_STATES + k] = out[k][i];
    }
    unsigned char depends[N_STATES];
    model_jacobian_dependence(comp, depends);
    RosSensitivity sens = {np, sens_prhs, dp, phase, p_value, nominal, depends, S, 0};
#if defined(LEN_state_max_sensitivity)
    double ext_lo_s[N_STATES * (N_STATES + SENS_MAX_P)];
    double ext_hi_s[N_STATES * (N_STATES + SENS_MAX_P)];
    if (opt->ext_min) {
        opt->ext_min_s = ext_lo_s;
        opt->ext_max_s = ext_hi_s;
    }
#endif
    const int rc = ros_integrate_sens(sens_rhs, &ctx, N_STATES, x, t0, t1, &comp->s.h_solver,
                                      opt, &sens);
    if (rc != 0) return rc;
#if defined(LEN_state_max_sensitivity)
    if (opt->ext_min)
        for (int i = 0; i < N_STATES; i++)
            for (int j = 0; j < N_STATES; j++) {
                comp->s.v.state_min_sensitivity[i * N_STATES + j] = ext_lo_s[i * m + j];
                comp->s.v.state_max_sensitivity[i * N_STATES + j] = ext_hi_s[i * m + j];
            }
#endif
    fmu_log(comp, fmi2OK, "logSolver", "sensitivities over [%g, %g]: %d parameter(s), %ld "
            "extra right-hand side evaluations", t0, t1, np, sens.n_evaluations);
    for (int i = 0; i < N_STATES; i++) {
        for (int j = 0; j < N_STATES; j++) comp->s.v.monodromy[i * N_STATES + j] = S[i * m + j];
        for (int k = 0; k < np; k++) out[k][i] = S[i * m + N_STATES + k];
    }
    return 0;
}
#endif

static fmi2Status start_extrema(ModelInstance *comp, const char *fn) {
    if (!comp->s.v.solver_extrema) return fmi2OK;
#if defined(LEN_state_max)
    if (!comp->s.is_cosim)
        return fmu_error(comp, "%s: solver_extrema = true needs a Co-Simulation instance "
                               "(the extrema follow the internal solver)", fn);
    return fmi2OK;
#else
    return fmu_error(comp, "%s: solver_extrema = true: this model has no state_max / "
                           "state_min outputs", fn);
#endif
}

fmi2Status core_start_sensitivities(ModelInstance *comp, const char *fn) {
    const fmi2Status ext = start_extrema(comp, fn);
    if (ext != fmi2OK) return ext;
    if (!comp->s.v.solver_sensitivities) return fmi2OK;
#if defined(LEN_monodromy)
    if (!comp->s.is_cosim)
        return fmu_error(comp, "%s: solver_sensitivities = true needs a Co-Simulation "
                               "instance (the sensitivities follow the internal solver)", fn);
    sens_identity(&comp->s.v);
    return fmi2OK;
#else
    return fmu_error(comp, "%s: solver_sensitivities = true: this model has no monodromy "
                           "outputs", fn);
#endif
}

fmi2Status core_do_step(ModelInstance *comp, const char *fn, double t0, double h) {
    if (!isfinite(h) || !(h > 0.0))
        return fmu_error(comp, "%s: communicationStepSize %g must be > 0", fn, h);
    /* t0 must be the FMU's time up to rounding of the importer's time sum: a fraction of
     * the step size (a gap of that size would go un-integrated) or a few ulps of t */
    const double tol = fmax(1e-9 * h, 8.0 * DBL_EPSILON * fabs(comp->s.time));
    if (!isfinite(t0) || !(fabs(t0 - comp->s.time) <= tol))
        return fmu_error(comp, "%s: currentCommunicationPoint %.17g does not match the "
                               "FMU time %.17g", fn, t0, comp->s.time);
    if (!isfinite(t0 + h) || !(t0 + h > t0))
        return fmu_error(comp, "%s: communicationStepSize %g does not advance the time %.17g "
                               "in double precision", fn, h, t0);
    double x[N_STATES > 0 ? N_STATES : 1];
#if defined(LEN_monodromy)
    const int sensitivities = comp->s.v.solver_sensitivities;
    double x_before[N_STATES];
    if (sensitivities) core_gather_states(comp, x_before);
#endif
    fmi2Status st = model_check_inputs(comp, 1);
    if (st > fmi2Warning) return st;
    comp->s.step_start = t0;
    core_gather_states(comp, x);
    RosOptions opt = {comp->s.v.solver_rtol, comp->s.v.solver_atol, 0.0, 10000000L, 0, 0,
                      NULL, NULL, NULL, NULL};
#if defined(LEN_state_max)
    if (comp->s.v.solver_extrema) {
        opt.ext_min = comp->s.v.state_min;
        opt.ext_max = comp->s.v.state_max;
    }
#endif
    if (comp->s.h_solver <= 0.0) comp->s.h_solver = fmin(h, 1e-4);
    int rc;
#if defined(LEN_monodromy)
    if (sensitivities) {
        /* an input change that makes the states jump (momentum-consistent ratio change) is
         * not differentiated: the sensitivities restart from the states after the jump */
        if (memcmp(x, x_before, sizeof x) != 0) {
            sens_identity(&comp->s.v);
            fmu_log(comp, fmi2OK, "logSolver", "%s: the states jump at t = %g (input "
                    "change); the sensitivities restart there", fn, t0);
        }
        rc = sens_integrate(comp, x, t0, t0 + h, &opt);
    } else
#endif
    {
        RhsCtx ctx = {comp};
        rc = N_STATES > 0 ? ros_integrate(cs_rhs, &ctx, N_STATES, x, t0, t0 + h,
                                          &comp->s.h_solver, &opt) : 0;
    }
    comp->s.n_solver_steps += opt.n_steps;
    comp->s.n_solver_rejected += opt.n_rejected;
    if (rc != 0) {
        static const char *why[] = {"", "step size underflow", "too many steps",
                                    "singular iteration matrix", "non-finite state"};
        comp->s.life = ST_ERROR;
        return fmu_error(comp, "%s: solver failed at t in [%g, %g]: %s", fn, t0, t0 + h,
                         why[-rc]);
    }
    core_scatter_states(comp, x);
    comp->s.time = t0 + h;
    comp->s.v.time = comp->s.time;
    /* input polynomials end with the step; inputs hold their last set value */
    for (int k = 0; k < N_REAL_INPUTS; k++) comp->s.input_der[k][0] = comp->s.input_der[k][1] = 0.0;
    comp->s.step_start = comp->s.time;
    model_update(comp);
    const int bad = core_first_nonfinite(comp);
    if (bad >= 0) {
        comp->s.life = ST_ERROR;
        return fmu_error(comp, "%s: %s = %g at t = %g is not finite", fn, VAR_INFO[bad].name,
                         *(const double *)((const char *)&comp->s.v + VAR_INFO[bad].offset),
                         comp->s.time);
    }
    fmu_log(comp, fmi2OK, "logSolver", "doStep t=%g h=%g: %ld steps, %ld rejected", t0, h,
            opt.n_steps, opt.n_rejected);
    return st;
}

/* Value of the Jacobian row r (derivatives then real outputs) at time t, inputs held at their
 * current values: the row's variable after model_update at that time. */
static double row_value_at(ModelInstance *comp, int r, double t) {
    comp->s.time = t;
    comp->s.v.time = t;
    model_update(comp);
    unsigned vr = r < N_STATES ? DERIVATIVE_VRS[r] : 0;
    if (r >= N_STATES)
        for (unsigned k = 0; k < N_VARIABLES; k++)
            if (JAC_ROW_OF_VR[k] == r) vr = k;
    return *(const double *)((const char *)&comp->s.v + VAR_INFO[vr].offset);
}

/* Partial derivatives of the Jacobian rows with respect to time (the independent variable),
 * states and inputs held: the derivative rows from the right-hand side's df/dt (the one the
 * Co-Simulation solver uses), the output rows by a central difference of model_update in
 * time (outputs that do not depend on time give exactly 0). */
static void time_column(ModelInstance *comp, double *dt_col) {
    InstanceState saved = comp->s;
    for (int k = 0; k < N_REAL_INPUTS; k++) comp->s.input_der[k][0] = comp->s.input_der[k][1] = 0.0;
    comp->s.step_start = comp->s.time;
    const double t = comp->s.time;
    if (N_STATES > 0) {
        double x[N_STATES > 0 ? N_STATES : 1], dx[N_STATES > 0 ? N_STATES : 1];
        core_gather_states(comp, x);
        model_rhs(comp, t, x, dx, NULL, dt_col);
    }
    const double h = 1e-6 * fmax(1.0, fabs(t));
    for (int r = N_STATES; r < N_JAC_ROWS; r++) {
        const double up = row_value_at(comp, r, t + h);
        const double down = row_value_at(comp, r, t - h);
        dt_col[r] = (up - down) / (2.0 * h);
    }
    comp->s = saved;
}

fmi2Status core_directional_derivative(ModelInstance *comp, const char *fn, unsigned vr_base,
                                       const unsigned unknown[], size_t n_unknown,
                                       const unsigned known[], size_t n_known,
                                       const double seed[], double out[]) {
    for (size_t i = 0; i < n_unknown; i++)
        if (unknown[i] >= N_VARIABLES || JAC_ROW_OF_VR[unknown[i]] < 0)
            return fmu_error(comp, "%s: value reference %u is not a state derivative or a "
                                   "Real output", fn, unknown[i] + vr_base);
    int with_time = 0;
    for (size_t j = 0; j < n_known; j++) {
        if (known[j] < N_VARIABLES && VAR_INFO[known[j]].causality == CAUS_INDEPENDENT) {
            with_time = 1;
            continue;
        }
        if (known[j] >= N_VARIABLES || JAC_COL_OF_VR[known[j]] < 0)
            return fmu_error(comp, "%s: value reference %u is not time, a state or a Real "
                                   "input", fn, known[j] + vr_base);
    }
    double J[N_JAC_ROWS * N_JAC_COLS];
    double dt_col[N_JAC_ROWS > 0 ? N_JAC_ROWS : 1];
    if (with_time) time_column(comp, dt_col);
    model_update(comp);
    model_jacobian(comp, J);
    for (size_t i = 0; i < n_unknown; i++) {
        int r = JAC_ROW_OF_VR[unknown[i]];
        double acc = 0.0;
        for (size_t j = 0; j < n_known; j++) {
            int c = JAC_COL_OF_VR[known[j]];
            acc += (c < 0 ? dt_col[r] : J[r * N_JAC_COLS + c]) * seed[j];
        }
        if (!isfinite(acc))
            return fmu_error(comp, "%s: the derivative of %s is not finite (%g)", fn,
                             VAR_INFO[unknown[i]].name, acc);
        out[i] = acc;
    }
    return fmi2OK;
}
