/* Stand-alone FMI 2.0 importer for valgrind and ASan/UBSan runs of the compliance suite.
 *
 *   fmu_harness <binary.so> <guid> <cycles> [steps]
 *
 * Loads the FMU's shared library with dlopen and runs <cycles> times: instantiate (CS and
 * ME alternately), set parameters/inputs, initialize, step (doStep or a few explicit Euler
 * steps through the ME interface), read every variable, get/serialize/deserialize/set/free
 * the FMU state, call a few functions in forbidden states and with bad arguments, terminate,
 * free. Also instantiates with a wrong GUID. Exit code 0 when every call behaved as the
 * FMI 2.0 standard requires; memory errors are left to the sanitizer / valgrind. */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define LOAD(name)                                                              \
    name##TYPE *name;                                                          \
    *(void **)(&name) = dlsym(lib, #name); /* POSIX idiom, no pedantic cast */ \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

static int n_errors_logged = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)instance; (void)category; (void)message;
    if (status == fmi2Error) n_errors_logged++;
}

#define EXPECT(cond, what)                                                      \
    do {                                                                        \
        if (!(cond)) { fprintf(stderr, "cycle %d: %s\n", cycle, what); return 1; } \
    } while (0)

int main(int argc, char **argv) {
    if (argc < 4) {
        fprintf(stderr, "usage: %s <binary.so> <guid> <cycles> [steps]\n", argv[0]);
        return 2;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    const char *guid = argv[2];
    const int cycles = atoi(argv[3]);
    const int steps = argc > 4 ? atoi(argv[4]) : 10;

    LOAD(fmi2Instantiate) LOAD(fmi2FreeInstance) LOAD(fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationMode) LOAD(fmi2ExitInitializationMode) LOAD(fmi2Terminate)
    LOAD(fmi2Reset) LOAD(fmi2GetReal) LOAD(fmi2SetReal) LOAD(fmi2DoStep)
    LOAD(fmi2GetFMUstate) LOAD(fmi2SetFMUstate) LOAD(fmi2FreeFMUstate)
    LOAD(fmi2SerializedFMUstateSize) LOAD(fmi2SerializeFMUstate) LOAD(fmi2DeSerializeFMUstate)
    LOAD(fmi2GetDirectionalDerivative) LOAD(fmi2EnterContinuousTimeMode) LOAD(fmi2SetTime)
    LOAD(fmi2GetContinuousStates) LOAD(fmi2SetContinuousStates) LOAD(fmi2GetDerivatives)
    LOAD(fmi2CompletedIntegratorStep) LOAD(fmi2SetDebugLogging)

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    int cycle = -1;
    EXPECT(fmi2Instantiate("bad", fmi2CoSimulation, "{wrong}", "", &cb, fmi2False,
                           fmi2False) == NULL, "wrong GUID accepted");
    for (cycle = 0; cycle < cycles; cycle++) {
        const int me = cycle % 4 == 3;
        fmi2Component c = fmi2Instantiate("harness", me ? fmi2ModelExchange : fmi2CoSimulation,
                                          guid, "file:///nonexistent", &cb, fmi2False,
                                          cycle % 2 ? fmi2True : fmi2False);
        EXPECT(c != NULL, "instantiate failed");
        /* forbidden before initialization: must be rejected, not crash */
        fmi2Real probe[4];
        fmi2ValueReference vr0[1] = {0};
        EXPECT(fmi2GetReal(c, vr0, 1, probe) == fmi2Error, "getReal before init accepted");
        EXPECT(fmi2DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Error, "doStep before init accepted");
        EXPECT(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK, "setup");
        /* value reference 1 is the first input in every table (time is 0) */
        fmi2ValueReference vin[1] = {1};
        fmi2Real nan_value[1] = {NAN};
        EXPECT(fmi2SetReal(c, vin, 1, nan_value) == fmi2Error, "NaN input accepted");
        fmi2ValueReference bad_vr[1] = {100000};
        EXPECT(fmi2SetReal(c, bad_vr, 1, probe) == fmi2Error, "bad value reference accepted");
        /* value reference 2: a state or an input in every table; nonzero so that the
         * solver has work to do */
        fmi2ValueReference v2[1] = {2};
        fmi2Real val2[1] = {0.05};
        EXPECT(fmi2SetReal(c, v2, 1, val2) == fmi2OK, "setReal vr 2");
        EXPECT(fmi2EnterInitializationMode(c) == fmi2OK, "enter init");
        EXPECT(fmi2ExitInitializationMode(c) <= fmi2Warning, "exit init");
        fmi2Real t = 0.0;
        if (!me) {
            for (int i = 0; i < steps; i++) {
                EXPECT(fmi2DoStep(c, t, 1e-3, fmi2True) <= fmi2Warning, "doStep");
                t += 1e-3;
            }
        } else {
            EXPECT(fmi2EnterContinuousTimeMode(c) == fmi2OK, "enter continuous");
            fmi2Real x[8] = {0}, dx[8] = {0};
            size_t nx = 0;
            while (nx < 8 && fmi2GetContinuousStates(c, x, nx + 1) == fmi2Error) nx++;
            nx = nx < 8 ? nx + 1 : 0;
            if (nx > 0) {
                fmi2Boolean ev = fmi2False, term = fmi2False;
                for (int i = 0; i < steps; i++) {
                    EXPECT(fmi2GetDerivatives(c, dx, nx) == fmi2OK, "getDerivatives");
                    for (size_t k = 0; k < nx; k++) x[k] += 1e-4 * dx[k];
                    t += 1e-4;
                    EXPECT(fmi2SetTime(c, t) == fmi2OK, "setTime");
                    EXPECT(fmi2SetContinuousStates(c, x, nx) == fmi2OK, "setStates");
                    EXPECT(fmi2CompletedIntegratorStep(c, fmi2True, &ev, &term) == fmi2OK,
                           "completedIntegratorStep");
                }
            }
        }
        fmi2ValueReference all[64];
        fmi2Real values[64];
        size_t n = 0;
        for (fmi2ValueReference vr = 0; vr < 64; vr++) {
            if (fmi2GetReal(c, &vr, 1, &values[0]) == fmi2OK) all[n++] = vr;
        }
        EXPECT(n > 3, "too few readable variables");
        EXPECT(fmi2GetReal(c, all, n, values) == fmi2OK, "getReal all");
        fmi2Real seed = 1.0, dd = 0.0;
        EXPECT(fmi2GetDirectionalDerivative(c, &all[n - 1], 1, vin, 1, &seed, &dd) <= fmi2Error,
               "directional derivative crashed the status");
        /* FMU state round trip through bytes */
        fmi2FMUstate s = NULL, s2 = NULL;
        size_t size = 0;
        EXPECT(fmi2GetFMUstate(c, &s) == fmi2OK, "getFMUstate");
        EXPECT(fmi2SerializedFMUstateSize(c, s, &size) == fmi2OK, "state size");
        fmi2Byte *bytes = malloc(size);
        EXPECT(bytes != NULL, "malloc");
        EXPECT(fmi2SerializeFMUstate(c, s, bytes, size) == fmi2OK, "serialize");
        EXPECT(fmi2SerializeFMUstate(c, s, bytes, size - 1) == fmi2Error, "short buffer accepted");
        EXPECT(fmi2DeSerializeFMUstate(c, bytes, size - 1, &s2) == fmi2Error, "short bytes");
        bytes[0] ^= 0x5A;
        EXPECT(fmi2DeSerializeFMUstate(c, bytes, size, &s2) == fmi2Error, "corrupt bytes");
        bytes[0] ^= 0x5A;
        EXPECT(fmi2DeSerializeFMUstate(c, bytes, size, &s2) == fmi2OK, "deserialize");
        EXPECT(fmi2SetFMUstate(c, s2) == fmi2OK, "setFMUstate");
        EXPECT(fmi2GetFMUstate(c, &s) == fmi2OK, "getFMUstate into existing");
        free(bytes);
        EXPECT(fmi2FreeFMUstate(c, &s) == fmi2OK && s == NULL, "free state");
        EXPECT(fmi2FreeFMUstate(c, &s2) == fmi2OK && s2 == NULL, "free state 2");
        const char *cats[1] = {"noSuchCategory"};
        EXPECT(fmi2SetDebugLogging(c, fmi2True, 1, cats) == fmi2Error, "unknown category");
        if (cycle % 3 == 0) {
            EXPECT(fmi2Reset(c) == fmi2OK, "reset");
        } else {
            EXPECT(fmi2Terminate(c) == fmi2OK, "terminate");
            EXPECT(fmi2Terminate(c) == fmi2Error, "second terminate accepted");
        }
        fmi2FreeInstance(c);
    }
    dlclose(lib);
    printf("%d cycles OK, %d error messages logged\n", cycles, n_errors_logged);
    return n_errors_logged > 0 ? 0 : 1;
}
