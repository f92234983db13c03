/* FMI 2.0 Model Exchange + Co-Simulation functions, written once for every model.
 * Each function checks the instance's life state against a mask of allowed states and
 * answers fmi2Error with a log line otherwise (never crashes the host). */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmu_common.h"

/* ---------- logging ---------- */

/* Deliver one formatted message to the FMI 2.0 logger (filtering is in fmu_core.c). */
void fmu_emit(const ModelInstance *comp, fmi2Status status, const char *category,
              const char *msg) {
    if (!comp->cb || !comp->cb->logger) return;
    /* The message goes out as the (argument-free) format string, '%' escaped as "%%" and
     * '#' (value-reference syntax) as "##", so a logger that cannot handle varargs (e.g. a
     * Python ctypes callback) still receives the whole text. */
    char out[2100];
    size_t o = 0;
    for (size_t i = 0; msg[i] && o + 2 < sizeof out; i++) {
        if (msg[i] == '#' || msg[i] == '%') out[o++] = msg[i];
        out[o++] = msg[i];
    }
    out[o] = '\0';
    comp->cb->logger(comp->cb->componentEnvironment, comp->instance_name, status, category,
                     out);
}

#define CHECK(fn, mask, kinds)                                              \
    ModelInstance *comp = (ModelInstance *)c;                               \
    if (!core_allowed(comp, fn, mask, kinds)) return fmi2Error

#define CHECK_ARRAY(fn, ptr, n)                                             \
    if ((n) > 0 && !(ptr)) return fmu_error(comp, "%s: NULL array", fn)

#define field core_field
#define input_index(vr) core_input_index(vr)

/* ---------- life cycle ---------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                              fmi2String fmuGUID, fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    ModelInstance tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.cb = functions;
    tmp.instance_name = (char *)(instanceName ? instanceName : "?");
    tmp.logging_on = 1;
    tmp.s.magic = STATE_MAGIC;
    if (!core_instantiate_check(&tmp, "fmi2Instantiate", instanceName, "GUID", fmuGUID))
        return NULL;
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        fmu_error(&tmp, "fmi2Instantiate: unknown fmuType %d", (int)fmuType);
        return NULL;
    }
    ModelInstance *comp = functions->allocateMemory(1, sizeof(ModelInstance));
    if (!comp) return NULL;
    size_t len = strlen(instanceName) + 1;
    comp->instance_name = functions->allocateMemory(len, 1);
    if (!comp->instance_name) {
        functions->freeMemory(comp);
        return NULL;
    }
    memcpy(comp->instance_name, instanceName, len);
    comp->cb = functions;
    comp->logging_on = loggingOn ? 1 : 0;
    comp->s.is_cosim = fmuType == fmi2CoSimulation;
    core_reset(comp);
    fmu_log(comp, fmi2OK, "logAll", "instantiated %s for %s", MODEL_NAME,
            comp->s.is_cosim ? "Co-Simulation" : "Model Exchange");
    return comp;
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!comp || comp->s.magic != STATE_MAGIC) return;
    fmi2CallbackFreeMemory release = comp->cb->freeMemory;
    comp->s.magic = 0;
    release(comp->instance_name);
    release(comp);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    CHECK("fmi2SetDebugLogging", ALL_STATES, BOTH);
    CHECK_ARRAY("fmi2SetDebugLogging", categories, nCategories);
    const int bad = core_unknown_category(categories, nCategories);
    if (bad >= 0)
        return fmu_error(comp, "fmi2SetDebugLogging: unknown log category %s",
                         categories[bad] ? categories[bad] : "(null)");
    comp->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    CHECK("fmi2SetupExperiment", ST_INSTANTIATED, BOTH);
    (void)toleranceDefined;
    (void)tolerance;
    if (!isfinite(startTime))
        return fmu_error(comp, "fmi2SetupExperiment: startTime is not finite");
    if (stopTimeDefined && !(stopTime >= startTime))
        return fmu_error(comp, "fmi2SetupExperiment: stopTime %g < startTime %g", stopTime,
                         startTime);
    comp->s.time = startTime;
    comp->s.v.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK("fmi2EnterInitializationMode", ST_INSTANTIATED, BOTH);
    comp->s.life = ST_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK("fmi2ExitInitializationMode", ST_INITIALIZATION, BOTH);
    if (!(comp->s.v.solver_rtol > 0.0) || !(comp->s.v.solver_atol > 0.0))
        return fmu_error(comp, "fmi2ExitInitializationMode: solver_rtol and solver_atol "
                               "must be > 0 (got %g, %g)",
                         comp->s.v.solver_rtol, comp->s.v.solver_atol);
    fmi2Status st = model_validate(comp);
    if (st > fmi2Warning) return st;
    fmi2Status st2 = model_check_inputs(comp, 0);
    if (st2 > fmi2Warning) return st2;
    model_update(comp);
    fmi2Status st3 = core_start_sensitivities(comp, "fmi2ExitInitializationMode");
    if (st3 > fmi2Warning) return st3;
    comp->s.step_start = comp->s.time;
    comp->s.life = comp->s.is_cosim ? ST_STEP_COMPLETE : ST_EVENT;
    return st > st2 ? st : st2;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    /* FMI 2.0 sec 3.2.3 / 4.2.4: not from the error state (only reset or free) */
    CHECK("fmi2Terminate", ST_EVENT | ST_CONTINUOUS | ST_STEP_COMPLETE, BOTH);
    comp->s.life = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK("fmi2Reset", ALL_STATES, BOTH);
    core_reset(comp);
    return fmi2OK;
}

/* ---------- get / set ---------- */

static int values_dirty(const ModelInstance *comp) {
    return comp->s.life & (ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS | ST_STEP_COMPLETE);
}

/* Reals are brought up to date first (outputs, derivatives); Integers and Booleans are
 * parameters or discrete and are never computed. */
static fmi2Status get_values(ModelInstance *comp, const char *fn, VarType type,
                             const fmi2ValueReference vr[], size_t nvr, void *values) {
    CHECK_ARRAY(fn, vr, nvr);
    CHECK_ARRAY(fn, values, nvr);
    if (type == VT_REAL && values_dirty(comp)) model_update(comp);
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *vi = core_lookup(comp, fn, vr[i], type);
        if (!vi) return fmi2Error;
        const void *p = field(comp, vi);
        if (core_must_be_finite(vr[i]) && !isfinite(*(const fmi2Real *)p))
            return fmu_error(comp, "%s: %s = %g is not finite", fn, vi->name,
                             *(const fmi2Real *)p);
        if (type == VT_REAL) ((fmi2Real *)values)[i] = *(const fmi2Real *)p;
        else if (type == VT_INTEGER) ((fmi2Integer *)values)[i] = *(const fmi2Integer *)p;
        else ((fmi2Boolean *)values)[i] = *(const fmi2Boolean *)p;
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK("fmi2GetReal", AFTER_INIT, BOTH);
    return get_values(comp, "fmi2GetReal", VT_REAL, vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    CHECK("fmi2GetInteger", AFTER_INIT, BOTH);
    return get_values(comp, "fmi2GetInteger", VT_INTEGER, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    CHECK("fmi2GetBoolean", AFTER_INIT, BOTH);
    return get_values(comp, "fmi2GetBoolean", VT_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    CHECK("fmi2GetString", AFTER_INIT, BOTH);
    (void)value;
    if (nvr > 0) return fmu_error(comp, "fmi2GetString: the model has no String variables");
    (void)vr;
    return fmi2OK;
}

/* All values are checked before any is written: a rejected call changes nothing. */
static double value_at(VarType type, const void *values, size_t i) {
    return type == VT_REAL      ? ((const fmi2Real *)values)[i]
           : type == VT_INTEGER ? ((const fmi2Integer *)values)[i]
                                : ((const fmi2Boolean *)values)[i];
}

static fmi2Status set_values(ModelInstance *comp, const char *fn, VarType type,
                             const fmi2ValueReference vr[], size_t nvr, const void *values) {
    CHECK_ARRAY(fn, vr, nvr);
    CHECK_ARRAY(fn, values, nvr);
    for (size_t i = 0; i < nvr; i++)
        if (!core_check_set(comp, fn, vr[i], type, value_at(type, values, i))) return fmi2Error;
    int input_changed = 0;
    for (size_t i = 0; i < nvr; i++)
        input_changed |= core_store(comp, vr[i], value_at(type, values, i));
    if (input_changed && (comp->s.life & (ST_EVENT | ST_CONTINUOUS | ST_STEP_COMPLETE)))
        return model_check_inputs(comp, 0);
    return fmi2OK;
}

/* where values may be set (Reals, being inputs, also in Continuous-Time Mode) */
#define SETTABLE (ST_INSTANTIATED | ST_INITIALIZATION | ST_EVENT | ST_STEP_COMPLETE)

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK("fmi2SetReal", SETTABLE | ST_CONTINUOUS, BOTH);
    return set_values(comp, "fmi2SetReal", VT_REAL, vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    CHECK("fmi2SetInteger", SETTABLE, BOTH);
    return set_values(comp, "fmi2SetInteger", VT_INTEGER, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    CHECK("fmi2SetBoolean", SETTABLE, BOTH);
    return set_values(comp, "fmi2SetBoolean", VT_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    CHECK("fmi2SetString", SETTABLE, BOTH);
    (void)vr;
    (void)value;
    if (nvr > 0) return fmu_error(comp, "fmi2SetString: the model has no String variables");
    return fmi2OK;
}

/* ---------- FMU state ---------- */

#define STATE_MASK (ST_INSTANTIATED | ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS | \
                    ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK("fmi2GetFMUstate", STATE_MASK, BOTH);
    if (!FMUstate) return fmu_error(comp, "fmi2GetFMUstate: FMUstate is NULL");
    InstanceState *st = (InstanceState *)*FMUstate;
    if (!st) {
        st = comp->cb->allocateMemory(1, sizeof(InstanceState));
        if (!st) return fmu_error(comp, "fmi2GetFMUstate: out of memory");
    } else if (!core_state_is_ours(comp, "fmi2GetFMUstate", st)) {
        return fmi2Error;
    }
    memcpy(st, &comp->s, sizeof *st);
    *FMUstate = st;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK("fmi2SetFMUstate", STATE_MASK, BOTH);
    if (!FMUstate) return fmu_error(comp, "fmi2SetFMUstate: FMUstate is NULL");
    const InstanceState *st = (const InstanceState *)FMUstate;
    if (!core_state_is_ours(comp, "fmi2SetFMUstate", st) ||
        !core_state_valid(comp, "fmi2SetFMUstate", st))
        return fmi2Error;
    memcpy(&comp->s, st, sizeof comp->s);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK("fmi2FreeFMUstate", STATE_MASK, BOTH);
    if (!FMUstate) return fmu_error(comp, "fmi2FreeFMUstate: FMUstate is NULL");
    if (*FMUstate) {
        if (!core_state_is_ours(comp, "fmi2FreeFMUstate", *FMUstate)) return fmi2Error;
        ((InstanceState *)*FMUstate)->magic = 0;
        comp->cb->freeMemory(*FMUstate);
    }
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    CHECK("fmi2SerializedFMUstateSize", STATE_MASK, BOTH);
    if (!FMUstate || !size) return fmu_error(comp, "fmi2SerializedFMUstateSize: NULL argument");
    if (!core_state_is_ours(comp, "fmi2SerializedFMUstateSize", FMUstate)) return fmi2Error;
    *size = sizeof(InstanceState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte bytes[],
                                 size_t size) {
    CHECK("fmi2SerializeFMUstate", STATE_MASK, BOTH);
    if (!FMUstate || !bytes) return fmu_error(comp, "fmi2SerializeFMUstate: NULL argument");
    if (!core_state_is_ours(comp, "fmi2SerializeFMUstate", FMUstate)) return fmi2Error;
    if (size < sizeof(InstanceState))
        return fmu_error(comp, "fmi2SerializeFMUstate: buffer of %zu bytes, need %zu", size,
                         sizeof(InstanceState));
    memcpy(bytes, FMUstate, sizeof(InstanceState));
    return fmi2OK;
}

/* The bytes are validated field by field (core_state_valid) before a state is made of them;
 * a rejected call leaves *FMUstate unchanged. */
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    CHECK("fmi2DeSerializeFMUstate", STATE_MASK, BOTH);
    if (!serializedState || !FMUstate)
        return fmu_error(comp, "fmi2DeSerializeFMUstate: NULL argument");
    if (size != sizeof(InstanceState))
        return fmu_error(comp, "fmi2DeSerializeFMUstate: %zu bytes, expected %zu", size,
                         sizeof(InstanceState));
    InstanceState tmp;
    memcpy(&tmp, serializedState, sizeof tmp);
    if (!core_state_is_ours(comp, "fmi2DeSerializeFMUstate", &tmp) ||
        !core_state_valid(comp, "fmi2DeSerializeFMUstate", &tmp))
        return fmi2Error;
    InstanceState *st = (InstanceState *)*FMUstate;
    if (st && !core_state_is_ours(comp, "fmi2DeSerializeFMUstate", st)) return fmi2Error;
    if (!st) {
        st = comp->cb->allocateMemory(1, sizeof(InstanceState));
        if (!st) return fmu_error(comp, "fmi2DeSerializeFMUstate: out of memory");
    }
    memcpy(st, &tmp, sizeof tmp);
    *FMUstate = st;
    return fmi2OK;
}

/* ---------- directional derivatives ---------- */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    CHECK("fmi2GetDirectionalDerivative", AFTER_INIT, BOTH);
    CHECK_ARRAY("fmi2GetDirectionalDerivative", vUnknown_ref, nUnknown);
    CHECK_ARRAY("fmi2GetDirectionalDerivative", vKnown_ref, nKnown);
    CHECK_ARRAY("fmi2GetDirectionalDerivative", dvKnown, nKnown);
    CHECK_ARRAY("fmi2GetDirectionalDerivative", dvUnknown, nUnknown);
    return core_directional_derivative(comp, "fmi2GetDirectionalDerivative", 0, vUnknown_ref,
                                       nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown);
}

/* ---------- Model Exchange ---------- */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    CHECK("fmi2EnterEventMode", ST_EVENT | ST_CONTINUOUS, ME_ONLY);
    comp->s.life = ST_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    CHECK("fmi2NewDiscreteStates", ST_EVENT, ME_ONLY);
    if (!info) return fmu_error(comp, "fmi2NewDiscreteStates: fmi2EventInfo is NULL");
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
#ifdef MODEL_TIME_EVENTS
    info->nextEventTime = model_time_event(comp);
    info->nextEventTimeDefined = fmi2True;
#endif
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    CHECK("fmi2EnterContinuousTimeMode", ST_EVENT, ME_ONLY);
    comp->s.life = ST_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    CHECK("fmi2CompletedIntegratorStep", ST_CONTINUOUS, ME_ONLY);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enterEventMode || !terminateSimulation)
        return fmu_error(comp, "fmi2CompletedIntegratorStep: NULL argument");
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    CHECK("fmi2SetTime", ST_EVENT | ST_CONTINUOUS, ME_ONLY);
    if (!isfinite(time)) return fmu_error(comp, "fmi2SetTime: time %g is not finite", time);
    comp->s.time = time;
    comp->s.step_start = time;
    comp->s.v.time = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    CHECK("fmi2SetContinuousStates", ST_CONTINUOUS, ME_ONLY);
    if (nx != N_STATES)
        return fmu_error(comp, "fmi2SetContinuousStates: nx = %zu, the model has %d states", nx,
                         N_STATES);
    CHECK_ARRAY("fmi2SetContinuousStates", x, nx);
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(x[i]))
            return fmu_error(comp, "fmi2SetContinuousStates: state %s = %g is not finite",
                             VAR_INFO[STATE_VRS[i]].name, x[i]);
    core_scatter_states(comp, x);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    CHECK("fmi2GetDerivatives", ST_EVENT | ST_CONTINUOUS | ST_TERMINATED | ST_ERROR, ME_ONLY);
    if (nx != N_STATES)
        return fmu_error(comp, "fmi2GetDerivatives: nx = %zu, the model has %d states", nx,
                         N_STATES);
    CHECK_ARRAY("fmi2GetDerivatives", derivatives, nx);
    return core_derivatives(comp, "fmi2GetDerivatives", derivatives, nx);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    CHECK("fmi2GetEventIndicators", ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS |
                                        ST_TERMINATED | ST_ERROR, ME_ONLY);
    (void)eventIndicators;
    if (ni != 0)
        return fmu_error(comp, "fmi2GetEventIndicators: ni = %zu, the model has none", ni);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    CHECK("fmi2GetContinuousStates", ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS |
                                         ST_TERMINATED | ST_ERROR, ME_ONLY);
    if (nx != N_STATES)
        return fmu_error(comp, "fmi2GetContinuousStates: nx = %zu, the model has %d states", nx,
                         N_STATES);
    CHECK_ARRAY("fmi2GetContinuousStates", x, nx);
    core_gather_states(comp, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    CHECK("fmi2GetNominalsOfContinuousStates", ST_INSTANTIATED | ST_EVENT | ST_CONTINUOUS |
                                                   ST_TERMINATED | ST_ERROR, ME_ONLY);
    if (nx != N_STATES)
        return fmu_error(comp, "fmi2GetNominalsOfContinuousStates: nx = %zu, the model has %d "
                               "states", nx, N_STATES);
    CHECK_ARRAY("fmi2GetNominalsOfContinuousStates", x_nominal, nx);
    for (size_t i = 0; i < nx; i++) x_nominal[i] = STATE_NOMINALS[i];
    return fmi2OK;
}

/* ---------- Co-Simulation ---------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    CHECK("fmi2SetRealInputDerivatives", ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE,
          CS_ONLY);
    CHECK_ARRAY("fmi2SetRealInputDerivatives", vr, nvr);
    CHECK_ARRAY("fmi2SetRealInputDerivatives", order, nvr);
    CHECK_ARRAY("fmi2SetRealInputDerivatives", value, nvr);
    for (size_t i = 0; i < nvr; i++) {
        int k = input_index(vr[i]);
        if (k < 0)
            return fmu_error(comp, "fmi2SetRealInputDerivatives: value reference %u is not a "
                                   "Real input", (unsigned)vr[i]);
        if (order[i] < 1 || order[i] > 2)
            return fmu_error(comp, "fmi2SetRealInputDerivatives: order %d for %s (supported: 1, 2)",
                             (int)order[i], VAR_INFO[vr[i]].name);
        if (!isfinite(value[i]))
            return fmu_error(comp, "fmi2SetRealInputDerivatives: derivative of %s is not finite",
                             VAR_INFO[vr[i]].name);
    }
    for (size_t i = 0; i < nvr; i++) comp->s.input_der[input_index(vr[i])][order[i] - 1] = value[i];
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[]) {
    CHECK("fmi2GetRealOutputDerivatives", ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR, CS_ONLY);
    (void)vr; (void)order; (void)value;
    if (nvr > 0)
        return fmu_error(comp, "fmi2GetRealOutputDerivatives: not supported "
                               "(maxOutputDerivativeOrder = 0)");
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    CHECK("fmi2DoStep", ST_STEP_COMPLETE, CS_ONLY);
    (void)noSetFMUStatePriorToCurrentPoint;
    return core_do_step(comp, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    CHECK("fmi2CancelStep", 0, CS_ONLY);
    return fmi2Error;
}

/* FMI 2.0 sec 4.2.3: a status the slave cannot provide is answered with fmi2Discard.
 * Allowed in stepComplete, stepFailed and terminated (stepInProgress never happens). */
#define STATUS_MASK (ST_STEP_COMPLETE | ST_TERMINATED)

static fmi2Status not_available(const ModelInstance *comp, const char *fn, int kind) {
    fmu_log(comp, fmi2Discard, "logStatusDiscard", "%s: status kind %d not available (no "
            "asynchronous steps)", fn, kind);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    CHECK("fmi2GetStatus", STATUS_MASK, CS_ONLY);
    (void)value;
    return not_available(comp, "fmi2GetStatus", (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CHECK("fmi2GetRealStatus", STATUS_MASK, CS_ONLY);
    if (!value) return fmu_error(comp, "fmi2GetRealStatus: value is NULL");
    if (s == fmi2LastSuccessfulTime) { *value = comp->s.time; return fmi2OK; }
    return not_available(comp, "fmi2GetRealStatus", (int)s);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    CHECK("fmi2GetIntegerStatus", STATUS_MASK, CS_ONLY);
    (void)value;
    return not_available(comp, "fmi2GetIntegerStatus", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK("fmi2GetBooleanStatus", STATUS_MASK, CS_ONLY);
    if (!value) return fmu_error(comp, "fmi2GetBooleanStatus: value is NULL");
    if (s == fmi2Terminated) { *value = fmi2False; return fmi2OK; }
    return not_available(comp, "fmi2GetBooleanStatus", (int)s);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    CHECK("fmi2GetStringStatus", STATUS_MASK, CS_ONLY);
    (void)value;
    return not_available(comp, "fmi2GetStringStatus", (int)s);
}
