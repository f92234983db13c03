/* FMI 3.0 Model Exchange and Co-Simulation functions for every model, from the same model
 * hooks and the same interface-independent core (fmu_core.c) as the FMI 2.0 build; only
 * this file differs. Scheduled Execution, clocks and the Co-Simulation Event Mode are not
 * provided: their functions exist (an importer may look them up) and answer fmi3Error /
 * NULL with a log line.
 * FMI 2.0 types in the model hooks (fmi2Status, fmi2Real, fmi2Integer, fmi2Boolean) map
 * one to one: fmi3Status has the same values for OK..Fatal, Float64 = double,
 * Int32 = int, Boolean is converted. Step Mode is kept as ST_STEP_COMPLETE, Event Mode and
 * Continuous-Time Mode (Model Exchange) as ST_EVENT and ST_CONTINUOUS. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_common.h"

/* ---------- logging ---------- */

/* Deliver one formatted message to the FMI 3.0 logger (filtering is in fmu_core.c). */
void fmu_emit(const ModelInstance *comp, fmi2Status status, const char *category,
              const char *msg) {
    if (!comp->logger3) return;
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)comp->logger3;
    logger(comp->env3, (fmi3Status)status, category, msg);
}

/* ---------- state checks (FMI 3.0 sec 3.2 Model Exchange, sec 4.2 Co-Simulation without
 * Event Mode) ---------- */

#define CHECK_KIND(fn, mask, kinds)                         \
    ModelInstance *comp = (ModelInstance *)instance;        \
    if (!core_allowed(comp, fn, mask, kinds)) return fmi3Error

#define CHECK(fn, mask) CHECK_KIND(fn, mask, BOTH)
#define CHECK_ME(fn, mask) CHECK_KIND(fn, mask, ME_ONLY)
#define CHECK_CS(fn, mask) CHECK_KIND(fn, mask, CS_ONLY)

#define CHECK_ARRAY(fn, ptr, n) \
    if ((n) > 0 && !(ptr)) return (fmi3Status)fmu_error(comp, "%s: NULL array", fn)

#define UNSUPPORTED(fn, what)                                                        \
    CHECK(fn, ALL_STATES);                                                            \
    return (fmi3Status)fmu_error(comp, "%s: not supported (%s)", fn, what)

/* ---------- inquire, instantiate, free ---------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn,
                               size_t nCategories, const fmi3String categories[]) {
    CHECK("fmi3SetDebugLogging", ALL_STATES);
    CHECK_ARRAY("fmi3SetDebugLogging", categories, nCategories);
    const int bad = core_unknown_category(categories, nCategories);
    if (bad >= 0)
        return (fmi3Status)fmu_error(comp, "fmi3SetDebugLogging: unknown log category %s",
                                     categories[bad] ? categories[bad] : "(null)");
    comp->logging_on = loggingOn ? 1 : 0;
    return fmi3OK;
}

/* The checks and the allocation both interfaces share; NULL (logged) if the arguments are
 * refused. reject: a reason to refuse the interface's own arguments, or NULL. */
static ModelInstance *instantiate(const char *fn, fmi3String instanceName, fmi3String token,
                                  fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                  fmi3LogMessageCallback logMessage, int is_cosim,
                                  const char *reject) {
    ModelInstance tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.env3 = env;
    tmp.logger3 = (void (*)(void))logMessage;
    tmp.logging_on = 1;
    tmp.s.magic = STATE_MAGIC;
    if (!core_instantiate_check(&tmp, fn, instanceName, "instantiationToken", token))
        return NULL;
    if (reject) {
        fmu_error(&tmp, "%s: %s", fn, reject);
        return NULL;
    }
    ModelInstance *comp = calloc(1, sizeof(ModelInstance));
    if (!comp) return NULL;
    size_t len = strlen(instanceName) + 1;
    comp->instance_name = malloc(len);
    if (!comp->instance_name) {
        free(comp);
        return NULL;
    }
    memcpy(comp->instance_name, instanceName, len);
    comp->env3 = env;
    comp->logger3 = (void (*)(void))logMessage;
    comp->logging_on = loggingOn ? 1 : 0;
    comp->s.is_cosim = is_cosim;
    core_reset(comp);
    fmu_log(comp, fmi2OK, "logAll", "instantiated %s for %s (FMI 3.0)", MODEL_NAME,
            is_cosim ? "Co-Simulation" : "Model Exchange");
    return comp;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String token,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath; (void)visible;
    return instantiate("fmi3InstantiateModelExchange", instanceName, token, loggingOn,
                       instanceEnvironment, logMessage, 0, NULL);
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String token, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)token; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: not supported (Model Exchange and "
                   "Co-Simulation only)");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)intermediateUpdate;
    const char *reject =
        eventModeUsed ? "Event Mode is not supported (hasEventMode = false)"
        : nRequiredIntermediateVariables > 0 ? "intermediate variable access is not supported"
                                             : NULL;
    return instantiate("fmi3InstantiateCoSimulation", instanceName, instantiationToken,
                       loggingOn, instanceEnvironment, logMessage, 1, reject);
}

void fmi3FreeInstance(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!comp || comp->s.magic != STATE_MAGIC) return;
    comp->s.magic = 0;
    free(comp->instance_name);
    free(comp);
}

/* ---------- life cycle ---------- */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    CHECK("fmi3EnterInitializationMode", ST_INSTANTIATED);
    (void)toleranceDefined; (void)tolerance;
    if (!isfinite(startTime))
        return (fmi3Status)fmu_error(comp, "fmi3EnterInitializationMode: startTime is not "
                                           "finite");
    if (stopTimeDefined && !(stopTime >= startTime))
        return (fmi3Status)fmu_error(comp, "fmi3EnterInitializationMode: stopTime %g < "
                                           "startTime %g", stopTime, startTime);
    comp->s.time = startTime;
    comp->s.v.time = startTime;
    comp->s.life = ST_INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK("fmi3ExitInitializationMode", ST_INITIALIZATION);
    if (!(comp->s.v.solver_rtol > 0.0) || !(comp->s.v.solver_atol > 0.0))
        return (fmi3Status)fmu_error(comp, "fmi3ExitInitializationMode: solver_rtol and "
                                           "solver_atol must be > 0 (got %g, %g)",
                                     comp->s.v.solver_rtol, comp->s.v.solver_atol);
    fmi2Status st = model_validate(comp);
    if (st > fmi2Warning) return (fmi3Status)st;
    fmi2Status st2 = model_check_inputs(comp, 0);
    if (st2 > fmi2Warning) return (fmi3Status)st2;
    model_update(comp);
    fmi2Status st3 = core_start_sensitivities(comp, "fmi3ExitInitializationMode");
    if (st3 > fmi2Warning) return (fmi3Status)st3;
    comp->s.step_start = comp->s.time;
    comp->s.life = comp->s.is_cosim ? ST_STEP_COMPLETE : ST_EVENT;
    return (fmi3Status)(st > st2 ? st : st2);
}

/* Model Exchange only: the Co-Simulation interface has hasEventMode = false. */
fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    CHECK_ME("fmi3EnterEventMode", ST_EVENT | ST_CONTINUOUS);
    comp->s.life = ST_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    CHECK("fmi3Terminate", ST_EVENT | ST_CONTINUOUS | ST_STEP_COMPLETE);
    comp->s.life = ST_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    CHECK("fmi3Reset", ALL_STATES);
    core_reset(comp);
    return fmi3OK;
}

/* ---------- get / set ---------- */

/* FMI 3.0 value references are the variables' 1-based positions in ModelVariables (time = 1),
 * the internal ones (VAR_INFO, model_vars.h) start at 0: the interface adds VR3_OFFSET
 * (build_tools/xmlgen.py writes the same offset into modelDescription.xml). A
 * ModelStructure dependency then names the same variable whether it is read as a value
 * reference (FMI 3.0) or as an FMI 2.0-style index. */
#define VR3_OFFSET 1u

/* the internal value reference of vr, or 0 (logged) if vr names no variable */
static int internal_vr(const ModelInstance *comp, const char *fn, fmi3ValueReference vr,
                       unsigned *out) {
    if (vr < VR3_OFFSET || vr - VR3_OFFSET >= N_VARIABLES) {
        fmu_error(comp, "%s: unknown value reference %u", fn, (unsigned)vr);
        return 0;
    }
    *out = (unsigned)(vr - VR3_OFFSET);
    return 1;
}

static int values_dirty(const ModelInstance *comp) {
    return comp->s.life & (ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS | ST_STEP_COMPLETE);
}

static fmi3Status get_values(ModelInstance *comp, const char *fn, VarType type,
                             const fmi3ValueReference vr[], size_t nvr, void *values,
                             size_t n_values) {
    CHECK_ARRAY(fn, vr, nvr);
    CHECK_ARRAY(fn, values, nvr);
    if (n_values != nvr)
        return (fmi3Status)fmu_error(comp, "%s: nValues = %zu, expected %zu (scalars only)",
                                     fn, n_values, nvr);
    if (type == VT_REAL && values_dirty(comp)) model_update(comp);
    for (size_t i = 0; i < nvr; i++) {
        unsigned k;
        if (!internal_vr(comp, fn, vr[i], &k)) return fmi3Error;
        const VarInfo *vi = core_lookup(comp, fn, k, type);
        if (!vi) return fmi3Error;
        const void *p = core_field(comp, vi);
        if (core_must_be_finite(k) && !isfinite(*(const fmi2Real *)p))
            return (fmi3Status)fmu_error(comp, "%s: %s = %g is not finite", fn, vi->name,
                             *(const fmi2Real *)p);
        if (type == VT_REAL) ((fmi3Float64 *)values)[i] = *(const fmi2Real *)p;
        else if (type == VT_INTEGER) ((fmi3Int32 *)values)[i] = *(const fmi2Integer *)p;
        else ((fmi3Boolean *)values)[i] = *(const fmi2Boolean *)p != 0;
    }
    return fmi3OK;
}

static double value_at(VarType type, const void *values, size_t i) {
    return type == VT_REAL      ? ((const fmi3Float64 *)values)[i]
           : type == VT_INTEGER ? ((const fmi3Int32 *)values)[i]
                                : (((const fmi3Boolean *)values)[i] ? 1.0 : 0.0);
}

static fmi3Status set_values(ModelInstance *comp, const char *fn, VarType type,
                             const fmi3ValueReference vr[], size_t nvr, const void *values,
                             size_t n_values) {
    CHECK_ARRAY(fn, vr, nvr);
    CHECK_ARRAY(fn, values, nvr);
    if (n_values != nvr)
        return (fmi3Status)fmu_error(comp, "%s: nValues = %zu, expected %zu (scalars only)",
                                     fn, n_values, nvr);
    unsigned k;
    for (size_t i = 0; i < nvr; i++)
        if (!internal_vr(comp, fn, vr[i], &k) ||
            !core_check_set(comp, fn, k, type, value_at(type, values, i)))
            return fmi3Error;
    int input_changed = 0;
    for (size_t i = 0; i < nvr; i++)
        input_changed |= core_store(comp, vr[i] - VR3_OFFSET, value_at(type, values, i));
    if (input_changed && (comp->s.life & (ST_EVENT | ST_CONTINUOUS | ST_STEP_COMPLETE)))
        return (fmi3Status)model_check_inputs(comp, 0);
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    CHECK("fmi3GetFloat64", ALL_STATES);
    /* FMI 3.0: values may be read in Instantiated too (start values / time) */
    return get_values(comp, "fmi3GetFloat64", VT_REAL, vr, nvr, values, nValues);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int32 values[], size_t nValues) {
    CHECK("fmi3GetInt32", ALL_STATES);
    return get_values(comp, "fmi3GetInt32", VT_INTEGER, vr, nvr, values, nValues);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Boolean values[], size_t nValues) {
    CHECK("fmi3GetBoolean", ALL_STATES);
    return get_values(comp, "fmi3GetBoolean", VT_BOOLEAN, vr, nvr, values, nValues);
}

/* where values may be set (Float64, the type of the inputs, also in Continuous-Time Mode) */
#define SETTABLE (ST_INSTANTIATED | ST_INITIALIZATION | ST_EVENT | ST_STEP_COMPLETE)

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    CHECK("fmi3SetFloat64", SETTABLE | ST_CONTINUOUS);
    return set_values(comp, "fmi3SetFloat64", VT_REAL, vr, nvr, values, nValues);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int32 values[], size_t nValues) {
    CHECK("fmi3SetInt32", SETTABLE);
    return set_values(comp, "fmi3SetInt32", VT_INTEGER, vr, nvr, values, nValues);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues) {
    CHECK("fmi3SetBoolean", SETTABLE);
    return set_values(comp, "fmi3SetBoolean", VT_BOOLEAN, vr, nvr, values, nValues);
}

/* The types the models do not use: an empty call is fine, any variable is unknown. */
#define NO_SUCH_TYPE(name, ctype, mask)                                                   \
    fmi3Status name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,    \
                    ctype values[], size_t nValues) {                                     \
        CHECK(#name, mask);                                                               \
        (void)values; (void)nValues;                                                      \
        if (nvr == 0) return fmi3OK;                                                      \
        return (fmi3Status)fmu_error(comp, "%s: value reference %u is not a variable of " \
                                           "this type", #name, vr ? (unsigned)vr[0] : 0u); \
    }
NO_SUCH_TYPE(fmi3GetFloat32, fmi3Float32, ALL_STATES)
NO_SUCH_TYPE(fmi3GetInt8, fmi3Int8, ALL_STATES)
NO_SUCH_TYPE(fmi3GetUInt8, fmi3UInt8, ALL_STATES)
NO_SUCH_TYPE(fmi3GetInt16, fmi3Int16, ALL_STATES)
NO_SUCH_TYPE(fmi3GetUInt16, fmi3UInt16, ALL_STATES)
NO_SUCH_TYPE(fmi3GetUInt32, fmi3UInt32, ALL_STATES)
NO_SUCH_TYPE(fmi3GetInt64, fmi3Int64, ALL_STATES)
NO_SUCH_TYPE(fmi3GetUInt64, fmi3UInt64, ALL_STATES)
NO_SUCH_TYPE(fmi3GetString, fmi3String, ALL_STATES)
NO_SUCH_TYPE(fmi3SetFloat32, const fmi3Float32, SETTABLE)
NO_SUCH_TYPE(fmi3SetInt8, const fmi3Int8, SETTABLE)
NO_SUCH_TYPE(fmi3SetUInt8, const fmi3UInt8, SETTABLE)
NO_SUCH_TYPE(fmi3SetInt16, const fmi3Int16, SETTABLE)
NO_SUCH_TYPE(fmi3SetUInt16, const fmi3UInt16, SETTABLE)
NO_SUCH_TYPE(fmi3SetUInt32, const fmi3UInt32, SETTABLE)
NO_SUCH_TYPE(fmi3SetInt64, const fmi3Int64, SETTABLE)
NO_SUCH_TYPE(fmi3SetUInt64, const fmi3UInt64, SETTABLE)
NO_SUCH_TYPE(fmi3SetString, const fmi3String, SETTABLE)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    CHECK("fmi3GetBinary", ALL_STATES);
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    if (nvr == 0) return fmi3OK;
    return (fmi3Status)fmu_error(comp, "fmi3GetBinary: the model has no Binary variables");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    CHECK("fmi3SetBinary", SETTABLE);
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    if (nvr == 0) return fmi3OK;
    return (fmi3Status)fmu_error(comp, "fmi3SetBinary: the model has no Binary variables");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    (void)vr; (void)nvr; (void)values;
    UNSUPPORTED("fmi3GetClock", "the model has no clocks");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    (void)vr; (void)nvr; (void)values;
    UNSUPPORTED("fmi3SetClock", "the model has no clocks");
}

/* ---------- dependencies, FMU state, derivatives ---------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    UNSUPPORTED("fmi3GetNumberOfVariableDependencies", "see ModelStructure");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    UNSUPPORTED("fmi3GetVariableDependencies", "see ModelStructure");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    CHECK("fmi3GetFMUState", ALL_STATES);
    if (!FMUState) return (fmi3Status)fmu_error(comp, "fmi3GetFMUState: FMUState is NULL");
    InstanceState *st = (InstanceState *)*FMUState;
    if (!st) {
        st = calloc(1, sizeof(InstanceState));
        if (!st) return (fmi3Status)fmu_error(comp, "fmi3GetFMUState: out of memory");
    } else if (!core_state_is_ours(comp, "fmi3GetFMUState", st)) {
        return fmi3Error;
    }
    memcpy(st, &comp->s, sizeof *st);
    *FMUState = st;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    CHECK("fmi3SetFMUState", ALL_STATES);
    if (!FMUState) return (fmi3Status)fmu_error(comp, "fmi3SetFMUState: FMUState is NULL");
    const InstanceState *st = (const InstanceState *)FMUState;
    if (!core_state_is_ours(comp, "fmi3SetFMUState", st) ||
        !core_state_valid(comp, "fmi3SetFMUState", st))
        return fmi3Error;
    memcpy(&comp->s, st, sizeof comp->s);
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    CHECK("fmi3FreeFMUState", ALL_STATES);
    if (!FMUState) return (fmi3Status)fmu_error(comp, "fmi3FreeFMUState: FMUState is NULL");
    if (*FMUState) {
        if (!core_state_is_ours(comp, "fmi3FreeFMUState", *FMUState)) return fmi3Error;
        ((InstanceState *)*FMUState)->magic = 0;
        free(*FMUState);
    }
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    CHECK("fmi3SerializedFMUStateSize", ALL_STATES);
    if (!FMUState || !size)
        return (fmi3Status)fmu_error(comp, "fmi3SerializedFMUStateSize: NULL argument");
    if (!core_state_is_ours(comp, "fmi3SerializedFMUStateSize", FMUState)) return fmi3Error;
    *size = sizeof(InstanceState);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    CHECK("fmi3SerializeFMUState", ALL_STATES);
    if (!FMUState || !serializedState)
        return (fmi3Status)fmu_error(comp, "fmi3SerializeFMUState: NULL argument");
    if (!core_state_is_ours(comp, "fmi3SerializeFMUState", FMUState)) return fmi3Error;
    if (size < sizeof(InstanceState))
        return (fmi3Status)fmu_error(comp, "fmi3SerializeFMUState: buffer of %zu bytes, need "
                                           "%zu", size, sizeof(InstanceState));
    memcpy(serializedState, FMUState, sizeof(InstanceState));
    return fmi3OK;
}

/* The bytes are validated field by field (core_state_valid) before a state is made of them;
 * a rejected call leaves *FMUState unchanged. */
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    CHECK("fmi3DeserializeFMUState", ALL_STATES);
    if (!serializedState || !FMUState)
        return (fmi3Status)fmu_error(comp, "fmi3DeserializeFMUState: NULL argument");
    if (size != sizeof(InstanceState))
        return (fmi3Status)fmu_error(comp, "fmi3DeserializeFMUState: %zu bytes, expected %zu",
                                     size, sizeof(InstanceState));
    InstanceState tmp;
    memcpy(&tmp, serializedState, sizeof tmp);
    if (!core_state_is_ours(comp, "fmi3DeserializeFMUState", &tmp) ||
        !core_state_valid(comp, "fmi3DeserializeFMUState", &tmp))
        return fmi3Error;
    InstanceState *st = (InstanceState *)*FMUState;
    if (st && !core_state_is_ours(comp, "fmi3DeserializeFMUState", st)) return fmi3Error;
    if (!st) {
        st = calloc(1, sizeof(InstanceState));
        if (!st) return (fmi3Status)fmu_error(comp, "fmi3DeserializeFMUState: out of memory");
    }
    memcpy(st, &tmp, sizeof tmp);
    *FMUState = st;
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance,
                                        const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    CHECK("fmi3GetDirectionalDerivative", AFTER_INIT);
    CHECK_ARRAY("fmi3GetDirectionalDerivative", unknowns, nUnknowns);
    CHECK_ARRAY("fmi3GetDirectionalDerivative", knowns, nKnowns);
    CHECK_ARRAY("fmi3GetDirectionalDerivative", seed, nKnowns);
    CHECK_ARRAY("fmi3GetDirectionalDerivative", sensitivity, nUnknowns);
    if (nSeed != nKnowns || nSensitivity != nUnknowns)
        return (fmi3Status)fmu_error(comp, "fmi3GetDirectionalDerivative: nSeed/nSensitivity "
                                           "must equal nKnowns/nUnknowns (scalars only)");
    unsigned *u = malloc((nUnknowns + nKnowns + 1) * sizeof *u);
    if (!u) return (fmi3Status)fmu_error(comp, "fmi3GetDirectionalDerivative: out of memory");
    unsigned *k = u + nUnknowns;
    fmi3Status st = fmi3OK;
    for (size_t i = 0; i < nUnknowns && st == fmi3OK; i++)
        if (!internal_vr(comp, "fmi3GetDirectionalDerivative", unknowns[i], &u[i])) st = fmi3Error;
    for (size_t j = 0; j < nKnowns && st == fmi3OK; j++)
        if (!internal_vr(comp, "fmi3GetDirectionalDerivative", knowns[j], &k[j])) st = fmi3Error;
    if (st == fmi3OK)
        st = (fmi3Status)core_directional_derivative(comp, "fmi3GetDirectionalDerivative",
                                                     VR3_OFFSET, u, nUnknowns, k, nKnowns,
                                                     seed, sensitivity);
    free(u);
    return st;
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    UNSUPPORTED("fmi3GetAdjointDerivative", "providesAdjointDerivatives = false");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterConfigurationMode", "no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3ExitConfigurationMode", "no structural parameters");
}

/* ---------- clocks (none) ---------- */

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)intervals; (void)qualifiers;
    UNSUPPORTED("fmi3GetIntervalDecimal", "the model has no clocks");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    UNSUPPORTED("fmi3GetIntervalFraction", "the model has no clocks");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                               size_t nvr, fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts;
    UNSUPPORTED("fmi3GetShiftDecimal", "the model has no clocks");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    UNSUPPORTED("fmi3GetShiftFraction", "the model has no clocks");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, const fmi3Float64 intervals[]) {
    (void)vr; (void)nvr; (void)intervals;
    UNSUPPORTED("fmi3SetIntervalDecimal", "the model has no clocks");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    UNSUPPORTED("fmi3SetIntervalFraction", "the model has no clocks");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                               size_t nvr, const fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts;
    UNSUPPORTED("fmi3SetShiftDecimal", "the model has no clocks");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    UNSUPPORTED("fmi3SetShiftFraction", "the model has no clocks");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    UNSUPPORTED("fmi3EvaluateDiscreteStates", "providesEvaluateDiscreteStates = false");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    CHECK_ME("fmi3UpdateDiscreteStates", ST_EVENT);
    if (!discreteStatesNeedUpdate || !terminateSimulation ||
        !nominalsOfContinuousStatesChanged || !valuesOfContinuousStatesChanged ||
        !nextEventTimeDefined || !nextEventTime)
        return (fmi3Status)fmu_error(comp, "fmi3UpdateDiscreteStates: NULL argument");
    *discreteStatesNeedUpdate = fmi3False;
    *terminateSimulation = fmi3False;
    *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = fmi3False;
    *nextEventTimeDefined = fmi3False;
    *nextEventTime = 0.0;
#ifdef MODEL_TIME_EVENTS
    *nextEventTime = model_time_event(comp);
    *nextEventTimeDefined = fmi3True;
#endif
    return fmi3OK;
}

/* ---------- Model Exchange ---------- */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    CHECK_ME("fmi3EnterContinuousTimeMode", ST_EVENT);
    comp->s.life = ST_CONTINUOUS;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    CHECK_ME("fmi3CompletedIntegratorStep", ST_CONTINUOUS);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enterEventMode || !terminateSimulation)
        return (fmi3Status)fmu_error(comp, "fmi3CompletedIntegratorStep: NULL argument");
    *enterEventMode = fmi3False;
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    CHECK_ME("fmi3SetTime", ST_EVENT | ST_CONTINUOUS);
    if (!isfinite(time))
        return (fmi3Status)fmu_error(comp, "fmi3SetTime: time %g is not finite", time);
    comp->s.time = time;
    comp->s.step_start = time;
    comp->s.v.time = time;
    return fmi3OK;
}

/* nx must be the number of continuous states, with a message naming the function */
static int check_nx(const ModelInstance *comp, const char *fn, size_t nx) {
    if (nx == N_STATES) return 1;
    fmu_error(comp, "%s: nContinuousStates = %zu, the model has %d states", fn, nx, N_STATES);
    return 0;
}

#define STATE_GETTABLE (ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS | ST_TERMINATED | ST_ERROR)

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t n) {
    CHECK_ME("fmi3SetContinuousStates", ST_CONTINUOUS);
    if (!check_nx(comp, "fmi3SetContinuousStates", n)) return fmi3Error;
    CHECK_ARRAY("fmi3SetContinuousStates", x, n);
    for (size_t i = 0; i < n; i++)
        if (!isfinite(x[i]))
            return (fmi3Status)fmu_error(comp, "fmi3SetContinuousStates: state %s = %g is "
                                               "not finite", VAR_INFO[STATE_VRS[i]].name, x[i]);
    core_scatter_states(comp, x);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 d[], size_t n) {
    CHECK_ME("fmi3GetContinuousStateDerivatives", STATE_GETTABLE);
    if (!check_nx(comp, "fmi3GetContinuousStateDerivatives", n)) return fmi3Error;
    CHECK_ARRAY("fmi3GetContinuousStateDerivatives", d, n);
    return (fmi3Status)core_derivatives(comp, "fmi3GetContinuousStateDerivatives", d, n);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 e[], size_t n) {
    CHECK_ME("fmi3GetEventIndicators", STATE_GETTABLE);
    (void)e;
    if (n != 0)
        return (fmi3Status)fmu_error(comp, "fmi3GetEventIndicators: nEventIndicators = %zu, "
                                           "the model has none", n);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t n) {
    CHECK_ME("fmi3GetContinuousStates", STATE_GETTABLE);
    if (!check_nx(comp, "fmi3GetContinuousStates", n)) return fmi3Error;
    CHECK_ARRAY("fmi3GetContinuousStates", x, n);
    core_gather_states(comp, x);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t n) {
    CHECK_ME("fmi3GetNominalsOfContinuousStates",
             ST_INSTANTIATED | ST_EVENT | ST_CONTINUOUS | ST_TERMINATED | ST_ERROR);
    if (!check_nx(comp, "fmi3GetNominalsOfContinuousStates", n)) return fmi3Error;
    CHECK_ARRAY("fmi3GetNominalsOfContinuousStates", x, n);
    for (size_t i = 0; i < n; i++) x[i] = STATE_NOMINALS[i];
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) {
    CHECK_ME("fmi3GetNumberOfEventIndicators", ALL_STATES);
    if (!n) return (fmi3Status)fmu_error(comp, "fmi3GetNumberOfEventIndicators: NULL argument");
    *n = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) {
    CHECK_ME("fmi3GetNumberOfContinuousStates", ALL_STATES);
    if (!n)
        return (fmi3Status)fmu_error(comp, "fmi3GetNumberOfContinuousStates: NULL argument");
    *n = N_STATES;
    return fmi3OK;
}

/* ---------- Co-Simulation ---------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterStepMode", "hasEventMode = false: Step Mode follows initialization");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    CHECK_CS("fmi3GetOutputDerivatives", ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR);
    (void)vr; (void)orders; (void)values; (void)nValues;
    if (nvr > 0)
        return (fmi3Status)fmu_error(comp, "fmi3GetOutputDerivatives: not supported "
                                           "(maxOutputDerivativeOrder = 0)");
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    CHECK_CS("fmi3DoStep", ST_STEP_COMPLETE);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return (fmi3Status)fmu_error(comp, "fmi3DoStep: NULL output argument");
    fmi2Status st = core_do_step(comp, "fmi3DoStep", currentCommunicationPoint,
                                 communicationStepSize);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = comp->s.time;
    return (fmi3Status)st;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    UNSUPPORTED("fmi3ActivateModelPartition", "no Scheduled Execution");
}
