/*
 * Native FMI 2.0 co-simulation layer in front of pythonfmu's binary.
 *
 * build_fmus.py (through fmu_src/native_layer.py) compiles this file into
 * binaries/linux64/<id>.so of every FMU and renames pythonfmu's own binary to
 * binaries/linux64/<id>_pythonfmu.so. The layer solves three problems:
 *
 * 1. Hosts without Python. pythonfmu's binary leaves the Python C API
 *    undefined (_Py_NoneStruct, Py_Initialize, ...), so a plain C host cannot
 *    load it. Before loading it, the layer makes the Python symbols global:
 *    when the process has none yet, python_runtime.c finds a CPython on the
 *    host (any supported version; nothing of the build machine is recorded)
 *    and dlopens its libpython with RTLD_GLOBAL. When the process already
 *    runs Python (fmpy), nothing is loaded, so no second interpreter appears;
 *    pythonfmu calls Py_Initialize only when Py_IsInitialized() says no.
 *
 * 2. fmi2Error. pythonfmu only returns OK, Discard (do_step returned False)
 *    or Fatal (a Python exception). A slave reports a user error by logging a
 *    message with status fmi2Error and returning normally; the layer hands
 *    pythonfmu its own logger callback, sees that message, returns fmi2Error
 *    for the call and keeps the instance in an error state until fmi2Reset.
 *
 * 3. Misuse. pythonfmu trusts its caller. The layer checks first: the GUID
 *    against the build's, the resource location (every file URI form FMI 2.0
 *    allows, decoded, with resources/, slavemodule.txt and the slave module
 *    present; fmi2_checks.c), that pythonfmu's binary is complete, the FMI 2.0
 *    call sequence (one table, fmi2_lifecycle.c), the communication point of
 *    fmi2DoStep against the instance's time and a finite start time. FMU
 *    states carry the instance's place in the state machine and its time, in
 *    a header line of their serialized form.
 *
 * 4. Speed. pythonfmu answers each fmi2SetReal, fmi2GetReal and fmi2DoStep
 *    with a Python method looked up by name on argument lists built for the
 *    call. For a servo-cosim slave the layer keeps the Real inputs the host
 *    sets and the Real outputs it reads in C, and fmi2DoStep makes one Python
 *    call, the slave's do_step (hot_path.c). What pythonfmu keeps of a step
 *    (the last successful time, "wants to terminate") is kept here for it.
 *
 * Everything else is forwarded unchanged, so values are bit-for-bit those of
 * pythonfmu. The FMI requires that one instance is never called from two
 * threads at a time, so the per-instance state needs no lock; the one-time
 * loading of the libraries is guarded by pthread_once, and the start of
 * Python, which concerns every FMU in the process, by the lock all
 * servo-cosim FMUs share (process_shared.h; see "Starting Python" below).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>

#include "code_identity.h"
#include "fmi2_abi.h"
#include "fmi2_checks.h"
#include "fmi2_lifecycle.h"
#include "host_log.h"
#include "hot_path.h"
#include "process_shared.h"
#include "python_runtime.h"
#include "resource_uri.h"

#ifndef LAYER_GUID
#define LAYER_GUID "" /* the GUID of the build this binary belongs to ("": not checked) */
#endif
#ifndef LAYER_CODE_DIGEST
#define LAYER_CODE_DIGEST "" /* the digest of the build's Python sources (code_identity.h; "": unknown) */
#endif

#define INNER_SUFFIX "_pythonfmu.so"

/* ================================================================================================
 * The forwarded API: one pointer per exported function, typed from the prototypes in fmi2_abi.h.
 * ============================================================================================== */
#define FMI2_FUNCTIONS(X)                                                                        \
    X(GetTypesPlatform) X(GetVersion) X(SetDebugLogging) X(Instantiate) X(FreeInstance)          \
    X(SetupExperiment) X(EnterInitializationMode) X(ExitInitializationMode) X(Terminate)         \
    X(Reset) X(GetReal) X(GetInteger) X(GetBoolean) X(GetString) X(SetReal) X(SetInteger)        \
    X(SetBoolean) X(SetString) X(GetFMUstate) X(SetFMUstate) X(FreeFMUstate)                     \
    X(SerializedFMUstateSize) X(SerializeFMUstate) X(DeSerializeFMUstate)                        \
    X(GetDirectionalDerivative) X(SetRealInputDerivatives) X(GetRealOutputDerivatives)           \
    X(DoStep) X(CancelStep) X(GetStatus) X(GetRealStatus) X(GetIntegerStatus)                    \
    X(GetBooleanStatus) X(GetStringStatus)

typedef struct {
#define DECLARE_POINTER(name) __typeof__(fmi2##name) *name;
    FMI2_FUNCTIONS(DECLARE_POINTER)
#undef DECLARE_POINTER
} InnerApi;

/* Process-wide state: where the layer lives, and pythonfmu's functions once loaded. */
static struct {
    char layer_path[PATH_MAX];  /* absolute path of this library */
    char model_identifier[256]; /* its file name without ".so" */
    InnerApi api;
    void (*finalize_python)(void); /* pythonfmu's finalizePythonInterpreter */
    int loaded;                 /* api is usable */
    char problem[4096];         /* why loading failed (when !loaded) */
} runtime;

static pthread_once_t runtime_once = PTHREAD_ONCE_INIT;

/*
 * Remember this library's absolute path at load time: dladdr reports the name
 * the host passed to dlopen, which may be relative to a working directory the
 * host changes later.
 */
__attribute__((constructor)) static void remember_own_path(void)
{
    Dl_info info;
    if (!dladdr((void *)&remember_own_path, &info) || !info.dli_fname)
        return;
    if (!realpath(info.dli_fname, runtime.layer_path))
        snprintf(runtime.layer_path, sizeof runtime.layer_path, "%s", info.dli_fname);
    const char *slash = strrchr(runtime.layer_path, '/');
    snprintf(runtime.model_identifier, sizeof runtime.model_identifier, "%s",
             slash ? slash + 1 : runtime.layer_path);
    char *dot = strstr(runtime.model_identifier, ".so");
    if (dot)
        *dot = '\0';
}

/*
 * At process exit pythonfmu destroys its static interpreter handle (a C++
 * static) before its own ELF destructor, finalizePythonInterpreter, resets
 * that handle again: a read of freed memory, and in a C host the interpreter
 * is finalized in between. Calling finalizePythonInterpreter first, from an
 * exit handler registered after pythonfmu's statics (so it runs before their
 * destructors), finalizes Python in order and leaves an empty handle behind.
 * The layer is linked with -z nodelete, so this handler runs at exit, never
 * when a host unloads the layer.
 */
static void release_python_at_exit(void)
{
    runtime.finalize_python();
}

/* Load libpython when needed, then pythonfmu's binary next to this library, and resolve its API. */
static void load_runtime(void)
{
    if (!runtime.layer_path[0]) {
        snprintf(runtime.problem, sizeof runtime.problem,
                 "servo-cosim FMI layer: cannot find its own file (dladdr failed), so it cannot locate "
                 "pythonfmu's binary; rebuild the FMU with `python build_fmus.py`");
        return;
    }
    if (python_runtime_ensure(runtime.model_identifier, runtime.problem, sizeof runtime.problem) != 0)
        return;

    char inner_path[PATH_MAX + 32];
    size_t stem = strlen(runtime.layer_path);
    if (stem > 3 && strcmp(runtime.layer_path + stem - 3, ".so") == 0)
        stem -= 3;
    snprintf(inner_path, sizeof inner_path, "%.*s%s", (int)stem, runtime.layer_path, INNER_SUFFIX);

    /* dlopen maps a truncated library too; its first page past the end is then a SIGBUS */
    char damage[1024];
    if (library_is_complete(inner_path, damage, sizeof damage) != 0) {
        snprintf(runtime.problem, sizeof runtime.problem,
                 "%s: pythonfmu's binary is damaged (%s); extract the FMU again or rebuild it with "
                 "`python build_fmus.py`", runtime.model_identifier, damage);
        return;
    }
    /* LOCAL: two FMUs each bring a copy of pythonfmu's binary with the same symbols.
     * NODELETE: it runs a thread that owns the interpreter it may have started. */
    void *inner = dlopen(inner_path, RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE);
    if (!inner) {
        snprintf(runtime.problem, sizeof runtime.problem,
                 "%s: cannot load pythonfmu's binary %s (%s); the FMU is incomplete or damaged, "
                 "rebuild it with `python build_fmus.py`",
                 runtime.model_identifier, inner_path, dlerror());
        return;
    }
#define RESOLVE(name)                                                                              \
    if (!(runtime.api.name = (__typeof__(fmi2##name) *)dlsym(inner, "fmi2" #name))) {               \
        snprintf(runtime.problem, sizeof runtime.problem,                                         \
                 "%s: pythonfmu's binary %s has no function fmi2" #name                            \
                 "; rebuild the FMU with `python build_fmus.py`",                                  \
                 runtime.model_identifier, inner_path);                                           \
        return;                                                                                    \
    }
    FMI2_FUNCTIONS(RESOLVE)
#undef RESOLVE
    runtime.finalize_python = (void (*)(void))dlsym(inner, "finalizePythonInterpreter");
    if (runtime.finalize_python)
        atexit(release_python_at_exit);
    runtime.loaded = 1;
}

/* ================================================================================================
 * Starting Python: once per process, whichever FMU and thread come first
 * ============================================================================================== */
/*
 * Two things start Python: python_runtime.c names its home (Py_SetPythonHome)
 * while no interpreter runs, and pythonfmu's first fmi2Instantiate of each
 * FMU binary starts the interpreter (its PyState calls Py_Initialize when
 * Py_IsInitialized() says no), under a lock of that binary only. Two
 * different FMUs doing either at once on two threads initialize Python twice
 * or move its home while it starts, and the host crashes. So, until Python
 * runs, both happen under the lock of ProcessShared, which every servo-cosim
 * FMU of the process shares. Once Python runs (started here, by the host, or
 * by another FMU), pythonfmu's PyState starts nothing and no lock is taken.
 */
static int python_initialized(void)
{
    int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    return is_initialized && is_initialized();
}

/* Does this thread hold the GIL (then Python runs, and no start can be under way)? */
static int holds_gil(void)
{
    int (*check)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Check");
    return python_initialized() && check && check();
}

/*
 * Take the shared lock unless Python is known to run; returns whether it was
 * taken. A thread that holds the GIL never waits for it: the holder of the
 * lock may be waiting for the GIL inside pythonfmu.
 */
static int lock_python_start(void)
{
    ProcessShared *shared = process_shared();
    if (__atomic_load_n(&shared->python_ready, __ATOMIC_ACQUIRE) || holds_gil())
        return 0;
    pthread_mutex_lock(&shared->lock);
    return 1;
}

static void unlock_python_start(int locked)
{
    if (!locked)
        return;
    ProcessShared *shared = process_shared();
    if (python_initialized()) /* complete: pythonfmu's PyState returns when Python has started */
        __atomic_store_n(&shared->python_ready, 1, __ATOMIC_RELEASE);
    pthread_mutex_unlock(&shared->lock);
}

static void load_runtime_locked(void)
{
    int locked = lock_python_start();
    load_runtime();
    unlock_python_start(locked);
}

static int ensure_runtime(void)
{
    pthread_once(&runtime_once, load_runtime_locked);
    return runtime.loaded;
}

/* ================================================================================================
 * Instances
 * ============================================================================================== */
typedef struct Instance {
    struct Instance *next_issued;   /* the next instance in its bucket of the issued handles */
    fmi2Component inner;            /* pythonfmu's instance */
    fmi2CallbackFunctions host;     /* a copy of the host's callbacks */
    fmi2CallbackFunctions to_inner; /* given to pythonfmu, which keeps the pointer: lives here */
    char *name;
    char *folder;                   /* the decoded resources folder */
    HostLogFilter log;              /* the host's loggingOn / fmi2SetDebugLogging */
    fmi2Status worst;               /* worst status pythonfmu logged during the current call */
    LifecycleState state;           /* where the instance is in the FMI 2.0 state machine */
    LifecycleState state_before_error; /* the state an fmi2Error interrupted (what a saved state records) */
    double time;                    /* the instance's time: the next doStep starts here */
    char first_error[512];          /* the message that put the instance in Error or Fatal */
    HotPath *hot;                   /* the slave's hot path (hot_path.h), NULL: every call forwarded */
    /* pythonfmu's record of the steps, kept here because hot steps bypass it: its
     * fmi2GetRealStatus(fmi2LastSuccessfulTime) and fmi2GetBooleanStatus(fmi2Terminated) */
    double last_successful_time;    /* NaN before the first step, as in pythonfmu */
    int wants_to_terminate;         /* a step returned fmi2Discard */
    int stepped_here;               /* a hot step ran: the two above answer for pythonfmu */
} Instance;

/* Pass finished text to the host as "%s", so a '%' in a message is never read as a conversion. */
static void to_host(const Instance *in, fmi2Status status, const char *category, const char *text)
{
    if (!category)
        category = "";
    if (in->host.logger && host_log_wants(&in->log, status, category))
        in->host.logger(in->host.componentEnvironment, in->name, status, category, "%s", text);
}

static void remember_failure(Instance *in, const char *text)
{
    if (!in->first_error[0])
        snprintf(in->first_error, sizeof in->first_error, "%s", text);
}

/* A message of the layer itself, formatted here. */
__attribute__((format(printf, 3, 4))) static void layer_log(Instance *in, fmi2Status status,
                                                            const char *format, ...)
{
    char text[2048];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    if (host_log_is_failure(status))
        remember_failure(in, text);
    to_host(in, status, host_log_category(status), text);
}

/*
 * The logger pythonfmu calls; `environment` is our Instance. pythonfmu passes
 * the finished message text in the format position with no arguments (a
 * Python message is not a format), so the text is used as it is: formatting
 * it with vsnprintf would read arguments that do not exist whenever the
 * message contains '%'.
 */
static void from_inner(fmi2ComponentEnvironment environment, fmi2String instanceName, fmi2Status status,
                       fmi2String category, fmi2String message, ...)
{
    (void)instanceName; /* the same as in->name */
    Instance *in = environment;
    if (!in)
        return;
    if (!message)
        message = "";
    if (host_log_is_failure(status)) {
        if (!host_log_is_failure(in->worst) || status > in->worst)
            in->worst = status;
        remember_failure(in, message);
    }
    to_host(in, status, category, message);
}

/* Enter the state a call led to; an fmi2Error remembers the state it interrupted. */
static void enter_state(Instance *in, LifecycleState next)
{
    if (next == STATE_ERROR && in->state != STATE_ERROR && in->state != STATE_FATAL)
        in->state_before_error = in->state;
    if (next != STATE_ERROR && next != STATE_FATAL)
        in->first_error[0] = '\0';
    in->state = next;
}

/* ================================================================================================
 * The handles this FMU issued: a host's fmi2Component is checked before it is read
 * ============================================================================================== */
/*
 * A host may pass a handle it freed, freed twice, or never got from this FMU
 * (another FMU's, garbage). FMI 2.0 leaves that undefined; reading such a
 * handle as an Instance crashes the host. Every call therefore looks its
 * handle up first: among the live instances (a hash set of the pointers, which
 * are never read for the lookup), then among the last FREED_KEPT freed ones,
 * whose memory is kept (the name and callbacks only) so that the call can be
 * refused with a message through the host's logger and no new instance can
 * take the address meanwhile. Older freed handles and foreign ones are
 * unknown: refused, with the message on stderr (no logger is known for them).
 */
#define ISSUED_BUCKETS 1024 /* a power of 2 */
#define FREED_KEPT 64

static pthread_mutex_t handles_lock = PTHREAD_MUTEX_INITIALIZER;
static Instance *issued[ISSUED_BUCKETS];
static Instance *freed[FREED_KEPT]; /* a ring, oldest first after freed_next */
static size_t freed_next;

static Instance **bucket_of(const void *handle)
{
    uintptr_t key = (uintptr_t)handle >> 4; /* calloc'ed: the low bits are always 0 */
    return &issued[(key * 0x9E3779B97F4A7C15ull) >> 54 & (ISSUED_BUCKETS - 1)];
}

static void issue(Instance *in)
{
    pthread_mutex_lock(&handles_lock);
    Instance **bucket = bucket_of(in);
    in->next_issued = *bucket;
    *bucket = in;
    pthread_mutex_unlock(&handles_lock);
}

typedef enum { HANDLE_LIVE, HANDLE_FREED, HANDLE_UNKNOWN } HandleKind;

/* What is left of a freed instance for the message: its name and the host's logger. */
typedef struct {
    char name[256];
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
} Remains;

/* Is `handle` a live instance of this FMU (the check of every call)? */
static int is_live(const void *handle)
{
    int live = 0;
    pthread_mutex_lock(&handles_lock);
    for (const Instance *in = *bucket_of(handle); in && !live; in = in->next_issued)
        live = in == handle;
    pthread_mutex_unlock(&handles_lock);
    return live;
}

/* Is `handle` live, freed (then *remains is filled in, under the lock: a free may evict it), or unknown? */
static HandleKind kind_of(const void *handle, Remains *remains)
{
    HandleKind kind = HANDLE_UNKNOWN;
    pthread_mutex_lock(&handles_lock);
    for (const Instance *in = *bucket_of(handle); in && kind == HANDLE_UNKNOWN; in = in->next_issued)
        if (in == handle)
            kind = HANDLE_LIVE;
    for (size_t i = 0; i < FREED_KEPT && kind == HANDLE_UNKNOWN; ++i) {
        if (freed[i] && freed[i] == handle) {
            kind = HANDLE_FREED;
            snprintf(remains->name, sizeof remains->name, "%s", freed[i]->name ? freed[i]->name : "");
            remains->logger = freed[i]->host.logger;
            remains->environment = freed[i]->host.componentEnvironment;
        }
    }
    pthread_mutex_unlock(&handles_lock);
    return kind;
}

/* Take a live handle out of the issued ones; it joins the kept freed ones, the oldest of which is returned. */
static Instance *retire(Instance *in)
{
    pthread_mutex_lock(&handles_lock);
    for (Instance **at = bucket_of(in); *at; at = &(*at)->next_issued) {
        if (*at == in) {
            *at = in->next_issued;
            break;
        }
    }
    Instance *oldest = freed[freed_next];
    freed[freed_next] = in;
    freed_next = (freed_next + 1) % FREED_KEPT;
    pthread_mutex_unlock(&handles_lock);
    return oldest;
}

/*
 * The message for a call with a handle that is not live (the slow path of
 * refused_stray). A freed instance's name and logger are still known (it is
 * among the last FREED_KEPT freed); the host's logger is called after its
 * instance was freed only because the host itself went on using the instance.
 * Returns 0 when the handle turned live meanwhile, else 1.
 */
static int refuse_stray(const void *handle, const char *call)
{
    Remains remains;
    HandleKind kind = kind_of(handle, &remains);
    char text[1024];
    if (kind == HANDLE_LIVE)
        return 0;
    if (kind == HANDLE_FREED) {
        snprintf(text, sizeof text, "%s: %s: the instance '%s' was freed with fmi2FreeInstance already; "
                 "its handle is no longer valid and nothing was done (instantiate again)",
                 runtime.model_identifier, call, remains.name);
        if (remains.logger)
            remains.logger(remains.environment, remains.name, fmi2Error, "logStatusError", "%s", text);
        return 1;
    }
    snprintf(text, sizeof text, "%s: %s was given the handle %p, which this FMU did not issue (from another "
             "FMU, freed long ago, or not a handle); nothing was done: pass the fmi2Component that this FMU's "
             "fmi2Instantiate returned", runtime.model_identifier, call, handle);
    fprintf(stderr, "%s\n", text);
    return 1;
}

/* Refuse (1, with the message) a call whose handle is not a live instance of this FMU; 0 for a live one. */
static int refused_stray(const void *handle, const char *call)
{
    return is_live(handle) ? 0 : refuse_stray(handle, call);
}

/*
 * The gate in front of every forwarded call. Returns 1 when the call must not
 * reach pythonfmu (its status is in *status): no instance, a fatal instance,
 * or a call the FMI 2.0 state machine does not allow in the current state
 * (fmi2Error with a message naming the call and the state; the instance then
 * is in the error state). Otherwise starts collecting the statuses pythonfmu
 * logs during the call.
 */
static int refuse(Instance *in, LifecycleCall call, fmi2Status *status)
{
    char why[1024];
    if (!in) {
        *status = fmi2Error; /* nobody to log to */
        return 1;
    }
    if (refused_stray(in, lifecycle_call_name(call))) {
        *status = fmi2Error;
        return 1;
    }
    if (in->state == STATE_FATAL && call != CALL_FreeInstance) {
        layer_log(in, fmi2Fatal, "%s refused: this instance stopped with a fatal error (%s); only "
                  "fmi2FreeInstance may be called", lifecycle_call_name(call),
                  in->first_error[0] ? in->first_error : "no message");
        *status = fmi2Fatal;
        return 1;
    }
    if (lifecycle_refusal(call, in->state, why, sizeof why)) {
        if (in->state == STATE_ERROR)
            layer_log(in, fmi2Error, "%s (the error: %s)", why, in->first_error[0] ? in->first_error : "no message");
        else
            layer_log(in, fmi2Error, "%s", why);
        enter_state(in, STATE_ERROR);
        *status = fmi2Error;
        return 1;
    }
    in->worst = fmi2OK;
    return 0;
}

/* A refusal of the layer's own checks (an argument, not the call order): fmi2Error with the reason. */
__attribute__((format(printf, 2, 3))) static fmi2Status refuse_argument(Instance *in, const char *format, ...)
{
    char text[2048];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    layer_log(in, fmi2Error, "%s", text);
    enter_state(in, STATE_ERROR);
    return fmi2Error;
}

/*
 * The status of a forwarded call: pythonfmu's, raised to fmi2Error when the
 * slave logged an error (or worse) during the call. A logged message never
 * turns a call into fmi2Fatal; only pythonfmu's own fmi2Fatal (a Python
 * exception) does. The instance's state follows the state machine.
 */
static fmi2Status finish(Instance *in, LifecycleCall call, fmi2Status result)
{
    if (host_log_is_failure(in->worst) && !host_log_is_failure(result))
        result = fmi2Error;
    if (result == fmi2Fatal)
        remember_failure(in, "pythonfmu returned fmi2Fatal");
    else if (result == fmi2Error)
        remember_failure(in, "pythonfmu returned fmi2Error");
    enter_state(in, lifecycle_after(call, in->state, result));
    return result;
}

/* A Python exception the layer met on pythonfmu's behalf: logged as pythonfmu logs it (no category). */
static fmi2Status inner_fatal(Instance *in, LifecycleCall call, const char *text)
{
    from_inner(in, in->name, fmi2Fatal, NULL, text);
    return finish(in, call, fmi2Fatal);
}

/* Does `call` only read the slave's values (so the values kept in C stay right)? */
static int reads_only(LifecycleCall call)
{
    return call == CALL_GetReal || call == CALL_GetInteger || call == CALL_GetBoolean || call == CALL_GetString;
}

/*
 * Before a call reaches pythonfmu: the hot path writes the inputs it keeps
 * into the slave, and forgets its values unless the call only reads. Returns
 * 1 when the call may go on; 0 when Python raised (*status: fmi2Fatal).
 */
static int ready_for_inner(Instance *in, LifecycleCall call, fmi2Status *status)
{
    char fatal[2048];
    if (!in->hot || hot_path_sync(in->hot, reads_only(call), fatal, sizeof fatal) == 0)
        return 1;
    *status = inner_fatal(in, call, fatal);
    return 0;
}

/* pythonfmu's record of a step that returned `result` (its fmi2DoStep's bookkeeping). */
static void record_step(Instance *in, double t, double h, fmi2Status result)
{
    if (result == fmi2OK) {
        in->last_successful_time = t + h;
    } else if (result == fmi2Discard) {
        in->last_successful_time = t;
        in->wants_to_terminate = 1;
    }
}

/* Everything an instance holds but its name and the host's callbacks. */
static void release_contents(Instance *in)
{
    hot_path_release(in->hot);
    in->hot = NULL;
    host_log_clear(&in->log);
    free(in->folder);
    in->folder = NULL;
}

static void free_instance(Instance *in)
{
    if (!in)
        return;
    release_contents(in);
    free(in->name);
    free(in);
}

/* Tell the host why fmi2Instantiate returns NULL, before an Instance exists. */
/* How this copy's Python code relates to its build, for a message. */
static const char *build_relation(const char *digest)
{
    if (!LAYER_CODE_DIGEST[0])
        return "";
    return strcmp(digest, LAYER_CODE_DIGEST) == 0 ? ", the build's code" : ", edited after the build";
}

/*
 * One code per slave module name in the process (code_identity.h): returns 0
 * when the instance in `folder` may import its module, else -1 with the
 * message in text. Refused rather than renamed: pythonfmu imports the module
 * by the name in slavemodule.txt and the layer's hot path finds the slave
 * class through it, so a second code under that name cannot be told apart
 * from the first by anything the process looks up.
 */
static int claim_code(const char *folder, char *text, size_t size)
{
    char module[256], digest[CODE_DIGEST_HEX + 1], other_digest[CODE_DIGEST_HEX + 1], other[PATH_MAX];
    char problem[PATH_MAX + 128];
    if (slave_module_name(folder, module, sizeof module) != 0)
        return 0; /* resource_folder found it; pythonfmu reports a file gone since */
    if (code_digest(folder, digest, problem, sizeof problem) != 0) {
        snprintf(text, size, "%s: fmi2Instantiate: %s; extract the FMU again", runtime.model_identifier, problem);
        return -1;
    }
    if (code_claim(module, digest, folder, other, sizeof other, other_digest) == 0)
        return 0;
    snprintf(text, size, "%s: fmi2Instantiate: the Python code in %s (digest %s%s) is not the code this process "
             "already runs under the same module name %s, from %s (digest %s%s); a process imports a module name "
             "once, so this instance would run the other code. An FMU's Python files were changed without a new "
             "build: rebuild the changed FMU with `python build_fmus.py` (a build gets a GUID and module names of "
             "its own), or run it in a process of its own", runtime.model_identifier, folder, digest,
             build_relation(digest), module, other, other_digest, build_relation(other_digest));
    return -1;
}

/*
 * pythonfmu inserts the resources folder at the front of sys.path at every
 * fmi2Instantiate and never takes it out, nor releases its string: a host
 * that instantiates 10 000 times has a sys.path of 10 000 entries, searched
 * by every later import, and the FMU's folder shadows the host's own modules.
 * The FMU's code is imported by then (its package keeps its own __path__), so
 * the entry pythonfmu inserted is removed and its string released.
 *
 * sys.path is replaced by a copy without the entry, never changed in place:
 * an import on another thread may be walking the list, and an entry taken
 * out of it in place would shift the rest under that walk, which then skips
 * one (a standard module, say: "No module named 'cmath'"). The first entry
 * with the folder's text is the one to take: pythonfmu put its own at the
 * front, and only another instantiation of the same folder puts one before it
 * (a string pythonfmu holds one reference to as well).
 */
static void forget_resources_on_sys_path(const char *folder)
{
    int (*gil_ensure)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    void (*gil_release)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "PyGILState_Release");
    void *(*sys_get)(const char *) = (void *(*)(const char *))dlsym(RTLD_DEFAULT, "PySys_GetObject");
    int (*sys_set)(const char *, void *) = (int (*)(const char *, void *))dlsym(RTLD_DEFAULT, "PySys_SetObject");
    long (*list_size)(void *) = (long (*)(void *))dlsym(RTLD_DEFAULT, "PyList_Size");
    void *(*list_item)(void *, long) = (void *(*)(void *, long))dlsym(RTLD_DEFAULT, "PyList_GetItem");
    void *(*list_slice)(void *, long, long) = (void *(*)(void *, long, long))dlsym(RTLD_DEFAULT, "PyList_GetSlice");
    const char *(*as_utf8)(void *) = (const char *(*)(void *))dlsym(RTLD_DEFAULT, "PyUnicode_AsUTF8");
    int (*delete_item)(void *, long) = (int (*)(void *, long))dlsym(RTLD_DEFAULT, "PySequence_DelItem");
    void (*decref)(void *) = (void (*)(void *))dlsym(RTLD_DEFAULT, "Py_DecRef");
    void (*clear_error)(void) = (void (*)(void))dlsym(RTLD_DEFAULT, "PyErr_Clear");
    if (!gil_ensure || !gil_release || !sys_get || !sys_set || !list_size || !list_item || !list_slice || !as_utf8
        || !delete_item || !decref || !clear_error)
        return;
    int gil = gil_ensure();
    void *path = sys_get("path"); /* borrowed */
    long n = path ? list_size(path) : -1; /* -1: not a list (a host's own object): left alone */
    long at = -1;
    for (long i = 0; i < n && at < 0; ++i) {
        const char *text = as_utf8(list_item(path, i)); /* NULL for an entry that is not a str */
        if (text && strcmp(text, folder) == 0)
            at = i;
        clear_error();
    }
    if (at >= 0) {
        void *entry = list_item(path, at); /* alive: pythonfmu's reference, whatever becomes of the list */
        void *copy = list_slice(path, 0, n);
        if (copy && delete_item(copy, at) == 0 && sys_set("path", copy) == 0)
            decref(entry); /* pythonfmu's; the old list drops its own when it goes */
        if (copy)
            decref(copy);
    }
    clear_error();
    gil_release(gil);
}

/* ================================================================================================
 * FMU states: pythonfmu's state plus where the instance was in the state machine and its time
 * ============================================================================================== */
typedef struct LayerState {
    struct LayerState *next; /* every live state of this FMU, so a foreign pointer is recognized */
    fmi2FMUstate inner;      /* pythonfmu's (a Python object) */
    LifecycleState state;
    double time;
} LayerState;

static pthread_mutex_t states_lock = PTHREAD_MUTEX_INITIALIZER;
static LayerState *live_states;

#define STATE_HEADER "servo-cosim layer state 1"

static int is_live_state(const LayerState *wanted)
{
    int found = 0;
    pthread_mutex_lock(&states_lock);
    for (const LayerState *s = live_states; s && !found; s = s->next)
        found = s == wanted;
    pthread_mutex_unlock(&states_lock);
    return found;
}

static LayerState *new_state(void)
{
    LayerState *s = calloc(1, sizeof *s);
    if (!s)
        return NULL;
    pthread_mutex_lock(&states_lock);
    s->next = live_states;
    live_states = s;
    pthread_mutex_unlock(&states_lock);
    return s;
}

static void drop_state(LayerState *gone)
{
    pthread_mutex_lock(&states_lock);
    for (LayerState **s = &live_states; *s; s = &(*s)->next) {
        if (*s == gone) {
            *s = gone->next;
            break;
        }
    }
    pthread_mutex_unlock(&states_lock);
    free(gone);
}

/* The header line a serialized state starts with; returns its length. */
static size_t state_header(const LayerState *s, char *text, size_t size)
{
    return (size_t)snprintf(text, size, STATE_HEADER " %d %a\n", (int)s->state, s->time);
}

/* Read a header into s; returns its length, or 0 with the reason in problem. */
static size_t read_state_header(const fmi2Byte *bytes, size_t size, LayerState *s, char *problem, size_t psize)
{
    const char *end = size ? memchr(bytes, '\n', size < 128 ? size : 128) : NULL;
    char line[128];
    size_t length = end ? (size_t)(end - bytes) : 0;
    if (!end || length < sizeof STATE_HEADER || memcmp(bytes, STATE_HEADER " ", sizeof STATE_HEADER) != 0) {
        snprintf(problem, psize, "the bytes are not a serialized state of this FMU (they do not begin "
                 "with '" STATE_HEADER "'); pass bytes written by fmi2SerializeFMUstate");
        return 0;
    }
    memcpy(line, bytes + sizeof STATE_HEADER, length - sizeof STATE_HEADER);
    line[length - sizeof STATE_HEADER] = '\0';
    for (char *p = line; *p; ++p) /* it may be quoted in a message: no control characters */
        if ((unsigned char)*p < 0x20 || (unsigned char)*p >= 0x7f)
            *p = '?';
    char *after;
    long state = strtol(line, &after, 10);
    double time = strtod(after, &after);
    int known = state == STATE_INSTANTIATED || state == STATE_INITIALIZATION_MODE || state == STATE_STEP_COMPLETE
                || state == STATE_STEP_FAILED || state == STATE_TERMINATED;
    if (!known || *after != '\0' || !isfinite(time)) {
        snprintf(problem, psize, "the serialized state's header '%.100s' is damaged: it needs one of the "
                 "states %d-%d and a finite time", line, STATE_INSTANTIATED, STATE_TERMINATED);
        return 0;
    }
    s->state = (LifecycleState)state;
    s->time = time;
    return length + 1;
}

/* ================================================================================================
 * The exported FMI 2.0 functions
 * ============================================================================================== */
const char *fmi2GetTypesPlatform(void)
{
    /* answered locally when the runtime cannot load, so a host can still inspect the FMU */
    return ensure_runtime() ? runtime.api.GetTypesPlatform() : "default";
}

const char *fmi2GetVersion(void)
{
    return ensure_runtime() ? runtime.api.GetVersion() : "2.0";
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    char text[4200], folder[PATH_MAX], problem[3000];
    if (!functions || !instanceName || !fmuGUID || !fmuResourceLocation) {
        snprintf(text, sizeof text, "%s: fmi2Instantiate needs an instance name, a GUID, a resource "
                 "location and the callback functions; one of them is NULL", runtime.model_identifier);
        host_log_instantiate_failed(functions, instanceName, text);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        snprintf(text, sizeof text, "%s is a co-simulation FMU: instantiate it with fmi2CoSimulation",
                 runtime.model_identifier);
        host_log_instantiate_failed(functions, instanceName, text);
        return NULL;
    }
    if (LAYER_GUID[0] && strcmp(fmuGUID, LAYER_GUID) != 0) {
        snprintf(text, sizeof text, "%s: fmi2Instantiate was given the GUID '%.200s', but this binary "
                 "belongs to the build with GUID '%s': the modelDescription.xml the host read is not the "
                 "one this binary was built with (edited, or from another build). Use the FMU as built, "
                 "or rebuild it with `python build_fmus.py`", runtime.model_identifier, fmuGUID, LAYER_GUID);
        host_log_instantiate_failed(functions, instanceName, text);
        return NULL;
    }
    if (!uri_is_utf8(instanceName)) {
        snprintf(text, sizeof text, "%s: the instance name is not valid UTF-8; pass a UTF-8 name",
                 runtime.model_identifier);
        host_log_instantiate_failed(functions, "", text);
        return NULL;
    }
    if (resource_folder(fmuResourceLocation, folder, sizeof folder, problem, sizeof problem) != 0) {
        snprintf(text, sizeof text, "%s: fmi2Instantiate: %s", runtime.model_identifier, problem);
        host_log_instantiate_failed(functions, instanceName, text);
        return NULL;
    }
    if (!ensure_runtime()) {
        host_log_instantiate_failed(functions, instanceName, runtime.problem);
        return NULL;
    }
    if (claim_code(folder, text, sizeof text) != 0) {
        host_log_instantiate_failed(functions, instanceName, text);
        return NULL;
    }

    Instance *in = calloc(1, sizeof *in);
    if (!in || !(in->name = strdup(instanceName)) || !(in->folder = strdup(folder))) {
        if (in)
            free(in->name);
        free(in);
        host_log_instantiate_failed(functions, instanceName, "fmi2Instantiate: out of memory");
        return NULL;
    }
    in->host = *functions;
    in->log.logging_on = loggingOn;
    in->state = STATE_INSTANTIATED;
    in->last_successful_time = NAN;
    /* pythonfmu logs with our logger and our Instance as environment. Its logging stays on
     * whatever the host asks: the error channel needs every message; to_host filters. */
    in->to_inner.logger = from_inner;
    in->to_inner.allocateMemory = functions->allocateMemory;
    in->to_inner.freeMemory = functions->freeMemory;
    in->to_inner.stepFinished = NULL; /* pythonfmu never runs asynchronously */
    in->to_inner.componentEnvironment = in;

    /* the decoded folder, which pythonfmu uses as it is (it only strips "file://" and decodes %20) */
    int locked = lock_python_start(); /* this may be the call that starts Python */
    in->inner = runtime.api.Instantiate(instanceName, fmuType, fmuGUID, folder, &in->to_inner, visible, fmi2True);
    unlock_python_start(locked);
    if (in->inner)
        in->hot = hot_path_bind(folder, runtime.model_identifier);
    forget_resources_on_sys_path(folder); /* inserted whether or not the slave then loads */
    if (!in->inner) {
        free_instance(in); /* pythonfmu has logged why */
        return NULL;
    }
    issue(in);
    return in;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *in = c;
    if (!in)
        return;
    if (refused_stray(in, "fmi2FreeInstance"))
        return;
    /* After fmi2Fatal pythonfmu has already released its Python objects; freeing its instance
     * would release them again (use after free). Its small C++ object is left behind instead. */
    hot_path_release(in->hot); /* first: pythonfmu's free may take Python down with it */
    in->hot = NULL;
    if (in->state != STATE_FATAL) {
        in->worst = fmi2OK;
        runtime.api.FreeInstance(in->inner);
    }
    release_contents(in); /* the name and callbacks stay for refused_stray */
    free_instance(retire(in));
}

/*
 * Handled here, not forwarded: pythonfmu must keep logging everything for the
 * error channel, and the host's choice is applied when messages are passed on.
 */
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_SetDebugLogging, &status))
        return status;
    if (nCategories > 0 && !categories)
        return refuse_argument(in, "fmi2SetDebugLogging: %zu categories announced but none given", nCategories);
    if (host_log_set(&in->log, loggingOn, nCategories, categories) != 0)
        return refuse_argument(in, "fmi2SetDebugLogging: out of memory");
    return fmi2OK;
}

/* The body of almost every forwarded function: gate, call pythonfmu, fold in the logged statuses. */
#define FORWARD(name, ...)                                                                         \
    do {                                                                                           \
        Instance *in = c;                                                                          \
        fmi2Status status_;                                                                        \
        if (refuse(in, CALL_##name, &status_) || !ready_for_inner(in, CALL_##name, &status_))      \
            return status_;                                                                        \
        return finish(in, CALL_##name, runtime.api.name(in->inner, ##__VA_ARGS__));                \
    } while (0)

/* A start or stop time the instance would keep: finite, and the stop not before the start. */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_SetupExperiment, &status) || !ready_for_inner(in, CALL_SetupExperiment, &status))
        return status;
    if (!isfinite(startTime))
        return refuse_argument(in, "fmi2SetupExperiment: the start time %g s is not finite; pass a "
                               "finite start time", startTime);
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))
        return refuse_argument(in, "fmi2SetupExperiment: the stop time %g s is %s; pass a finite stop time "
                               "not before the start time %g s (or stopTimeDefined = fmi2False)", stopTime,
                               isfinite(stopTime) ? "before the start time" : "not finite", startTime);
    status = finish(in, CALL_SetupExperiment, runtime.api.SetupExperiment(in->inner, toleranceDefined, tolerance,
                                                                         startTime, stopTimeDefined, stopTime));
    if (!host_log_is_failure(status))
        in->time = startTime;
    return status;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    FORWARD(EnterInitializationMode);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    FORWARD(ExitInitializationMode);
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    FORWARD(Terminate);
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_Reset, &status) || !ready_for_inner(in, CALL_Reset, &status))
        return status;
    fmi2Status result = runtime.api.Reset(in->inner);
    /* pythonfmu made a new slave (unless it failed fatally): it gets a hot path of its own */
    hot_path_release(in->hot);
    in->hot = result == fmi2Fatal ? NULL : hot_path_bind(in->folder, runtime.model_identifier);
    status = finish(in, CALL_Reset, result);
    if (!host_log_is_failure(status))
        in->time = 0.0;
    return status;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetReal, &status))
        return status;
    if (in->hot && hot_path_get_real(in->hot, vr, nvr, value))
        return finish(in, CALL_GetReal, fmi2OK);
    if (!ready_for_inner(in, CALL_GetReal, &status))
        return status;
    return finish(in, CALL_GetReal, runtime.api.GetReal(in->inner, vr, nvr, value));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    FORWARD(GetInteger, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    FORWARD(GetBoolean, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    FORWARD(GetString, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_SetReal, &status))
        return status;
    if (in->hot && hot_path_set_real(in->hot, vr, nvr, value))
        return finish(in, CALL_SetReal, fmi2OK);
    if (!ready_for_inner(in, CALL_SetReal, &status))
        return status;
    return finish(in, CALL_SetReal, runtime.api.SetReal(in->inner, vr, nvr, value));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    FORWARD(SetInteger, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    FORWARD(SetBoolean, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    FORWARD(SetString, vr, nvr, value);
}

/* A new state, or an earlier state of this FMU updated in place (FMI 2.0 allows both). */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetFMUstate, &status) || !ready_for_inner(in, CALL_GetFMUstate, &status))
        return status;
    if (!state)
        return refuse_argument(in, "fmi2GetFMUstate: the pointer for the state is NULL");
    LayerState *s = *state;
    if (s && !is_live_state(s))
        return refuse_argument(in, "fmi2GetFMUstate: *FMUstate is neither NULL nor a live state of this FMU; "
                               "pass NULL to get a new state");
    LayerState *fresh = s ? NULL : new_state();
    if (!s && !fresh)
        return refuse_argument(in, "fmi2GetFMUstate: out of memory");
    LayerState *target = s ? s : fresh;
    fmi2FMUstate previous = target->inner, taken = NULL;
    status = finish(in, CALL_GetFMUstate, runtime.api.GetFMUstate(in->inner, &taken));
    if (host_log_is_failure(status)) {
        if (fresh)
            drop_state(fresh);
        return status;
    }
    if (previous) /* pythonfmu would overwrite and leak it */
        runtime.api.FreeFMUstate(in->inner, &previous);
    target->inner = taken;
    target->state = in->state == STATE_ERROR ? in->state_before_error : in->state;
    target->time = in->time;
    *state = target;
    return status;
}

/* FMI 2.0 names restoring an earlier state as a way out of the error state, like fmi2Reset. */
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_SetFMUstate, &status) || !ready_for_inner(in, CALL_SetFMUstate, &status))
        return status;
    LayerState *s = state;
    if (!s || !is_live_state(s))
        return refuse_argument(in, "fmi2SetFMUstate: the state is not a live state of this FMU (NULL, freed, "
                               "or from another FMU); nothing was changed");
    status = finish(in, CALL_SetFMUstate, runtime.api.SetFMUstate(in->inner, s->inner));
    if (!host_log_is_failure(status)) {
        enter_state(in, s->state);
        in->time = s->time;
    }
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_FreeFMUstate, &status) || !ready_for_inner(in, CALL_FreeFMUstate, &status))
        return status;
    if (!state || !*state)
        return fmi2OK; /* FMI 2.0: a NULL state is ignored */
    LayerState *s = *state;
    if (!is_live_state(s))
        return refuse_argument(in, "fmi2FreeFMUstate: the state is not a live state of this FMU (freed "
                               "already, or from another FMU)");
    status = finish(in, CALL_FreeFMUstate, runtime.api.FreeFMUstate(in->inner, &s->inner));
    drop_state(s);
    *state = NULL;
    return status;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    Instance *in = c;
    fmi2Status status;
    char header[128];
    if (refuse(in, CALL_SerializedFMUstateSize, &status) || !ready_for_inner(in, CALL_SerializedFMUstateSize, &status))
        return status;
    LayerState *s = state;
    if (!size || !s || !is_live_state(s))
        return refuse_argument(in, "fmi2SerializedFMUstateSize: %s", !size ? "the pointer for the size is NULL"
                               : "the state is not a live state of this FMU");
    size_t inner_size = 0;
    status = finish(in, CALL_SerializedFMUstateSize, runtime.api.SerializedFMUstateSize(in->inner, s->inner,
                                                                                       &inner_size));
    if (!host_log_is_failure(status))
        *size = state_header(s, header, sizeof header) + inner_size;
    return status;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serialized[], size_t size)
{
    Instance *in = c;
    fmi2Status status;
    char header[128];
    if (refuse(in, CALL_SerializeFMUstate, &status) || !ready_for_inner(in, CALL_SerializeFMUstate, &status))
        return status;
    LayerState *s = state;
    if (!serialized || !s || !is_live_state(s))
        return refuse_argument(in, "fmi2SerializeFMUstate: %s", !serialized ? "the buffer is NULL"
                               : "the state is not a live state of this FMU");
    size_t inner_size = 0, length = state_header(s, header, sizeof header);
    status = finish(in, CALL_SerializeFMUstate, runtime.api.SerializedFMUstateSize(in->inner, s->inner,
                                                                                  &inner_size));
    if (host_log_is_failure(status))
        return status;
    if (size != length + inner_size) /* pythonfmu would copy `size` bytes, past the end of its own */
        return refuse_argument(in, "fmi2SerializeFMUstate: a buffer of %zu bytes for a state of %zu bytes; "
                               "pass the size fmi2SerializedFMUstateSize gives", size, length + inner_size);
    memcpy(serialized, header, length);
    in->worst = fmi2OK;
    return finish(in, CALL_SerializeFMUstate,
                  runtime.api.SerializeFMUstate(in->inner, s->inner, serialized + length, inner_size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *state)
{
    Instance *in = c;
    fmi2Status status;
    char problem[512];
    if (refuse(in, CALL_DeSerializeFMUstate, &status) || !ready_for_inner(in, CALL_DeSerializeFMUstate, &status))
        return status;
    if (!state || (!serialized && size))
        return refuse_argument(in, "fmi2DeSerializeFMUstate: the %s pointer is NULL", state ? "bytes'" : "state's");
    LayerState read = {0};
    size_t length = serialized ? read_state_header(serialized, size, &read, problem, sizeof problem) : 0;
    if (!length)
        return refuse_argument(in, "fmi2DeSerializeFMUstate: %s", serialized ? problem : "no bytes given");
    LayerState *s = new_state();
    if (!s)
        return refuse_argument(in, "fmi2DeSerializeFMUstate: out of memory");
    status = finish(in, CALL_DeSerializeFMUstate,
                    runtime.api.DeSerializeFMUstate(in->inner, serialized + length, size - length, &s->inner));
    if (host_log_is_failure(status)) {
        drop_state(s);
        return status;
    }
    s->state = read.state;
    s->time = read.time;
    *state = s;
    return status;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    FORWARD(GetDirectionalDerivative, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    FORWARD(SetRealInputDerivatives, vr, nvr, order, value);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    FORWARD(GetRealOutputDerivatives, vr, nvr, order, value);
}

/* The hot path's messages, into the layer's logger as pythonfmu's would arrive. */
static void from_hot_path(void *environment, fmi2Status status, const char *category, const char *message)
{
    Instance *in = environment;
    from_inner(in, in->name, status, category, message);
}

/*
 * fmi2DoStep on the hot path: the status pythonfmu's fmi2DoStep would return,
 * its messages passed on as pythonfmu passes them, its record of the step kept.
 */
static fmi2Status hot_step(Instance *in, double t, double h)
{
    char fatal[2048];
    HotStep step = hot_path_do_step(in->hot, t, h, from_hot_path, in, fatal, sizeof fatal);
    in->stepped_here = 1;
    if (step == HOT_STEP_RAISED) {
        from_inner(in, in->name, fmi2Fatal, NULL, fatal);
        return fmi2Fatal;
    }
    fmi2Status status = step == HOT_STEP_TRUE ? fmi2OK : fmi2Discard;
    record_step(in, t, h, status);
    return status;
}

/*
 * The communication point must be the instance's time: where the last step
 * ended (or the start time). A jump, a NaN, an infinity or a point before the
 * start would make the slave compute at one time and report another.
 * Rounding of a host's t + h is tolerated (1e-9 relative).
 */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_DoStep, &status))
        return status;
    double t = currentCommunicationPoint, tolerance = 1e-9 * fmax(1.0, fabs(in->time));
    if (!isfinite(t) || fabs(t - in->time) > tolerance)
        return refuse_argument(in, "fmi2DoStep: the communication point %.17g s is not the instance's time "
                               "%.17g s (the end of the last step, or the start time); step from there, or "
                               "restore a saved state with fmi2SetFMUstate", t, in->time);
    if (in->hot) {
        status = hot_step(in, t, communicationStepSize);
    } else {
        status = runtime.api.DoStep(in->inner, t, communicationStepSize, noSetFMUStatePriorToCurrentPoint);
        record_step(in, t, communicationStepSize, status);
    }
    status = finish(in, CALL_DoStep, status);
    if (status == fmi2OK || status == fmi2Warning)
        in->time = t + communicationStepSize;
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    FORWARD(CancelStep);
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    FORWARD(GetStatus, s, value);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetRealStatus, &status))
        return status;
    if (in->stepped_here && s == fmi2LastSuccessfulTime) { /* hot steps bypassed pythonfmu's record */
        *value = in->last_successful_time;
        return finish(in, CALL_GetRealStatus, fmi2OK);
    }
    if (!ready_for_inner(in, CALL_GetRealStatus, &status))
        return status;
    return finish(in, CALL_GetRealStatus, runtime.api.GetRealStatus(in->inner, s, value));
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    FORWARD(GetIntegerStatus, s, value);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetBooleanStatus, &status))
        return status;
    if (in->stepped_here && s == fmi2Terminated) { /* hot steps bypassed pythonfmu's record */
        *value = in->wants_to_terminate ? fmi2True : fmi2False;
        return finish(in, CALL_GetBooleanStatus, fmi2OK);
    }
    if (!ready_for_inner(in, CALL_GetBooleanStatus, &status))
        return status;
    return finish(in, CALL_GetBooleanStatus, runtime.api.GetBooleanStatus(in->inner, s, value));
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    FORWARD(GetStringStatus, s, value);
}
