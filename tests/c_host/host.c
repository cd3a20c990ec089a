/*
 * A minimal FMI 2.0 co-simulation host in plain C, for the native-layer tests.
 *
 * It links no Python and unzips nothing: the test extracts the FMU and passes
 * the folder. It dlopens binaries/linux64/<id>.so with RTLD_NOW | RTLD_LOCAL,
 * sets parameters and constant inputs, steps, and prints one CSV row per
 * communication point (the initial one, then after every step):
 *
 *     host DIR ID GUID STEP N_STEPS INPUTS OUTPUTS [PARAMETERS]
 *
 * INPUTS and PARAMETERS are comma-separated "vr=value" Real settings (may be
 * ""), OUTPUTS comma-separated Real value references. Inputs are set in
 * initialization mode and again before every doStep; parameters only in
 * initialization mode. Log messages go to stderr as
 * "log <status> [<instance>] <category>: <message>".
 *
 * Exit status: 0 all calls OK, 1 usage, 2 the FMU binary does not load,
 * 3 Python was already in the process (the test would prove nothing),
 * 4 fmi2Instantiate returned NULL, 10 + status when a call returned
 * fmi2Discard or worse (the host then terminates, when allowed, and frees).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_host.h"

typedef Component (*InstantiateFn)(const char *, int, const char *, const char *, const Callbacks *, int, int);
typedef Status (*SetupExperimentFn)(Component, int, double, double, int, double);
typedef Status (*ComponentFn)(Component);
typedef Status (*SetRealFn)(Component, const unsigned *, size_t, const double *);
typedef Status (*GetRealFn)(Component, const unsigned *, size_t, double *);
typedef Status (*DoStepFn)(Component, double, double, int);
typedef void (*FreeInstanceFn)(Component);


static void logger(void *env, const char *instance, Status status, const char *category,
                   const char *message, ...)
{
    (void)env;
    char text[4096];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    fprintf(stderr, "log %s [%s] %s: %s\n", status_name(status), instance ? instance : "",
            category ? category : "", text);
}

/* Parse "vr=value,vr=value" (or "vr,vr" when values is NULL); returns the count. */
static size_t parse_list(const char *text, unsigned *vrs, double *values, size_t capacity)
{
    size_t n = 0;
    char *copy = strdup(text), *save = NULL;
    for (char *item = strtok_r(copy, ",", &save); item && n < capacity; item = strtok_r(NULL, ",", &save)) {
        vrs[n] = (unsigned)strtoul(item, NULL, 10);
        if (values) {
            const char *eq = strchr(item, '=');
            values[n] = eq ? strtod(eq + 1, NULL) : 0.0;
        }
        ++n;
    }
    free(copy);
    return n;
}

static void *need(void *library, const char *name)
{
    void *symbol = dlsym(library, name);
    if (!symbol) {
        fprintf(stderr, "host: the FMU binary has no %s\n", name);
        exit(2);
    }
    return symbol;
}

int main(int argc, char **argv)
{
    if (argc < 8 || argc > 9) {
        fprintf(stderr, "usage: %s DIR ID GUID STEP N_STEPS INPUTS OUTPUTS [PARAMETERS]\n", argv[0]);
        return 1;
    }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    double step = strtod(argv[4], NULL);
    long n_steps = strtol(argv[5], NULL, 10);
    enum { MAX = 64 };
    unsigned in_vr[MAX], out_vr[MAX], par_vr[MAX];
    double in_value[MAX], out_value[MAX], par_value[MAX];
    size_t n_in = parse_list(argv[6], in_vr, in_value, MAX);
    size_t n_out = parse_list(argv[7], out_vr, NULL, MAX);
    size_t n_par = argc == 9 ? parse_list(argv[8], par_vr, par_value, MAX) : 0;

    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        fprintf(stderr, "host: Python is already in this process; the test needs a host without it\n");
        return 3;
    }

    char path[PATH_MAX + 64];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    void *library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!library) {
        fprintf(stderr, "host: cannot load %s: %s\n", path, dlerror());
        return 2;
    }
    InstantiateFn instantiate = (InstantiateFn)need(library, "fmi2Instantiate");
    SetupExperimentFn setup = (SetupExperimentFn)need(library, "fmi2SetupExperiment");
    ComponentFn enter_init = (ComponentFn)need(library, "fmi2EnterInitializationMode");
    ComponentFn exit_init = (ComponentFn)need(library, "fmi2ExitInitializationMode");
    ComponentFn terminate = (ComponentFn)need(library, "fmi2Terminate");
    SetRealFn set_real = (SetRealFn)need(library, "fmi2SetReal");
    GetRealFn get_real = (GetRealFn)need(library, "fmi2GetReal");
    DoStepFn do_step = (DoStepFn)need(library, "fmi2DoStep");
    FreeInstanceFn free_instance = (FreeInstanceFn)need(library, "fmi2FreeInstance");

    char resources[PATH_MAX + 64];
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    Callbacks callbacks = {logger, calloc, free, NULL, NULL};
    Component c = instantiate("host", 1 /* co-simulation */, guid, resources, &callbacks, 0, 1);
    if (!c) {
        fprintf(stderr, "host: fmi2Instantiate returned NULL\n");
        return 4;
    }

    Status status = 0;
    const char *failed = NULL;
#define CALL(name, expression)                                                                     \
    if (!failed && (status = (expression)) > 1)                                                    \
        failed = name;

    CALL("fmi2SetupExperiment", setup(c, 0, 0.0, 0.0, 1, step * (double)n_steps));
    CALL("fmi2EnterInitializationMode", enter_init(c));
    if (n_par)
        CALL("fmi2SetReal", set_real(c, par_vr, n_par, par_value));
    if (n_in)
        CALL("fmi2SetReal", set_real(c, in_vr, n_in, in_value));
    CALL("fmi2ExitInitializationMode", exit_init(c));

    printf("time");
    for (size_t i = 0; i < n_out; ++i)
        printf(",%u", out_vr[i]);
    printf("\n");
    for (long k = 0; k <= n_steps && !failed; ++k) {
        double t = (double)k * step;
        if (k > 0) {
            if (n_in)
                CALL("fmi2SetReal", set_real(c, in_vr, n_in, in_value));
            CALL("fmi2DoStep", do_step(c, (double)(k - 1) * step, step, 1));
        }
        CALL("fmi2GetReal", get_real(c, out_vr, n_out, out_value));
        if (failed)
            break;
        printf("%.17g", t);
        for (size_t i = 0; i < n_out; ++i)
            printf(",%.17g", out_value[i]);
        printf("\n");
    }
    int exit_code = 0;
    if (failed) {
        fprintf(stderr, "host: %s returned %s\n", failed, status_name(status));
        exit_code = 10 + status;
    }
    if (status != 4) { /* after fmi2Fatal only fmi2FreeInstance is allowed */
        Status t = terminate(c);
        fprintf(stderr, "host: fmi2Terminate returned %s\n", status_name(t));
    }
    free_instance(c);
    dlclose(library);
    fflush(stdout);
    return exit_code;
}
