/*
 * A plain C FMI 2.0 host that runs a closed loop of FMUs, for the native FMUs' tests on
 * linux64 and, built with MinGW-w64, on win64 under Wine. One source for both platforms.
 *
 *     loop_host STEP N_STEPS N_FMUS (ID DIR GUID)... LINKS OUTPUTS [PARAMETERS]
 *
 * The FMUs are extracted folders; each gets one instance (named after its ID). LINKS is
 * "K:VR>L:VR,..." (Real output VR of FMU K feeds Real input VR of FMU L), OUTPUTS
 * "K:VR,..." the Real values printed, PARAMETERS "K:VR=X,..." Real parameters set in
 * initialization mode (may be "" or left out). Gauss-Seidel in the order given: before
 * FMU K steps, its linked inputs are set from the current outputs. One CSV row per
 * communication point (%.17g), the initial one first.
 *
 * Exit status: 0 all OK, 1 usage, 2 a binary does not load or lacks an FMI function,
 * 4 fmi2Instantiate returned NULL, 10 + status when a call returned fmi2Discard or worse.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
#define PLATFORM "win64"
#define EXTENSION ".dll"
#define SEPARATOR "\\"
static void *open_library(const char *path) { return (void *)LoadLibraryA(path); }
static void *symbol(void *library, const char *name) { return (void *)GetProcAddress((HMODULE)library, name); }
#else
#include <dlfcn.h>
#define PLATFORM "linux64"
#define EXTENSION ".so"
#define SEPARATOR "/"
static void *open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *symbol(void *library, const char *name) { return dlsym(library, name); }
#endif

#include "fmi2_host.h"

typedef struct {
    Component (*instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int);
    void (*free_instance)(Component);
    Status (*setup)(Component, int, double, double, int, double);
    Status (*enter)(Component), (*exit)(Component), (*terminate)(Component);
    Status (*step)(Component, double, double, int);
    Status (*set_real)(Component, const unsigned *, size_t, const double *);
    Status (*get_real)(Component, const unsigned *, size_t, double *);
    Component c;
} Fmu;

enum { MAX_FMUS = 8, MAX_ITEMS = 64 };

typedef struct {
    int from, to; /* FMU indices */
    unsigned out, in; /* value references */
    double value;     /* a parameter's value */
} Item;

static void logger(void *env, const char *instance, Status status, const char *category, const char *message, ...)
{
    (void)env, (void)category;
    char text[4096];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    fprintf(stderr, "log %s [%s] %s\n", status_name(status), instance ? instance : "", text);
}

static void *need(void *library, const char *name)
{
    void *found = symbol(library, name);
    if (!found) {
        fprintf(stderr, "host: the FMU binary has no %s\n", name);
        exit(2);
    }
    return found;
}

/* "K:VR>L:VR" (link), "K:VR" (output) or "K:VR=X" (parameter) items, comma-separated. */
static size_t parse_items(const char *text, Item *items)
{
    size_t n = 0;
    const char *p = text;
    while (*p && n < MAX_ITEMS) {
        Item item = {0};
        char *end;
        item.from = (int)strtol(p, &end, 10);
        item.out = (unsigned)strtoul(end + 1, &end, 10);
        if (*end == '>') {
            item.to = (int)strtol(end + 1, &end, 10);
            item.in = (unsigned)strtoul(end + 1, &end, 10);
        } else if (*end == '=') {
            item.value = strtod(end + 1, &end);
        }
        items[n++] = item;
        p = *end == ',' ? end + 1 : end;
        if (*end && *end != ',')
            break;
    }
    return n;
}

int main(int argc, char **argv)
{
    if (argc < 4) {
        fprintf(stderr, "usage: %s STEP N_STEPS N_FMUS (ID DIR GUID)... LINKS OUTPUTS [PARAMETERS]\n", argv[0]);
        return 1;
    }
    double h = strtod(argv[1], NULL);
    long n_steps = strtol(argv[2], NULL, 10);
    int n_fmus = atoi(argv[3]);
    if (n_fmus < 1 || n_fmus > MAX_FMUS || argc < 4 + 3 * n_fmus + 2) {
        fprintf(stderr, "host: expected %d FMUs (ID DIR GUID each), then LINKS and OUTPUTS\n", n_fmus);
        return 1;
    }
    static Fmu fmus[MAX_FMUS];
    Callbacks callbacks = {logger, calloc, free, NULL, NULL};
    for (int k = 0; k < n_fmus; ++k) {
        const char *id = argv[4 + 3 * k], *dir = argv[5 + 3 * k], *guid = argv[6 + 3 * k];
        char path[4096], resources[4200];
        snprintf(path, sizeof path, "%s" SEPARATOR "binaries" SEPARATOR PLATFORM SEPARATOR "%s" EXTENSION, dir, id);
        void *library = open_library(path);
        if (!library) {
            fprintf(stderr, "host: cannot load %s\n", path);
            return 2;
        }
        Fmu *f = &fmus[k];
        f->instantiate = need(library, "fmi2Instantiate");
        f->free_instance = need(library, "fmi2FreeInstance");
        f->setup = need(library, "fmi2SetupExperiment");
        f->enter = need(library, "fmi2EnterInitializationMode");
        f->exit = need(library, "fmi2ExitInitializationMode");
        f->terminate = need(library, "fmi2Terminate");
        f->step = need(library, "fmi2DoStep");
        f->set_real = need(library, "fmi2SetReal");
        f->get_real = need(library, "fmi2GetReal");
        /* a file URI of the resources folder: file:///C:/... on Windows, file:///... elsewhere */
        snprintf(resources, sizeof resources, "file://%s%s/resources", dir[0] == '/' ? "" : "/", dir);
        for (char *p = resources; *p; ++p)
            if (*p == '\\')
                *p = '/';
        f->c = f->instantiate(id, 1 /* co-simulation */, guid, resources, &callbacks, 0, 0);
        if (!f->c) {
            fprintf(stderr, "host: fmi2Instantiate of %s returned NULL\n", id);
            return 4;
        }
    }
    const char *rest = argv[4 + 3 * n_fmus];
    Item links[MAX_ITEMS], outputs[MAX_ITEMS], parameters[MAX_ITEMS];
    size_t n_links = parse_items(rest, links);
    size_t n_outputs = parse_items(argv[5 + 3 * n_fmus], outputs);
    size_t n_parameters = argc > 6 + 3 * n_fmus ? parse_items(argv[6 + 3 * n_fmus], parameters) : 0;

    Status status = 0;
    const char *failed = NULL;
#define CALL(name, expression)                                                                     \
    if (!failed && (status = (expression)) > 1)                                                    \
        failed = name;
    for (int k = 0; k < n_fmus; ++k) {
        CALL("fmi2SetupExperiment", fmus[k].setup(fmus[k].c, 0, 0.0, 0.0, 0, 0.0));
        CALL("fmi2EnterInitializationMode", fmus[k].enter(fmus[k].c));
    }
    for (size_t i = 0; i < n_parameters; ++i)
        CALL("fmi2SetReal", fmus[parameters[i].from].set_real(fmus[parameters[i].from].c, &parameters[i].out, 1,
                                                             &parameters[i].value));
    for (int k = 0; k < n_fmus; ++k)
        CALL("fmi2ExitInitializationMode", fmus[k].exit(fmus[k].c));

    for (long step = 0; step <= n_steps && !failed; ++step) {
        if (step > 0) {
            double t = (double)(step - 1) * h;
            for (int k = 0; k < n_fmus && !failed; ++k) {
                for (size_t i = 0; i < n_links; ++i) {
                    if (links[i].to != k)
                        continue;
                    double value;
                    CALL("fmi2GetReal", fmus[links[i].from].get_real(fmus[links[i].from].c, &links[i].out, 1, &value));
                    CALL("fmi2SetReal", fmus[k].set_real(fmus[k].c, &links[i].in, 1, &value));
                }
                CALL("fmi2DoStep", fmus[k].step(fmus[k].c, t, h, 1));
            }
        }
        printf("%.17g", (double)step * h);
        for (size_t i = 0; i < n_outputs && !failed; ++i) {
            double value;
            CALL("fmi2GetReal", fmus[outputs[i].from].get_real(fmus[outputs[i].from].c, &outputs[i].out, 1, &value));
            printf(",%.17g", value);
        }
        printf("\n");
    }
    if (failed)
        fprintf(stderr, "host: %s returned %s\n", failed, status_name(status));
    for (int k = 0; k < n_fmus; ++k) {
        if (status != 4)
            fmus[k].terminate(fmus[k].c);
        fmus[k].free_instance(fmus[k].c);
    }
    fflush(stdout);
    return failed ? 10 + status : 0;
}
