/* Seeded fuzzer for the FMU-state entry points and random call sequences, for ASan/UBSan
 * runs of the compliance suite (tests/compliance/test_compliance_fuzz.py).
 *
 *   state_fuzz states  <fmi 2|3> <binary> <guid> <finite vrs> <mutations> <seed>
 *   state_fuzz calls   <fmi 2|3> <binary> <guid> <finite vrs> <calls> <seed>
 *   state_fuzz foreign <fmi 2|3> <binary> <guid> <finite vrs> <binary B> <guid B>
 *
 * states:  takes real serialized states (before initialization, after it, after some steps,
 *          of a Co-Simulation and, for FMI 2.0, a Model Exchange instance), applies seeded
 *          mutations (bit flips, interesting bytes, doubles and integers, truncation and
 *          extension) and deserializes, sets and uses each (step, read, get, serialize,
 *          reset). Every status must be OK/Warning/Discard/Error, every Real of <finite vrs>
 *          (comma-separated value references) read with fmi2OK must be finite, and reset
 *          must succeed.
 * calls:   a seeded random sequence of calls (life-cycle, get/set with in- and out-of-range
 *          values, steps with good and bad times, states) with the same checks.
 * foreign: states of model B handed to model A's state functions must be rejected.
 * Prints a summary line; exit code 0 if every check held (memory errors: the sanitizers). */
#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

/* ---- a small FMI 2.0 / 3.0 facade, enough for the fuzzer ---- */

typedef struct {
    int fmi3, me;
    void *lib, *inst;
    const char *guid;
    fmi2CallbackFunctions cb;
    fmi2InstantiateTYPE *i2;
    fmi2FreeInstanceTYPE *free2;
    fmi2SetupExperimentTYPE *setup2;
    fmi2EnterInitializationModeTYPE *enter2;
    fmi2ExitInitializationModeTYPE *exit2;
    fmi2ResetTYPE *reset2;
    fmi2TerminateTYPE *term2;
    fmi2GetRealTYPE *getr2;
    fmi2SetRealTYPE *setr2;
    fmi2DoStepTYPE *step2;
    fmi2GetFMUstateTYPE *gets2;
    fmi2SetFMUstateTYPE *sets2;
    fmi2FreeFMUstateTYPE *frees2;
    fmi2SerializedFMUstateSizeTYPE *size2;
    fmi2SerializeFMUstateTYPE *ser2;
    fmi2DeSerializeFMUstateTYPE *deser2;
    fmi2EnterEventModeTYPE *event2;
    fmi2EnterContinuousTimeModeTYPE *cont2;
    fmi2SetTimeTYPE *time2;
    fmi2GetContinuousStatesTYPE *getx2;
    fmi2SetContinuousStatesTYPE *setx2;
    fmi2GetDerivativesTYPE *der2;
    fmi2CompletedIntegratorStepTYPE *done2;
    fmi3InstantiateCoSimulationTYPE *i3;
    fmi3FreeInstanceTYPE *free3;
    fmi3EnterInitializationModeTYPE *enter3;
    fmi3ExitInitializationModeTYPE *exit3;
    fmi3ResetTYPE *reset3;
    fmi3TerminateTYPE *term3;
    fmi3GetFloat64TYPE *getr3;
    fmi3SetFloat64TYPE *setr3;
    fmi3DoStepTYPE *step3;
    fmi3GetFMUStateTYPE *gets3;
    fmi3SetFMUStateTYPE *sets3;
    fmi3FreeFMUStateTYPE *frees3;
    fmi3SerializedFMUStateSizeTYPE *size3;
    fmi3SerializeFMUStateTYPE *ser3;
    fmi3DeserializeFMUStateTYPE *deser3;
} Fmu;

static void logger2(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                    fmi2String category, fmi2String message, ...) {
    (void)env; (void)instance; (void)status; (void)category; (void)message;
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                    fmi3String message) {
    (void)env; (void)status; (void)category; (void)message;
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) { fprintf(stderr, "missing %s\n", name); exit(2); }
    return p;
}

#define S(field, name) *(void **)(&f->field) = sym(f->lib, name)

static void load(Fmu *f, int fmi3, const char *path, const char *guid) {
    memset(f, 0, sizeof *f);
    f->fmi3 = fmi3;
    f->guid = guid;
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); exit(2); }
    if (!fmi3) {
        S(i2, "fmi2Instantiate"); S(free2, "fmi2FreeInstance");
        S(setup2, "fmi2SetupExperiment"); S(enter2, "fmi2EnterInitializationMode");
        S(exit2, "fmi2ExitInitializationMode"); S(reset2, "fmi2Reset");
        S(term2, "fmi2Terminate"); S(getr2, "fmi2GetReal"); S(setr2, "fmi2SetReal");
        S(step2, "fmi2DoStep"); S(gets2, "fmi2GetFMUstate"); S(sets2, "fmi2SetFMUstate");
        S(frees2, "fmi2FreeFMUstate"); S(size2, "fmi2SerializedFMUstateSize");
        S(ser2, "fmi2SerializeFMUstate"); S(deser2, "fmi2DeSerializeFMUstate");
        S(event2, "fmi2EnterEventMode"); S(cont2, "fmi2EnterContinuousTimeMode");
        S(time2, "fmi2SetTime"); S(getx2, "fmi2GetContinuousStates");
        S(setx2, "fmi2SetContinuousStates"); S(der2, "fmi2GetDerivatives");
        S(done2, "fmi2CompletedIntegratorStep");
        fmi2CallbackFunctions cb = {logger2, calloc, free, NULL, NULL};
        f->cb = cb;
    } else {
        S(i3, "fmi3InstantiateCoSimulation"); S(free3, "fmi3FreeInstance");
        S(enter3, "fmi3EnterInitializationMode"); S(exit3, "fmi3ExitInitializationMode");
        S(reset3, "fmi3Reset"); S(term3, "fmi3Terminate"); S(getr3, "fmi3GetFloat64");
        S(setr3, "fmi3SetFloat64"); S(step3, "fmi3DoStep"); S(gets3, "fmi3GetFMUState");
        S(sets3, "fmi3SetFMUState"); S(frees3, "fmi3FreeFMUState");
        S(size3, "fmi3SerializedFMUStateSize"); S(ser3, "fmi3SerializeFMUState");
        S(deser3, "fmi3DeserializeFMUState");
    }
}

/* statuses as ints: 0 OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal (same in 2.0 and 3.0) */
static int instantiate(Fmu *f, int me) {
    f->me = me && !f->fmi3;
    if (!f->fmi3)
        f->inst = f->i2("fuzz", f->me ? fmi2ModelExchange : fmi2CoSimulation, f->guid,
                        "file:///nonexistent", &f->cb, fmi2False, fmi2False);
    else
        f->inst = f->i3("fuzz", f->guid, "/nonexistent/", fmi3False, fmi3False, fmi3False,
                        fmi3False, NULL, 0, NULL, logger3, NULL);
    return f->inst != NULL;
}

static void free_instance(Fmu *f) {
    if (!f->fmi3) f->free2(f->inst); else f->free3(f->inst);
    f->inst = NULL;
}

static int init(Fmu *f) {
    if (!f->fmi3) {
        if (f->setup2(f->inst, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning) return 3;
        if (f->enter2(f->inst) > fmi2Warning) return 3;
        int st = (int)f->exit2(f->inst);
        if (st <= 1 && f->me) f->cont2(f->inst);
        return st;
    }
    if (f->enter3(f->inst, fmi3False, 0.0, 0.0, fmi3False, 0.0) > fmi3Warning) return 3;
    return (int)f->exit3(f->inst);
}

static int reset(Fmu *f) { return !f->fmi3 ? (int)f->reset2(f->inst) : (int)f->reset3(f->inst); }
static int terminate(Fmu *f) { return !f->fmi3 ? (int)f->term2(f->inst) : (int)f->term3(f->inst); }

static int get_real(Fmu *f, unsigned vr, double *x) {
    if (!f->fmi3) { fmi2ValueReference r = vr; return (int)f->getr2(f->inst, &r, 1, x); }
    fmi3ValueReference r = vr;
    return (int)f->getr3(f->inst, &r, 1, x, 1);
}

static int set_real(Fmu *f, unsigned vr, double x) {
    if (!f->fmi3) { fmi2ValueReference r = vr; return (int)f->setr2(f->inst, &r, 1, &x); }
    fmi3ValueReference r = vr;
    return (int)f->setr3(f->inst, &r, 1, &x, 1);
}

static int do_step(Fmu *f, double t, double h) {
    if (!f->fmi3) return (int)f->step2(f->inst, t, h, fmi2True);
    fmi3Boolean ev, term, early;
    fmi3Float64 last;
    return (int)f->step3(f->inst, t, h, fmi3True, &ev, &term, &early, &last);
}

static int get_state(Fmu *f, void **s) {
    return !f->fmi3 ? (int)f->gets2(f->inst, s) : (int)f->gets3(f->inst, s);
}
static int set_state(Fmu *f, void *s) {
    return !f->fmi3 ? (int)f->sets2(f->inst, s) : (int)f->sets3(f->inst, s);
}
static int free_state(Fmu *f, void **s) {
    return !f->fmi3 ? (int)f->frees2(f->inst, s) : (int)f->frees3(f->inst, s);
}
static int state_size(Fmu *f, void *s, size_t *n) {
    return !f->fmi3 ? (int)f->size2(f->inst, s, n) : (int)f->size3(f->inst, s, n);
}
static int serialize(Fmu *f, void *s, unsigned char *b, size_t n) {
    return !f->fmi3 ? (int)f->ser2(f->inst, s, (fmi2Byte *)b, n)
                    : (int)f->ser3(f->inst, s, b, n);
}
static int deserialize(Fmu *f, const unsigned char *b, size_t n, void **s) {
    return !f->fmi3 ? (int)f->deser2(f->inst, (const fmi2Byte *)b, n, s)
                    : (int)f->deser3(f->inst, b, n, s);
}

/* ---- checks ---- */

typedef struct {
    unsigned finite[256];
    int n_finite;
    long calls, ok_nonfinite, bad_status, failed_reset, accepted;
} Stats;

static void status_ok(Stats *st, int status, const char *what) {
    st->calls++;
    if (status < 0 || status > 3) {
        st->bad_status++;
        fprintf(stderr, "%s: status %d\n", what, status);
    }
}

/* read every must-be-finite variable; an OK read of a non-finite value is a failure */
static void read_all(Fmu *f, Stats *st) {
    for (int i = 0; i < st->n_finite; i++) {
        double x = 0.0;
        int status = get_real(f, st->finite[i], &x);
        status_ok(st, status, "get real");
        if (status <= 1 && !isfinite(x)) {
            st->ok_nonfinite++;
            fprintf(stderr, "value reference %u = %g read with status %d\n", st->finite[i], x,
                    status);
        }
    }
}

/* ME: derivatives and states through the ME interface */
static void me_use(Fmu *f, Stats *st, double t) {
    if (!f->me) return;
    double x[16] = {0}, dx[16] = {0};
    size_t nx = 0;
    while (nx < 16 && f->getx2(f->inst, x, nx + 1) == fmi2Error) nx++;
    if (nx >= 16) return; /* not in a state that has states */
    nx++;
    f->cont2(f->inst);
    int status = (int)f->der2(f->inst, dx, nx);
    status_ok(st, status, "get derivatives");
    for (size_t k = 0; status <= 1 && k < nx; k++)
        if (!isfinite(dx[k])) {
            st->ok_nonfinite++;
            fprintf(stderr, "derivative %zu = %g with status %d\n", k, dx[k], status);
        }
    for (size_t k = 0; k < nx; k++) x[k] += 1e-4 * dx[k];
    status_ok(st, (int)f->time2(f->inst, t + 1e-4), "set time");
    status_ok(st, (int)f->setx2(f->inst, x, nx), "set states");
    fmi2Boolean ev = fmi2False, term = fmi2False;
    status_ok(st, (int)f->done2(f->inst, fmi2True, &ev, &term), "completed integrator step");
}

static uint64_t rng_next(uint64_t *s) {
    *s ^= *s << 13; *s ^= *s >> 7; *s ^= *s << 17;
    return *s;
}
static size_t rnd(uint64_t *s, size_t n) { return n ? (size_t)(rng_next(s) % n) : 0; }

static const double DOUBLES[] = {NAN, INFINITY, -INFINITY, 1e308, -1e308, -1.0, 0.0, 1.0,
                                 1e6, -1e6, 1e-308, 5e-324, 0.5, 2.0, 1e300, -0.0};
/* value reference of time: 0 in FMI 2, 1 in FMI 3 (value references are the 1-based
 * positions there); the first variable of the table follows it */
static unsigned vr_time(const Fmu *f) { return f->fmi3 ? 1u : 0u; }

static const int32_t INTS[] = {-1, 0, 1, 2, 3, 7, 8, 9, 31, 32, 33, 64, 1000000, -1000000,
                               INT32_MAX, INT32_MIN};
static const unsigned char BYTES[] = {0x00, 0xFF, 0x7F, 0x80, 0x01, 0xFE, 0x40, 0x20};

#define N_SEEDS 8

typedef struct { unsigned char *b; size_t n; int me; } Seed;

/* real serialized states of a fresh, an initialized and a stepped instance */
static int make_seeds(Fmu *f, Seed *seeds, int *n_seeds) {
    *n_seeds = 0;
    for (int me = 0; me <= (f->fmi3 ? 0 : 1); me++) {
        if (!instantiate(f, me)) return 0;
        for (int phase = 0; phase < 4 && *n_seeds < N_SEEDS; phase++) {
            if (phase == 1 && init(f) > 1) return 0;
            if (phase >= 2 && !f->me) {
                /* steps with a sine on the first input (the variable after time): the sampled
                 * logic of CVTController locks, the mechanical models move */
                double t = 0.0;
                get_real(f, vr_time(f), &t);
                for (int i = 0; i < (phase == 2 ? 20 : 400); i++) {
                    set_real(f, vr_time(f) + 1, 0.01 * sin(4.0 * 3.141592653589793 * t));
                    if (do_step(f, t, 5e-3) > 1) return 0;
                    t += 5e-3;
                }
            }
            void *s = NULL;
            size_t n = 0;
            if (get_state(f, &s) != 0 || state_size(f, s, &n) != 0) return 0;
            Seed *sd = &seeds[(*n_seeds)++];
            sd->b = malloc(n);
            sd->n = n;
            sd->me = f->me;
            if (!sd->b || serialize(f, s, sd->b, n) != 0) return 0;
            free_state(f, &s);
        }
        free_instance(f);
    }
    return 1;
}

static void mutate(uint64_t *r, unsigned char **buf, size_t *n) {
    unsigned char *b = *buf;
    const size_t lo = *n > 64 ? 48 : 0; /* mostly past the header (magic, size, GUID) */
    const int k = 1 + (int)rnd(r, 4);
    for (int j = 0; j < k; j++) {
        const size_t pos = rnd(r, 100) < 5 ? rnd(r, *n) : lo + rnd(r, *n - lo);
        switch (rnd(r, 10)) {
            case 0: case 1:
                b[pos] ^= (unsigned char)(1u << rnd(r, 8));
                break;
            case 2:
                b[pos] = BYTES[rnd(r, sizeof BYTES)];
                break;
            case 3: case 4: case 5: {
                const size_t p8 = pos & ~(size_t)7;
                if (p8 + 8 <= *n) {
                    double d = DOUBLES[rnd(r, sizeof DOUBLES / sizeof DOUBLES[0])];
                    memcpy(b + p8, &d, 8);
                }
                break;
            }
            case 6: case 7: case 8: {
                const size_t p4 = pos & ~(size_t)3;
                if (p4 + 4 <= *n) {
                    int32_t i = INTS[rnd(r, sizeof INTS / sizeof INTS[0])];
                    memcpy(b + p4, &i, 4);
                }
                break;
            }
            default: {
                /* truncate or extend (the copy has exactly the new size for ASan) */
                size_t m = rnd(r, 2) ? *n - 1 - rnd(r, *n / 2) : *n + 1 + rnd(r, 64);
                unsigned char *c = calloc(m ? m : 1, 1);
                if (!c) return;
                memcpy(c, b, m < *n ? m : *n);
                free(b);
                *buf = b = c;
                *n = m;
                return;
            }
        }
    }
}

static int run_states(Fmu *f, Stats *st, long mutations, uint64_t seed) {
    Seed seeds[N_SEEDS];
    int n_seeds = 0;
    if (!make_seeds(f, seeds, &n_seeds)) { fprintf(stderr, "seed states failed\n"); return 1; }
    uint64_t r = seed * 2654435761u + 1;
    Fmu *inst[2] = {f, NULL};
    Fmu me = *f;
    if (!f->fmi3) inst[1] = &me;
    if (!instantiate(f, 0) || init(f) > 1) return 1;
    if (inst[1] && (!instantiate(&me, 1) || init(&me) > 1)) return 1;
    for (long m = 0; m < mutations; m++) {
        const Seed *sd = &seeds[rnd(&r, (size_t)n_seeds)];
        Fmu *g = sd->me ? &me : f;
        size_t n = sd->n;
        unsigned char *b = malloc(n);
        if (!b) return 1;
        memcpy(b, sd->b, n);
        mutate(&r, &b, &n);
        const clock_t c0 = clock();
        void *s = NULL;
        int status = deserialize(g, b, n, &s);
        status_ok(st, status, "deserialize");
        if (status <= 1) {
            status = set_state(g, s);
            status_ok(st, status, "set state");
            if (status <= 1) {
                st->accepted++;
                double t = 0.0;
                status = get_real(g, 0, &t);
                read_all(g, st);
                if (!g->me) {
                    /* short steps: a mutated parameter may make the model legally stiff or
                     * fast (e.g. a belt mode of 1e9 rad/s), the solver then resolves it */
                    status_ok(st, do_step(g, t, 1e-5), "do step");
                    status_ok(st, do_step(g, t + 1e-5, 1e-5), "do step");
                } else {
                    me_use(g, st, t);
                }
                read_all(g, st);
                size_t n2 = 0;
                status_ok(st, get_state(g, &s), "get state into existing");
                status = state_size(g, s, &n2);
                status_ok(st, status, "state size");
                if (status <= 1 && n2 > 0 && n2 < 1u << 20) {
                    unsigned char *b2 = malloc(n2);
                    if (b2) status_ok(st, serialize(g, s, b2, n2), "serialize");
                    free(b2);
                }
            }
            status_ok(st, free_state(g, &s), "free state");
        }
        const double secs = (double)(clock() - c0) / CLOCKS_PER_SEC;
        if (secs > 0.5) {
            /* slow but legal (e.g. a stiff parameter): reported, not a failure */
            fprintf(stderr, "mutation %ld took %.1f s; differing bytes:", m, secs);
            for (size_t i = 0; i < n && i < sd->n; i++)
                if (b[i] != sd->b[i]) fprintf(stderr, " %zu", i);
            fprintf(stderr, "\n");
        }
        free(b);
        if (m % 16 == 15) {
            /* from whatever state the mutation left: reset must always work */
            if (reset(g) > 1) { st->failed_reset++; fprintf(stderr, "reset failed\n"); }
            if (init(g) > 1) { st->failed_reset++; fprintf(stderr, "init after reset\n"); }
        }
    }
    free_instance(f);
    if (inst[1]) free_instance(&me);
    for (int i = 0; i < n_seeds; i++) free(seeds[i].b);
    return 0;
}

static int run_calls(Fmu *f, Stats *st, long calls, uint64_t seed) {
    uint64_t r = seed * 2654435761u + 7;
    void *states[4] = {NULL, NULL, NULL, NULL};
    double t = 0.0;
    if (!instantiate(f, (int)rnd(&r, 2))) return 1;
    for (long c = 0; c < calls; c++) {
        const size_t k = rnd(&r, 4);
        switch (rnd(&r, 16)) {
            case 0: status_ok(st, init(f), "init"); t = 0.0; break;
            case 1: status_ok(st, reset(f), "reset"); t = 0.0; break;
            case 2: status_ok(st, terminate(f), "terminate"); break;
            case 3: case 4: {
                /* bad step sizes, not long ones (a long step is legal, only slow) */
                static const double BAD_H[] = {NAN, INFINITY, -INFINITY, -1.0, 0.0, -0.0,
                                               5e-324, 1e-300};
                const double h = rnd(&r, 8) ? 1e-3 * (double)(1 + rnd(&r, 20))
                                            : BAD_H[rnd(&r, 8)];
                const double t0 = rnd(&r, 8) ? t : t + DOUBLES[rnd(&r, 16)];
                const int status = f->me ? 3 : do_step(f, t0, h);
                if (!f->me) status_ok(st, status, "do step");
                if (status <= 1) t = t0 + h;
                break;
            }
            case 5: me_use(f, st, t); t += f->me ? 1e-4 : 0.0; break;
            case 6: case 7: {
                const unsigned vr = (unsigned)rnd(&r, 80);
                const double x = rnd(&r, 3) ? 0.01 * (double)((int)rnd(&r, 200) - 100)
                                            : DOUBLES[rnd(&r, 16)];
                status_ok(st, set_real(f, vr, x), "set real");
                break;
            }
            case 8: read_all(f, st); break;
            case 9: status_ok(st, get_state(f, &states[k]), "get state"); break;
            case 10:
                if (states[k]) status_ok(st, set_state(f, states[k]), "set state");
                get_real(f, vr_time(f), &t);
                break;
            case 11: status_ok(st, free_state(f, &states[k]), "free state"); break;
            case 12: {
                size_t n = 0;
                if (!states[k] || state_size(f, states[k], &n) > 1 || n == 0 || n > 1u << 20)
                    break;
                unsigned char *b = malloc(n);
                if (!b) break;
                status_ok(st, serialize(f, states[k], b, n), "serialize");
                void *s = NULL;
                status_ok(st, deserialize(f, b, n, &s), "deserialize");
                if (s) status_ok(st, free_state(f, &s), "free state");
                free(b);
                break;
            }
            case 13:
                if (f->me) status_ok(st, (int)f->event2(f->inst), "enter event mode");
                break;
            case 14:
                if (f->me) status_ok(st, (int)f->cont2(f->inst), "enter continuous mode");
                break;
            default:
                if (rnd(&r, 8) == 0) {
                    for (int i = 0; i < 4; i++)
                        if (states[i]) free_state(f, &states[i]);
                    free_instance(f);
                    if (!instantiate(f, (int)rnd(&r, 2))) return 1;
                    t = 0.0;
                }
        }
    }
    for (int i = 0; i < 4; i++)
        if (states[i]) free_state(f, &states[i]);
    free_instance(f);
    return 0;
}

/* states of model B (another FMU of the toolkit: same magic, another size) handed to A */
static int run_foreign(Fmu *a, Fmu *b, Stats *st) {
    if (!instantiate(a, 0) || init(a) > 1 || !instantiate(b, 0) || init(b) > 1) return 1;
    int fails = 0;
    void *sb = NULL;
    if (get_state(b, &sb) != 0) return 1;
#define MUST_FAIL(call, what)                                                  \
    do {                                                                       \
        int s_ = (call);                                                       \
        status_ok(st, s_, what);                                               \
        if (s_ != 3) { fails++; fprintf(stderr, "%s accepted a foreign state\n", what); } \
    } while (0)
    void *s = sb;
    MUST_FAIL(get_state(a, &s), "get state into a foreign state");
    MUST_FAIL(set_state(a, sb), "set state");
    size_t n = 0;
    MUST_FAIL(state_size(a, sb, &n), "serialized state size");
    unsigned char big[65536];
    MUST_FAIL(serialize(a, sb, big, sizeof big), "serialize");
    s = sb;
    MUST_FAIL(free_state(a, &s), "free state");
    size_t nb = 0;
    if (state_size(b, sb, &nb) == 0 && nb <= sizeof big && serialize(b, sb, big, nb) == 0) {
        void *s2 = NULL;
        MUST_FAIL(deserialize(a, big, nb, &s2), "deserialize");
    }
#undef MUST_FAIL
    free_state(b, &sb);
    free_instance(a);
    free_instance(b);
    return fails;
}

int main(int argc, char **argv) {
    if (argc < 8) {
        fprintf(stderr, "usage: %s states|calls|foreign <fmi 2|3> <binary> <guid> "
                        "<finite vrs> <n>|<binary B> <seed>|<guid B>\n", argv[0]);
        return 2;
    }
    const char *mode = argv[1];
    Fmu f;
    load(&f, atoi(argv[2]) == 3, argv[3], argv[4]);
    Stats st;
    memset(&st, 0, sizeof st);
    for (char *p = argv[5]; *p && st.n_finite < 256;) {
        st.finite[st.n_finite++] = (unsigned)strtoul(p, &p, 10);
        if (*p == ',') p++;
    }
    int rc;
    long n = 0;
    if (strcmp(mode, "foreign") == 0) {
        Fmu b;
        load(&b, f.fmi3, argv[6], argv[7]);
        rc = run_foreign(&f, &b, &st);
    } else {
        n = atol(argv[6]);
        const uint64_t seed = (uint64_t)strtoull(argv[7], NULL, 10);
        rc = strcmp(mode, "states") == 0 ? run_states(&f, &st, n, seed)
                                         : run_calls(&f, &st, n, seed);
    }
    printf("%s fmi%d: %ld iterations, %ld states accepted, %ld calls, %ld bad statuses, "
           "%ld non-finite OK values, %ld failed resets, rc %d\n", mode, f.fmi3 ? 3 : 2, n,
           st.accepted, st.calls, st.bad_status, st.ok_nonfinite, st.failed_reset, rc);
    return rc || st.bad_status || st.ok_nonfinite || st.failed_reset ? 1 : 0;
}
