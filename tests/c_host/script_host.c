/*
 * A plain C FMI 2.0 host that runs a script of FMI calls, for the call-order,
 * resource-location and state tests and for the fuzz (tests/fmi_fuzz.py).
 *
 * It links no Python. Commands come one per line on stdin; every command
 * prints one result line on stdout, after the log lines of the call:
 *
 *     load ID DIR               dlopen DIR/binaries/linux64/ID.so      -> "load K" or exit 2
 *     use K                     make the K-th loaded FMU (from 0) current; each has its own instance
 *     new NAME GUID LOCATION    fmi2Instantiate (LOCATION taken as is) -> "new ok" / "new null"
 *     free                      fmi2FreeInstance                        -> "free ok"
 *     drop                      fmi2FreeInstance, but keep the freed handle current (host misuse)
 *     forge                     make a handle the FMU never issued current (host misuse)
 *     setup START STOP          fmi2SetupExperiment (STOP "-": none)
 *     enter | exit | terminate | reset
 *     step T H                  fmi2DoStep(T, H)
 *     setr VR X | getr VR | seti VR N | geti VR
 *     get SLOT                  fmi2GetFMUstate into state slot SLOT (0-7)
 *     set SLOT | release SLOT   fmi2SetFMUstate / fmi2FreeFMUstate
 *     save SLOT                 fmi2SerializedFMUstateSize + fmi2SerializeFMUstate -> "... HEX"
 *     restore SLOT HEX          fmi2DeSerializeFMUstate of the bytes HEX into SLOT
 *     cycles N NAME GUID LOCATION   N x (fmi2Instantiate, fmi2FreeInstance) -> "cycles ok RSS0 RSS1" (kB)
 *     rss                       -> "rss KB"
 *     case N                    -> "case N" (marks where a fuzz case begins)
 *     libpython PATH            dlopen a libpython with global symbols, as a host embedding Python does
 *     pystart HOME              start that Python (home HOME) and release the GIL, as such a host does
 *
 * A call's result line is "<command> <status> messages=<n>", n counting the
 * Error and Fatal messages logged during the call; get calls append the value.
 * Log lines are "log <status> <message>". Real values are parsed by strtod
 * (nan, inf and -inf included).
 *
 * With file arguments, `script_host A B ...` runs each script file on a thread
 * of its own, all started together (a barrier), and writes what a script
 * prints to its file name + ".out": several FMUs used on several threads of
 * one process, as FMI 2.0 allows (tests/fmi_fuzz.py --threads). With
 * `script_host --before FILE A B ...` the script FILE runs on the main
 * thread first (what the host did before its threads started).
 */
#define _GNU_SOURCE
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>

/* One source for linux64 and, built with MinGW-w64, win64 (run under Wine for the native FMUs). */
#ifdef _WIN32
#include <windows.h>
#define PLATFORM_PATH "%s\\binaries\\win64\\%s.dll"
static void *open_library(const char *path) { return (void *)LoadLibraryA(path); }
static void *find_symbol(void *library, const char *name) { return (void *)GetProcAddress((HMODULE)library, name); }
static const char *load_error(void)
{
    static char text[40];
    snprintf(text, sizeof text, "Windows error %lu", (unsigned long)GetLastError());
    return text;
}
static int python_in_process(void) { return 0; }
static void *global_symbol(const char *name) { (void)name; return NULL; } /* no Python here */
static void *open_global(const char *path) { (void)path; return NULL; }
#define strtok_r strtok_s
#else
#include <dlfcn.h>
#define PLATFORM_PATH "%s/binaries/linux64/%s.so"
static void *open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *find_symbol(void *library, const char *name) { return dlsym(library, name); }
static const char *load_error(void) { return dlerror(); }
static int python_in_process(void) { return dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL; }
static void *global_symbol(const char *name) { return dlsym(RTLD_DEFAULT, name); }
static void *open_global(const char *path) { return dlopen(path, RTLD_NOW | RTLD_GLOBAL); }
#endif

#include "fmi2_host.h"

typedef struct {
    Component (*instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int);
    void (*free_instance)(Component);
    Status (*setup)(Component, int, double, double, int, double);
    Status (*enter)(Component), (*exit)(Component), (*terminate)(Component), (*reset)(Component);
    Status (*step)(Component, double, double, int);
    Status (*set_real)(Component, const unsigned *, size_t, const double *);
    Status (*get_real)(Component, const unsigned *, size_t, double *);
    Status (*set_integer)(Component, const unsigned *, size_t, const int *);
    Status (*get_integer)(Component, const unsigned *, size_t, int *);
    Status (*get_state)(Component, void **), (*set_state)(Component, void *), (*free_state)(Component, void **);
    Status (*state_size)(Component, void *, size_t *);
    Status (*serialize)(Component, void *, char *, size_t);
    Status (*deserialize)(Component, const char *, size_t, void **);
} Api;

/* Up to four FMUs per script: `load` adds one and makes it current, `use K` picks one. */
enum { MAX_FMUS = 4 };

/* What one script works with: its FMUs, their instances and states, where it prints. */
typedef struct {
    FILE *in, *out;
    Api apis[MAX_FMUS];
    int n_fmus, current;
    int failure_messages; /* Error and Fatal messages since the last command */
} Session;

#define fmi session->apis[session->current]

/* The host's logger; the session is the component environment the FMU passes back. */
static void logger(void *env, const char *instance, Status status, const char *category, const char *message, ...)
{
    (void)instance, (void)category;
    Session *session = env;
    char text[8192];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    for (char *p = text; *p; ++p)
        if (*p == '\n')
            *p = ' ';
    if (!session) {
        printf("log %s (no environment) %s\n", status_name(status), text);
        return;
    }
    if (status >= 3)
        ++session->failure_messages;
    fprintf(session->out, "log %s %s\n", status_name(status), text);
}

static long rss_kb(void)
{
    long pages = 0, resident = 0;
    FILE *statm = fopen("/proc/self/statm", "r");
    if (statm) {
        if (fscanf(statm, "%ld %ld", &pages, &resident) != 2)
            resident = 0;
        fclose(statm);
    }
    return resident * 4;
}

static void *need(void *library, const char *name)
{
    void *symbol = find_symbol(library, name);
    if (!symbol) {
        printf("host: the FMU binary has no %s\n", name);
        exit(2);
    }
    return symbol;
}

static void load(Session *session, const char *dir, const char *id)
{
    if (session->n_fmus == MAX_FMUS) {
        printf("host: at most %d FMUs\n", MAX_FMUS);
        exit(2);
    }
    session->current = session->n_fmus++;
    char path[PATH_MAX + 64];
    snprintf(path, sizeof path, PLATFORM_PATH, dir, id);
    void *library = open_library(path);
    if (!library) {
        printf("host: cannot load %s: %s\n", path, load_error());
        exit(2);
    }
#define NEED(field, name) *(void **)&fmi.field = need(library, name)
    NEED(instantiate, "fmi2Instantiate"); NEED(free_instance, "fmi2FreeInstance");
    NEED(setup, "fmi2SetupExperiment"); NEED(enter, "fmi2EnterInitializationMode");
    NEED(exit, "fmi2ExitInitializationMode"); NEED(terminate, "fmi2Terminate"); NEED(reset, "fmi2Reset");
    NEED(step, "fmi2DoStep"); NEED(set_real, "fmi2SetReal"); NEED(get_real, "fmi2GetReal");
    NEED(set_integer, "fmi2SetInteger"); NEED(get_integer, "fmi2GetInteger");
    NEED(get_state, "fmi2GetFMUstate"); NEED(set_state, "fmi2SetFMUstate"); NEED(free_state, "fmi2FreeFMUstate");
    NEED(state_size, "fmi2SerializedFMUstateSize"); NEED(serialize, "fmi2SerializeFMUstate");
    NEED(deserialize, "fmi2DeSerializeFMUstate");
#undef NEED
}

/* The text after the first n space-separated words of text. */
static const char *after_words(const char *text, int n)
{
    for (int i = 0; i < n; ++i) {
        text += strspn(text, " ");
        text += strcspn(text, " ");
    }
    return text + strspn(text, " ");
}

static int slot_of(const char *text)
{
    int slot = text ? atoi(text) : 0;
    return slot >= 0 && slot < 8 ? slot : 0;
}

/* What a host that embeds Python does before it loads FMUs (needs `libpython` first). */
static int start_python(const char *home)
{
    wchar_t *(*decode)(const char *, size_t *) =
        (wchar_t * (*)(const char *, size_t *)) global_symbol("Py_DecodeLocale");
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))global_symbol("Py_SetPythonHome");
    void (*initialize)(int) = (void (*)(int))global_symbol("Py_InitializeEx");
    void *(*save_thread)(void) = (void *(*)(void))global_symbol("PyEval_SaveThread");
    if (!decode || !set_home || !initialize || !save_thread || !home)
        return -1;
    set_home(decode(home, NULL)); /* Python keeps the string */
    initialize(0);
    save_thread();
    return 0;
}

/* Run the session's script to its end. */
static void run_session(Session *session)
{
    Callbacks callbacks = {logger, calloc, free, NULL, session};
    Component instances[MAX_FMUS] = {0};
    void *all_states[MAX_FMUS][8] = {{0}};
    static char forged[64]; /* a handle no FMU issued */
#define c instances[session->current]
#define states all_states[session->current]
#define failure_messages session->failure_messages
#define printf(...) fprintf(session->out, __VA_ARGS__)
    enum { LINE = 1 << 20 };
    char *line = malloc(LINE), *whole = malloc(LINE);
    if (!line || !whole)
        exit(2);
    while (fgets(line, LINE, session->in)) {
        line[strcspn(line, "\n")] = '\0';
        strcpy(whole, line);
        char *save = NULL, *command = strtok_r(line, " ", &save);
        char *a = strtok_r(NULL, " ", &save), *b = strtok_r(NULL, " ", &save), *d = strtok_r(NULL, " ", &save);
        if (!command)
            continue;
        failure_messages = 0;
        Status s = -1;
        char extra[64] = "";
        if (strcmp(command, "load") == 0) { /* the folder is the rest of the line: it may hold spaces */
            load(session, after_words(whole, 2), a ? a : "");
            printf("load %d\n", session->current);
            continue;
        } else if (strcmp(command, "use") == 0) {
            int k = a ? atoi(a) : 0;
            session->current = k >= 0 && k < session->n_fmus ? k : session->current;
            printf("use %d\n", session->current);
            continue;
        } else if (strcmp(command, "new") == 0 || strcmp(command, "cycles") == 0) {
            int cycles = strcmp(command, "cycles") == 0;
            long n = cycles ? strtol(a, NULL, 10) : 1, before = rss_kb();
            const char *name = cycles ? b : a, *guid = cycles ? d : b;
            const char *location = after_words(whole, cycles ? 4 : 3); /* may hold spaces */
            if (!name || !guid) {
                printf("%s usage\n", command);
                continue;
            }
            for (long i = 0; i < n; ++i) {
                if (c)
                    fmi.free_instance(c);
                c = fmi.instantiate(name, 1, guid, location, &callbacks, 0, 0);
                if (cycles && c) {
                    fmi.free_instance(c);
                    c = NULL;
                }
            }
            if (cycles)
                printf("cycles ok %ld %ld messages=%d\n", before, rss_kb(), failure_messages);
            else
                printf("new %s messages=%d\n", c ? "ok" : "null", failure_messages);
            continue;
        } else if (strcmp(command, "case") == 0) {
            printf("case %s\n", a ? a : "");
            continue;
        } else if (strcmp(command, "libpython") == 0) {
            printf("libpython %s\n", a && open_global(a) ? "ok" : "failed");
            continue;
        } else if (strcmp(command, "pystart") == 0) {
            printf("pystart %s\n", start_python(a) == 0 ? "ok" : "failed");
            continue;
        } else if (strcmp(command, "rss") == 0) {
            printf("rss %ld\n", rss_kb());
            continue;
        } else if (!c) {
            printf("%s noinstance\n", command);
            continue;
        } else if (strcmp(command, "free") == 0) {
            fmi.free_instance(c);
            c = NULL;
            memset(states, 0, sizeof states); /* states outlive the instance in the FMU; not reused */
            printf("free ok\n");
            continue;
        } else if (strcmp(command, "drop") == 0) { /* freed, but the handle stays current */
            fmi.free_instance(c);
            printf("drop ok\n");
            continue;
        } else if (strcmp(command, "forge") == 0) {
            c = forged;
            printf("forge ok\n");
            continue;
        } else if (strcmp(command, "setup") == 0) {
            int stop_defined = b && strcmp(b, "-") != 0;
            s = fmi.setup(c, 0, 0.0, a ? strtod(a, NULL) : 0.0, stop_defined, stop_defined ? strtod(b, NULL) : 0.0);
        } else if (strcmp(command, "enter") == 0) {
            s = fmi.enter(c);
        } else if (strcmp(command, "exit") == 0) {
            s = fmi.exit(c);
        } else if (strcmp(command, "terminate") == 0) {
            s = fmi.terminate(c);
        } else if (strcmp(command, "reset") == 0) {
            s = fmi.reset(c);
        } else if (strcmp(command, "step") == 0) {
            s = fmi.step(c, a ? strtod(a, NULL) : 0.0, b ? strtod(b, NULL) : 0.0, 0);
        } else if (strcmp(command, "setr") == 0 || strcmp(command, "seti") == 0) {
            unsigned vr = (unsigned)strtoul(a ? a : "0", NULL, 10);
            if (command[3] == 'r') {
                double x = b ? strtod(b, NULL) : 0.0;
                s = fmi.set_real(c, &vr, 1, &x);
            } else {
                int x = (int)strtol(b ? b : "0", NULL, 10);
                s = fmi.set_integer(c, &vr, 1, &x);
            }
        } else if (strcmp(command, "getr") == 0) {
            unsigned vr = (unsigned)strtoul(a ? a : "0", NULL, 10);
            double x = 0.0;
            s = fmi.get_real(c, &vr, 1, &x);
            snprintf(extra, sizeof extra, " %.17g", x);
        } else if (strcmp(command, "geti") == 0) {
            unsigned vr = (unsigned)strtoul(a ? a : "0", NULL, 10);
            int x = 0;
            s = fmi.get_integer(c, &vr, 1, &x);
            snprintf(extra, sizeof extra, " %d", x);
        } else if (strcmp(command, "get") == 0) {
            s = fmi.get_state(c, &states[slot_of(a)]);
        } else if (strcmp(command, "set") == 0) {
            s = fmi.set_state(c, states[slot_of(a)]);
        } else if (strcmp(command, "release") == 0) {
            s = fmi.free_state(c, &states[slot_of(a)]);
        } else if (strcmp(command, "save") == 0) {
            size_t size = 0;
            s = fmi.state_size(c, states[slot_of(a)], &size);
            char *bytes = s <= 1 ? malloc(size ? size : 1) : NULL;
            if (bytes)
                s = fmi.serialize(c, states[slot_of(a)], bytes, size);
            printf("save %s messages=%d ", status_name(s), failure_messages);
            for (size_t i = 0; bytes && s <= 1 && i < size; ++i)
                printf("%02x", (unsigned char)bytes[i]);
            printf("\n");
            free(bytes);
            continue;
        } else if (strcmp(command, "restore") == 0) {
            size_t n = b ? strlen(b) / 2 : 0;
            char *bytes = malloc(n ? n : 1);
            for (size_t i = 0; i < n; ++i) {
                unsigned byte = 0;
                sscanf(b + 2 * i, "%2x", &byte);
                bytes[i] = (char)byte;
            }
            int slot = slot_of(a);
            if (states[slot])
                fmi.free_state(c, &states[slot]);
            s = fmi.deserialize(c, bytes, n, &states[slot]);
            free(bytes);
        } else {
            printf("%s unknown\n", command);
            continue;
        }
        printf("%s %s messages=%d%s\n", command, status_name(s), failure_messages, extra);
    }
    for (session->current = 0; session->current < session->n_fmus; ++session->current)
        if (c && c != (Component)forged)
            fmi.free_instance(c);
    free(line);
    free(whole);
#undef printf
#undef failure_messages
#undef states
#undef c
}

static pthread_barrier_t start_together;

static void *run_thread(void *session)
{
    pthread_barrier_wait(&start_together);
    run_session(session);
    return NULL;
}

int main(int argc, char **argv)
{
    if (python_in_process()) {
        printf("host: Python is already in this process; the test needs a host without it\n");
        return 3;
    }
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (argc < 2) {
        Session session = {.in = stdin, .out = stdout};
        run_session(&session);
        return 0;
    }
    int first = 1;
    if (strcmp(argv[1], "--before") == 0 && argc > 2) {
        char name[PATH_MAX];
        snprintf(name, sizeof name, "%s.out", argv[2]);
        Session before = {.in = fopen(argv[2], "r"), .out = fopen(name, "w")};
        if (!before.in || !before.out) {
            printf("host: cannot open %s or %s\n", argv[2], name);
            return 2;
        }
        run_session(&before);
        fclose(before.in);
        fclose(before.out);
        first = 3;
    }
    int n = argc - first;
    if (n < 1)
        return 0;
    Session *sessions = calloc((size_t)n, sizeof *sessions);
    pthread_t *threads = calloc((size_t)n, sizeof *threads);
    if (!sessions || !threads)
        return 2;
    char name[PATH_MAX];
    for (int i = 0; i < n; ++i) {
        snprintf(name, sizeof name, "%s.out", argv[i + first]);
        sessions[i].in = fopen(argv[i + first], "r");
        sessions[i].out = fopen(name, "w");
        if (!sessions[i].in || !sessions[i].out) {
            printf("host: cannot open %s or %s\n", argv[i + first], name);
            return 2;
        }
        setvbuf(sessions[i].out, NULL, _IOLBF, 0);
    }
    pthread_barrier_init(&start_together, NULL, (unsigned)n);
    for (int i = 0; i < n; ++i)
        if (pthread_create(&threads[i], NULL, run_thread, &sessions[i]) != 0)
            return 2;
    for (int i = 0; i < n; ++i) {
        pthread_join(threads[i], NULL);
        fclose(sessions[i].in);
        fclose(sessions[i].out);
    }
    return 0;
}
