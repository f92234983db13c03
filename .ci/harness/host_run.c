/* Minimal Co-Simulation host: loads an FMU binary, runs it with its default parameters and
 * prints the outputs at every communication point with %.17g, so that the same run of two
 * builds of one FMU (win64 under Wine, linux64 natively, ...) can be compared number by
 * number (tests/compliance/test_win64.py).
 *
 *   host_run <binary> <fmi 2|3> <guid|token> <stop time> <step> <outputs> [input ...]
 *
 * <outputs>: comma-separated value references, each prefixed r (Real / Float64) or b
 *            (Boolean), e.g. r1,r2,b9
 * <input>:   vr=value   a Real parameter or input set before initialization
 *            vr~a,f     a Real input set to a sin(2 pi f t) before every step
 * Output: one line per communication point, "t y1 y2 ...". Messages of the FMU go to stderr.
 * Exit code 0 if every call returned OK or Warning, 1 if the FMU refused one, 2 on bad
 * arguments or a missing function.
 *
 * One source for every platform: LoadLibrary/GetProcAddress on Windows, dlopen/dlsym
 * elsewhere. */
#ifdef _WIN32
#include <windows.h>
#else
#include <dlfcn.h>
#endif
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

#define MAX_VARS 64
#define PI 3.14159265358979323846

typedef void (*Function)(void);

#ifdef _WIN32
typedef HMODULE Library;
static Library lib_open(const char *path) { return LoadLibraryA(path); }
static Function lib_symbol(Library lib, const char *name) {
    Function f;
    FARPROC p = GetProcAddress(lib, name);
    memcpy(&f, &p, sizeof f);
    return f;
}
static void lib_close(Library lib) { FreeLibrary(lib); }
static const char *lib_error(void) { return "LoadLibrary failed"; }
#else
typedef void *Library;
static Library lib_open(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static Function lib_symbol(Library lib, const char *name) {
    Function f;
    void *p = dlsym(lib, name);
    memcpy(&f, &p, sizeof f); /* object to function pointer without a pedantic cast */
    return f;
}
static void lib_close(Library lib) { dlclose(lib); }
static const char *lib_error(void) { return dlerror(); }
#endif

typedef struct {
    unsigned vr;
    char type; /* 'r' or 'b' */
} Output;

typedef struct {
    unsigned vr;
    int sine;        /* 0: constant value a; 1: a sin(2 pi f t) */
    double a, f;
} Input;

typedef struct {
    Output out[MAX_VARS];
    int n_out;
    Input in[MAX_VARS];
    int n_in;
} Run;

static int parse_outputs(const char *s, Run *run) {
    while (*s) {
        char type = *s++;
        char *end;
        unsigned long vr = strtoul(s, &end, 10);
        if ((type != 'r' && type != 'b') || end == s || run->n_out == MAX_VARS) return 0;
        run->out[run->n_out].vr = (unsigned)vr;
        run->out[run->n_out++].type = type;
        s = end;
        if (*s == ',') s++;
        else if (*s) return 0;
    }
    return run->n_out > 0;
}

static int parse_input(const char *s, Run *run) {
    char *end;
    Input *in = &run->in[run->n_in];
    if (run->n_in == MAX_VARS) return 0;
    in->vr = (unsigned)strtoul(s, &end, 10);
    if (end == s || (*end != '=' && *end != '~')) return 0;
    in->sine = *end == '~';
    s = end + 1;
    in->a = strtod(s, &end);
    if (end == s) return 0;
    in->f = 0.0;
    if (in->sine) {
        if (*end != ',') return 0;
        s = end + 1;
        in->f = strtod(s, &end);
        if (end == s) return 0;
    }
    if (*end) return 0;
    run->n_in++;
    return 1;
}

static double input_at(const Input *in, double t) {
    return in->sine ? in->a * sin(2.0 * PI * in->f * t) : in->a;
}

static void logger2(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                    fmi2String category, fmi2String message, ...) {
    (void)env;
    fprintf(stderr, "[%s %d %s] %s\n", instance ? instance : "?", (int)status,
            category ? category : "", message ? message : "");
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                    fmi3String message) {
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)status, category ? category : "",
            message ? message : "");
}

#define LOAD(type, var, name)                                              \
    type *var;                                                             \
    do {                                                                   \
        Function f_ = lib_symbol(lib, name);                               \
        if (!f_) { fprintf(stderr, "missing %s\n", name); return 2; }      \
        memcpy(&var, &f_, sizeof var);                                     \
    } while (0)

#define CALL(expr, what)                                                   \
    do {                                                                   \
        int st_ = (int)(expr);                                             \
        if (st_ > 1) { fprintf(stderr, "%s: status %d\n", what, st_); return 1; } \
    } while (0)

static void print_row(double t, const double *r, const int *b, const Run *run) {
    printf("%.17g", t);
    for (int k = 0; k < run->n_out; k++) {
        if (run->out[k].type == 'r') printf(" %.17g", r[k]);
        else printf(" %d", b[k]);
    }
    printf("\n");
}

static int run_fmi2(Library lib, const char *guid, double stop, double h, long n_steps,
                    const Run *run) {
    LOAD(fmi2InstantiateTYPE, instantiate, "fmi2Instantiate");
    LOAD(fmi2FreeInstanceTYPE, free_instance, "fmi2FreeInstance");
    LOAD(fmi2SetupExperimentTYPE, setup, "fmi2SetupExperiment");
    LOAD(fmi2EnterInitializationModeTYPE, enter_init, "fmi2EnterInitializationMode");
    LOAD(fmi2ExitInitializationModeTYPE, exit_init, "fmi2ExitInitializationMode");
    LOAD(fmi2SetRealTYPE, set_real, "fmi2SetReal");
    LOAD(fmi2GetRealTYPE, get_real, "fmi2GetReal");
    LOAD(fmi2GetBooleanTYPE, get_boolean, "fmi2GetBoolean");
    LOAD(fmi2DoStepTYPE, do_step, "fmi2DoStep");
    LOAD(fmi2TerminateTYPE, terminate, "fmi2Terminate");

    fmi2CallbackFunctions cb = {logger2, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("host_run", fmi2CoSimulation, guid, "file:///", &cb,
                                  fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 1; }
    for (int k = 0; k < run->n_in; k++) {
        fmi2Real x = input_at(&run->in[k], 0.0);
        CALL(set_real(c, &run->in[k].vr, 1, &x), "fmi2SetReal");
    }
    CALL(setup(c, fmi2False, 0.0, 0.0, fmi2True, stop), "fmi2SetupExperiment");
    CALL(enter_init(c), "fmi2EnterInitializationMode");
    CALL(exit_init(c), "fmi2ExitInitializationMode");
    double r[MAX_VARS] = {0};
    int b[MAX_VARS] = {0};
    for (long i = 0;; i++) {
        const double t = (double)i * h;
        for (int k = 0; k < run->n_out; k++) {
            fmi2Boolean v = fmi2False;
            if (run->out[k].type == 'r') {
                CALL(get_real(c, &run->out[k].vr, 1, &r[k]), "fmi2GetReal");
            } else {
                CALL(get_boolean(c, &run->out[k].vr, 1, &v), "fmi2GetBoolean");
                b[k] = v != fmi2False;
            }
        }
        print_row(t, r, b, run);
        if (i == n_steps) break;
        for (int k = 0; k < run->n_in; k++) {
            if (!run->in[k].sine) continue;
            fmi2Real x = input_at(&run->in[k], t);
            CALL(set_real(c, &run->in[k].vr, 1, &x), "fmi2SetReal");
        }
        CALL(do_step(c, t, h, fmi2True), "fmi2DoStep");
    }
    CALL(terminate(c), "fmi2Terminate");
    free_instance(c);
    return 0;
}

static int run_fmi3(Library lib, const char *token, double stop, double h, long n_steps,
                    const Run *run) {
    LOAD(fmi3InstantiateCoSimulationTYPE, instantiate, "fmi3InstantiateCoSimulation");
    LOAD(fmi3FreeInstanceTYPE, free_instance, "fmi3FreeInstance");
    LOAD(fmi3EnterInitializationModeTYPE, enter_init, "fmi3EnterInitializationMode");
    LOAD(fmi3ExitInitializationModeTYPE, exit_init, "fmi3ExitInitializationMode");
    LOAD(fmi3SetFloat64TYPE, set_real, "fmi3SetFloat64");
    LOAD(fmi3GetFloat64TYPE, get_real, "fmi3GetFloat64");
    LOAD(fmi3GetBooleanTYPE, get_boolean, "fmi3GetBoolean");
    LOAD(fmi3DoStepTYPE, do_step, "fmi3DoStep");
    LOAD(fmi3TerminateTYPE, terminate, "fmi3Terminate");

    fmi3Instance c = instantiate("host_run", token, "file:///", fmi3False, fmi3False,
                                 fmi3False, fmi3False, NULL, 0, NULL, logger3, NULL);
    if (!c) { fprintf(stderr, "fmi3InstantiateCoSimulation failed\n"); return 1; }
    for (int k = 0; k < run->n_in; k++) {
        fmi3Float64 x = input_at(&run->in[k], 0.0);
        CALL(set_real(c, &run->in[k].vr, 1, &x, 1), "fmi3SetFloat64");
    }
    CALL(enter_init(c, fmi3False, 0.0, 0.0, fmi3True, stop), "fmi3EnterInitializationMode");
    CALL(exit_init(c), "fmi3ExitInitializationMode");
    double r[MAX_VARS] = {0};
    int b[MAX_VARS] = {0};
    for (long i = 0;; i++) {
        const double t = (double)i * h;
        for (int k = 0; k < run->n_out; k++) {
            fmi3Boolean v = fmi3False;
            if (run->out[k].type == 'r') {
                CALL(get_real(c, &run->out[k].vr, 1, &r[k], 1), "fmi3GetFloat64");
            } else {
                CALL(get_boolean(c, &run->out[k].vr, 1, &v, 1), "fmi3GetBoolean");
                b[k] = v != fmi3False;
            }
        }
        print_row(t, r, b, run);
        if (i == n_steps) break;
        for (int k = 0; k < run->n_in; k++) {
            if (!run->in[k].sine) continue;
            fmi3Float64 x = input_at(&run->in[k], t);
            CALL(set_real(c, &run->in[k].vr, 1, &x, 1), "fmi3SetFloat64");
        }
        fmi3Boolean event = fmi3False, terminate_now = fmi3False, early = fmi3False;
        fmi3Float64 reached = 0.0;
        CALL(do_step(c, t, h, fmi3True, &event, &terminate_now, &early, &reached),
             "fmi3DoStep");
    }
    CALL(terminate(c), "fmi3Terminate");
    free_instance(c);
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 7) {
        fprintf(stderr, "usage: %s <binary> <fmi 2|3> <guid|token> <stop time> <step> "
                        "<outputs> [vr=value | vr~amplitude,frequency ...]\n", argv[0]);
        return 2;
    }
    const int fmi = atoi(argv[2]);
    const double stop = strtod(argv[4], NULL), h = strtod(argv[5], NULL);
    if (fmi != 2 && fmi != 3) { fprintf(stderr, "fmi version must be 2 or 3\n"); return 2; }
    if (!(h > 0.0) || !(stop >= 0.0)) {
        fprintf(stderr, "stop time must be >= 0 and step > 0\n");
        return 2;
    }
    Run run;
    memset(&run, 0, sizeof run);
    if (!parse_outputs(argv[6], &run)) { fprintf(stderr, "bad outputs %s\n", argv[6]); return 2; }
    for (int k = 7; k < argc; k++) {
        if (!parse_input(argv[k], &run)) { fprintf(stderr, "bad input %s\n", argv[k]); return 2; }
    }
    const long n_steps = lround(stop / h);
    Library lib = lib_open(argv[1]);
    if (!lib) { fprintf(stderr, "cannot load %s: %s\n", argv[1], lib_error()); return 2; }
    const int rc = fmi == 2 ? run_fmi2(lib, argv[3], stop, h, n_steps, &run)
                            : run_fmi3(lib, argv[3], stop, h, n_steps, &run);
    fflush(stdout);
    lib_close(lib);
    return rc;
}
