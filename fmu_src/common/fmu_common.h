/* Shared FMI plumbing for every model in fmu_src/. A model provides a variables table
 * (variables.toml -> generated model_vars.h/.c) and the hooks declared at the end of this
 * file; it never sees the FMI API. No global mutable state: everything lives in the
 * instance, and the serialized part (InstanceState) holds no pointers. */
#ifndef FMU_COMMON_H
#define FMU_COMMON_H

#include <stddef.h>
#include "fmu_types.h"
#include "model_vars.h"

typedef enum { VT_REAL, VT_INTEGER, VT_BOOLEAN } VarType;
typedef enum {
    CAUS_PARAMETER, CAUS_CALCULATED_PARAMETER, CAUS_INPUT, CAUS_OUTPUT, CAUS_LOCAL, CAUS_INDEPENDENT
} Causality;
typedef enum { VAR_CONSTANT, VAR_FIXED, VAR_TUNABLE, VAR_DISCRETE, VAR_CONTINUOUS } Variability;

typedef struct {
    const char *name;
    VarType type;
    Causality causality;
    Variability variability;
    int settable_before_init; /* initial = exact or approx (or an input) */
    size_t offset;            /* into ModelVariables */
    int has_min, has_max;
    double min, max;
} VarInfo;

/* generated in model_vars.c */
extern const VarInfo VAR_INFO[N_VARIABLES];
extern const unsigned STATE_VRS[N_STATES > 0 ? N_STATES : 1];
extern const double STATE_NOMINALS[N_STATES > 0 ? N_STATES : 1]; /* nominal attributes */
extern const unsigned DERIVATIVE_VRS[N_STATES > 0 ? N_STATES : 1];
extern const unsigned INPUT_VRS[N_REAL_INPUTS > 0 ? N_REAL_INPUTS : 1];
extern const int JAC_ROW_OF_VR[N_VARIABLES]; /* derivative or real output -> row, else -1 */
extern const int JAC_COL_OF_VR[N_VARIABLES]; /* state or real input -> column, else -1 */
void vars_set_start(ModelVariables *v);

/* Instance life-cycle states (FMI 2.0 sec 3.2.3 / 4.2.4), as bits for the masks. */
typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INITIALIZATION = 1 << 1,
    ST_EVENT = 1 << 2,          /* ME */
    ST_CONTINUOUS = 1 << 3,     /* ME */
    ST_STEP_COMPLETE = 1 << 4,  /* CS */
    ST_TERMINATED = 1 << 5,
    ST_ERROR = 1 << 6
} LifeState;

/* Masks of the states a function of fmi2_plumbing.c / fmi3_plumbing.c is allowed in, and the
 * interface kinds it exists for. */
#define ALL_STATES (ST_INSTANTIATED | ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS | \
                    ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR)
#define AFTER_INIT (ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS | ST_STEP_COMPLETE | \
                    ST_TERMINATED | ST_ERROR)
enum { ME_ONLY = 1, CS_ONLY = 2, BOTH = 3 };

#define MODEL_MEMORY 8
#define STATE_MAGIC 0x544D4443u /* "TMDC" */

/* Everything that defines where a simulation is. Plain data: copied by
 * fmi2GetFMUstate and serialized byte-for-byte. */
typedef struct {
    unsigned magic;
    unsigned size;
    char guid[40];
    int life;                  /* LifeState */
    int is_cosim;
    double time;
    double step_start;         /* time the input derivatives refer to */
    double h_solver;           /* internal step size carried between doSteps */
    double input_der[N_REAL_INPUTS > 0 ? N_REAL_INPUTS : 1][2]; /* 1st, 2nd time derivative */
    double memory[MODEL_MEMORY];   /* model-private scalars (no pointers) */
    long long n_solver_steps;
    long long n_solver_rejected;
    ModelVariables v;
} InstanceState;

typedef struct {
    InstanceState s;
    /* not part of the FMU state */
    const fmi2CallbackFunctions *cb; /* FMI 2.0 */
    void *env3;                      /* FMI 3.0: instanceEnvironment */
    void (*logger3)(void);           /* FMI 3.0: fmi3LogMessageCallback, cast back on use */
    char *instance_name;
    int logging_on;
} ModelInstance;

/* Deliver an already formatted message to the importer's logger: implemented once per FMI
 * version (fmi2_plumbing.c, fmi3_plumbing.c); fmu_log & co. in fmu_core.c call it. */
void fmu_emit(const ModelInstance *comp, fmi2Status status, const char *category,
              const char *msg);
/* printf-style checking of the messages: MinGW builds use MinGW's C99 printf
 * (__USE_MINGW_ANSI_STDIO=1, so %zu works with msvcrt), checked as gnu_printf */
#if defined(__MINGW32__) && defined(__USE_MINGW_ANSI_STDIO) && __USE_MINGW_ANSI_STDIO
#define FMU_PRINTF(fmt, args) __attribute__((format(gnu_printf, fmt, args)))
#elif defined(__GNUC__)
#define FMU_PRINTF(fmt, args) __attribute__((format(printf, fmt, args)))
#else
#define FMU_PRINTF(fmt, args)
#endif
void fmu_log(const ModelInstance *comp, fmi2Status status, const char *category,
             const char *fmt, ...)
    FMU_PRINTF(4, 5);
fmi2Status fmu_error(const ModelInstance *comp, const char *fmt, ...)
    FMU_PRINTF(2, 3);
fmi2Status fmu_warning(const ModelInstance *comp, const char *fmt, ...)
    FMU_PRINTF(2, 3);

/* fmi2OK if bad (the name of an invalid parameter) is NULL, else the error "invalid
 * parameter <why>" of exitInitializationMode: the usual end of model_validate(). */
fmi2Status fmu_invalid_parameter(const ModelInstance *comp, const char *bad, const char *why);

/* Value of real input k (index into INPUT_VRS) at time t, extrapolated with the input
 * derivatives set for the current communication step (FMI 2.0 canInterpolateInputs). */
double input_value(const ModelInstance *comp, int k, double t);
double input_rate(const ModelInstance *comp, int k, double t);

/* ---- fmu_core.c: the interface-independent plumbing (FMI 2.0 and 3.0) ---- */
int core_input_index(unsigned vr);
/* index of the first of n categories that is not one of the LogCategories of
 * modelDescription.xml, or -1 */
int core_unknown_category(const char *const categories[], size_t n);
const char *core_life_name(int life);
/* 1 if fn may be called on comp now: comp is a live instance, of the interface kind kinds
 * (ME_ONLY, CS_ONLY, BOTH) and in one of the life states of mask; else 0 (logged when comp
 * is an instance) */
int core_allowed(const ModelInstance *comp, const char *fn, int mask, int kinds);
/* 1 if an instance may be created: the instance name is given and token (the GUID /
 * instantiationToken, named token_name in the message) is MODEL_GUID; else 0, logged
 * through the stand-in instance tmp */
int core_instantiate_check(const ModelInstance *tmp, const char *fn, const char *name,
                           const char *token_name, const char *token);
void core_reset(ModelInstance *comp);               /* back to Instantiated, start values */
void *core_field(ModelInstance *comp, const VarInfo *vi);
const VarInfo *core_lookup(const ModelInstance *comp, const char *fn, unsigned vr,
                           VarType type);           /* NULL (logged) if unknown/wrong type */
/* 1 if vr may be set to x now (type, life state, finite, min/max), else 0 (logged) */
int core_check_set(const ModelInstance *comp, const char *fn, unsigned vr, VarType type,
                   double x);
int core_store(ModelInstance *comp, unsigned vr, double x); /* 1 if an input changed */
void core_gather_states(const ModelInstance *comp, double *x);
void core_scatter_states(ModelInstance *comp, const double *x);
/* d (n = N_STATES entries) = the state derivatives now; fmi2Error (logged as "fn: <name> =
 * <value> is not finite") if one is not finite, else fmi2OK */
fmi2Status core_derivatives(const ModelInstance *comp, const char *fn, double *d, size_t n);
/* 1 if state (an FMUstate pointer handed in by the importer) is a state of this model:
 * magic, size and GUID of the header; else 0, logged naming fn */
int core_state_is_ours(const ModelInstance *comp, const char *fn, const void *state);
/* 1 if every field of st (a state of this model, e.g. deserialized bytes) is valid for comp:
 * interface kind, life-cycle state, finite times and input derivatives, variables finite
 * and within their declared ranges, the model's own fields (model_validate_state); else 0,
 * logged naming fn and the field */
int core_state_valid(const ModelInstance *comp, const char *fn, const InstanceState *st);
/* 1 if variable vr must always hold a finite value: every Real (no variable uses NaN as a
 * marker; importers treat a NaN from getReal as an error) */
int core_must_be_finite(unsigned vr);
/* value reference of the first Real of comp that is not a parameter or an input and is
 * not finite, or -1 */
int core_first_nonfinite(const ModelInstance *comp);
/* At exitInitializationMode: with solver_sensitivities, S = [I | 0] in the sensitivity
 * outputs (fmi2Error naming fn if the model has none or the instance is Model Exchange). */
fmi2Status core_start_sensitivities(ModelInstance *comp, const char *fn);
fmi2Status core_do_step(ModelInstance *comp, const char *fn, double t0, double h);
/* Directional derivative of the unknowns (state derivatives, Real outputs) for the seed of
 * the knowns (time, states, Real inputs), internal value references; vr_base is added to
 * the value references that messages print (the interface's numbering). */
fmi2Status core_directional_derivative(ModelInstance *comp, const char *fn, unsigned vr_base,
                                       const unsigned unknown[], size_t n_unknown,
                                       const unsigned known[], size_t n_known,
                                       const double seed[], double out[]);

/* ---- hooks each model implements in its model.c ---- */
/* Check parameters at exitInitializationMode; log and return fmi2Error naming the bad one. */
fmi2Status model_validate(ModelInstance *comp);
/* Clamp/check inputs (called at exitInitializationMode, before every doStep and on ME input
 * changes); cosim_step != 0 at the start of a CS step (may adjust states, e.g. momentum). */
fmi2Status model_check_inputs(ModelInstance *comp, int cosim_step);
/* State derivatives dx = f(t, x) with inputs from input_value(); J (N_STATES^2, row-major)
 * and ft (df/dt) when not NULL. */
void model_rhs(const ModelInstance *comp, double t, const double *x, double *dx,
               double *J, double *ft);
/* Fill calculated parameters, derivatives and outputs in comp->s.v from states/inputs. */
void model_update(ModelInstance *comp);
/* Full Jacobian, N_JAC_ROWS x N_JAC_COLS row-major: rows = derivatives then real outputs,
 * columns = states then real inputs (layout in model_vars.h). */
void model_jacobian(const ModelInstance *comp, double *J);
/* Check the model's own fields of a state before it is accepted (set or deserialized):
 * discrete fields used as counts or indices, fields with a fixed set of values, parameter
 * relations once initialized. Return the name of the first bad field (reason written to
 * why) or NULL. The generic checks of core_state_valid() have passed. */
const char *model_validate_state(const InstanceState *st, char *why, size_t n);
#ifdef LEN_speed_sensitivity
/* Models with speed_sensitivity outputs: 1 if the right-hand side depends on speed_rpm only
 * through the forcing phase s pi t / 30 (constant speed, no run-up), so that
 * df/ds = (t / s) df/dt exactly; 0 otherwise (df/ds by central differences). */
int model_speed_is_phase(const ModelInstance *comp);
#endif
#ifdef LEN_monodromy
/* Models with monodromy outputs: which states the sensitivity integration's extended
 * Jacobian J~ = [df/dz | df/dp] (p: speed_rpm, and applied_cvt_ratio with
 * solver_ratio_sensitivity) depends on, from the model's equations: depends[k] = 1 if it
 * may depend on state k; 0 promises dJ~/dz_k = 0 and saves a Jacobian difference per
 * solver step. */
void model_jacobian_dependence(const ModelInstance *comp, unsigned char *depends);
#endif
#ifdef MODEL_TIME_EVENTS
/* Model Exchange time events ([model] time_events in variables.toml): called by
 * fmi2NewDiscreteStates; performs what is due at comp->s.time and returns the time of the
 * next time event. */
double model_time_event(ModelInstance *comp);
#endif

#endif
