/*
 * Native FMI 2.0 co-simulation layer in front of pythonfmu's binary.
 *
 * build_fmus.py (through fmu_src/native_layer.py) compiles this file into
 * binaries/linux64/<id>.so of every FMU and renames pythonfmu's own binary to
 * binaries/linux64/<id>_pythonfmu.so. The layer solves two problems:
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
 * Everything else is forwarded unchanged, so values are bit-for-bit those of
 * pythonfmu. The FMI requires that one instance is never called from two
 * threads at a time, so the per-instance state needs no lock; the one-time
 * loading of the libraries is guarded by pthread_once.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2_abi.h"
#include "python_runtime.h"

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

static int ensure_runtime(void)
{
    pthread_once(&runtime_once, load_runtime);
    return runtime.loaded;
}

/* ================================================================================================
 * Instances
 * ============================================================================================== */
typedef enum {
    ALIVE,  /* normal operation */
    FAILED, /* a call returned fmi2Error: only reads, fmi2Terminate, fmi2Reset, fmi2SetFMUstate, free */
    DEAD    /* pythonfmu returned fmi2Fatal: its instance is corrupt, only fmi2FreeInstance */
} InstanceState;

typedef struct {
    fmi2Component inner;            /* pythonfmu's instance */
    fmi2CallbackFunctions host;     /* a copy of the host's callbacks */
    fmi2CallbackFunctions to_inner; /* given to pythonfmu, which keeps the pointer: lives here */
    char *name;
    int logging_on;                 /* the host's loggingOn / fmi2SetDebugLogging */
    size_t n_categories;            /* 0: every category */
    char **categories;
    fmi2Status worst;               /* worst status pythonfmu logged during the current call */
    InstanceState state;
    char first_error[512];          /* the message that put the instance in FAILED or DEAD */
} Instance;

static const char *category_of(fmi2Status status)
{
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static int is_failure(fmi2Status status)
{
    return status == fmi2Error || status == fmi2Fatal;
}

/*
 * Does the host want this message? Error and Fatal always go through: FMI 2.0
 * defines both statuses as "the logger was called with the explanation", so a
 * host that switched debug logging off must still learn why a call failed.
 * Everything else follows loggingOn and the categories of fmi2SetDebugLogging.
 */
static int host_wants(const Instance *in, fmi2Status status, const char *category)
{
    if (is_failure(status))
        return 1;
    if (!in->logging_on)
        return 0;
    if (in->n_categories == 0)
        return 1;
    for (size_t i = 0; i < in->n_categories; ++i)
        if (strcmp(in->categories[i], category) == 0)
            return 1;
    return 0;
}

/* Pass finished text to the host as "%s", so a '%' in a message is never read as a conversion. */
static void to_host(const Instance *in, fmi2Status status, const char *category, const char *text)
{
    if (!category)
        category = "";
    if (in->host.logger && host_wants(in, status, category))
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
    to_host(in, status, category_of(status), text);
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
    if (is_failure(status)) {
        if (!is_failure(in->worst) || status > in->worst)
            in->worst = status;
        remember_failure(in, message);
    }
    to_host(in, status, category, message);
}

/* ---- the gate in front of every forwarded call ---- */
typedef enum {
    ANY_STATE,       /* reads and clean-up: allowed after fmi2Error */
    NOT_AFTER_ERROR  /* changes the instance: refused after fmi2Error until fmi2Reset */
} Gate;

/*
 * Returns 1 when the call must not reach pythonfmu (its status is in *status):
 * no instance, a dead instance, or a changing call on a failed instance.
 * Otherwise starts collecting the statuses pythonfmu logs during the call.
 */
static int refuse(Instance *in, const char *function, Gate gate, fmi2Status *status)
{
    if (!in) {
        *status = fmi2Error; /* nobody to log to */
        return 1;
    }
    if (in->state == DEAD) {
        layer_log(in, fmi2Fatal,
                  "%s refused: this instance stopped with a fatal error (%s); only fmi2FreeInstance "
                  "may be called", function, in->first_error[0] ? in->first_error : "no message");
        *status = fmi2Fatal;
        return 1;
    }
    if (in->state == FAILED && gate == NOT_AFTER_ERROR) {
        layer_log(in, fmi2Error,
                  "%s refused: this instance is in the error state after an earlier fmi2Error (%s); "
                  "call fmi2Reset (then set it up again) or fmi2FreeInstance",
                  function, in->first_error[0] ? in->first_error : "no message");
        *status = fmi2Error;
        return 1;
    }
    in->worst = fmi2OK;
    return 0;
}

/*
 * The status of a forwarded call: pythonfmu's, raised to fmi2Error when the
 * slave logged an error (or worse) during the call. A logged message never
 * turns a call into fmi2Fatal; only pythonfmu's own fmi2Fatal (a Python
 * exception) does. The instance state follows the result.
 */
static fmi2Status finish(Instance *in, fmi2Status result)
{
    if (is_failure(in->worst) && !is_failure(result))
        result = fmi2Error;
    if (result == fmi2Fatal) {
        in->state = DEAD;
        remember_failure(in, "pythonfmu returned fmi2Fatal");
    } else if (result == fmi2Error && in->state == ALIVE) {
        in->state = FAILED;
        remember_failure(in, "pythonfmu returned fmi2Error");
    }
    return result;
}

/* After fmi2Reset or a successful fmi2SetFMUstate the instance may go on. */
static void clear_failure(Instance *in, fmi2Status result)
{
    if (!is_failure(result) && in->state == FAILED) {
        in->state = ALIVE;
        in->first_error[0] = '\0';
    }
}

static void free_instance(Instance *in)
{
    for (size_t i = 0; i < in->n_categories; ++i)
        free(in->categories[i]);
    free(in->categories);
    free(in->name);
    free(in);
}

/* Tell the host why fmi2Instantiate returns NULL, before an Instance exists. */
static void instantiate_failed(const fmi2CallbackFunctions *functions, fmi2String instanceName,
                               const char *text)
{
    if (functions && functions->logger)
        functions->logger(functions->componentEnvironment, instanceName ? instanceName : "", fmi2Error,
                          "logStatusError", "%s", text);
    else
        fprintf(stderr, "%s\n", text);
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
    char text[4200];
    if (!functions || !instanceName || !fmuGUID || !fmuResourceLocation) {
        snprintf(text, sizeof text, "%s: fmi2Instantiate needs an instance name, a GUID, a resource "
                 "location and the callback functions; one of them is NULL", runtime.model_identifier);
        instantiate_failed(functions, instanceName, text);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        snprintf(text, sizeof text, "%s is a co-simulation FMU: instantiate it with fmi2CoSimulation",
                 runtime.model_identifier);
        instantiate_failed(functions, instanceName, text);
        return NULL;
    }
    if (!ensure_runtime()) {
        instantiate_failed(functions, instanceName, runtime.problem);
        return NULL;
    }

    Instance *in = calloc(1, sizeof *in);
    if (!in || !(in->name = strdup(instanceName))) {
        free(in);
        instantiate_failed(functions, instanceName, "fmi2Instantiate: out of memory");
        return NULL;
    }
    in->host = *functions;
    in->logging_on = loggingOn;
    /* pythonfmu logs with our logger and our Instance as environment. Its logging stays on
     * whatever the host asks: the error channel needs every message; to_host filters. */
    in->to_inner.logger = from_inner;
    in->to_inner.allocateMemory = functions->allocateMemory;
    in->to_inner.freeMemory = functions->freeMemory;
    in->to_inner.stepFinished = NULL; /* pythonfmu never runs asynchronously */
    in->to_inner.componentEnvironment = in;

    in->inner = runtime.api.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, &in->to_inner,
                                        visible, fmi2True);
    if (!in->inner) {
        free_instance(in); /* pythonfmu has logged why */
        return NULL;
    }
    return in;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *in = c;
    if (!in)
        return;
    /* After fmi2Fatal pythonfmu has already released its Python objects; freeing its instance
     * would release them again (use after free). Its small C++ object is left behind instead. */
    if (in->state != DEAD) {
        in->worst = fmi2OK;
        runtime.api.FreeInstance(in->inner);
    }
    free_instance(in);
}

/*
 * Handled here, not forwarded: pythonfmu must keep logging everything for the
 * error channel, and the host's choice is applied when messages are passed on.
 */
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *in = c;
    if (!in)
        return fmi2Error;
    if (nCategories > 0 && !categories) {
        layer_log(in, fmi2Error, "fmi2SetDebugLogging: %zu categories announced but none given", nCategories);
        return fmi2Error;
    }
    char **copy = nCategories ? calloc(nCategories, sizeof *copy) : NULL;
    if (nCategories && !copy)
        return fmi2Error;
    for (size_t i = 0; i < nCategories; ++i) {
        if (!(copy[i] = strdup(categories[i] ? categories[i] : ""))) {
            while (i--)
                free(copy[i]);
            free(copy);
            return fmi2Error;
        }
    }
    for (size_t i = 0; i < in->n_categories; ++i)
        free(in->categories[i]);
    free(in->categories);
    in->categories = copy;
    in->n_categories = nCategories;
    in->logging_on = loggingOn;
    return fmi2OK;
}

/* The body of almost every forwarded function: gate, call pythonfmu, fold in the logged statuses. */
#define FORWARD(gate, name, ...)                                                                   \
    do {                                                                                           \
        Instance *in = c;                                                                          \
        fmi2Status status_;                                                                        \
        if (refuse(in, "fmi2" #name, gate, &status_))                                              \
            return status_;                                                                        \
        return finish(in, runtime.api.name(in->inner, __VA_ARGS__));                              \
    } while (0)

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    FORWARD(NOT_AFTER_ERROR, SetupExperiment, toleranceDefined, tolerance, startTime, stopTimeDefined,
            stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, "fmi2EnterInitializationMode", NOT_AFTER_ERROR, &status))
        return status;
    return finish(in, runtime.api.EnterInitializationMode(in->inner));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, "fmi2ExitInitializationMode", NOT_AFTER_ERROR, &status))
        return status;
    return finish(in, runtime.api.ExitInitializationMode(in->inner));
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, "fmi2Terminate", ANY_STATE, &status))
        return status;
    return finish(in, runtime.api.Terminate(in->inner));
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, "fmi2Reset", ANY_STATE, &status))
        return status;
    status = finish(in, runtime.api.Reset(in->inner));
    clear_failure(in, status);
    return status;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    FORWARD(ANY_STATE, GetReal, vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    FORWARD(ANY_STATE, GetInteger, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    FORWARD(ANY_STATE, GetBoolean, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    FORWARD(ANY_STATE, GetString, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    FORWARD(NOT_AFTER_ERROR, SetReal, vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    FORWARD(NOT_AFTER_ERROR, SetInteger, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    FORWARD(NOT_AFTER_ERROR, SetBoolean, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    FORWARD(NOT_AFTER_ERROR, SetString, vr, nvr, value);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    FORWARD(ANY_STATE, GetFMUstate, state);
}

/* FMI 2.0 names restoring an earlier state as a way out of the error state, like fmi2Reset. */
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, "fmi2SetFMUstate", ANY_STATE, &status))
        return status;
    status = finish(in, runtime.api.SetFMUstate(in->inner, state));
    clear_failure(in, status);
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    FORWARD(ANY_STATE, FreeFMUstate, state);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    FORWARD(ANY_STATE, SerializedFMUstateSize, state, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serialized[], size_t size)
{
    FORWARD(ANY_STATE, SerializeFMUstate, state, serialized, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *state)
{
    FORWARD(ANY_STATE, DeSerializeFMUstate, serialized, size, state);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    FORWARD(ANY_STATE, GetDirectionalDerivative, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown,
            dvUnknown);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    FORWARD(NOT_AFTER_ERROR, SetRealInputDerivatives, vr, nvr, order, value);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    FORWARD(ANY_STATE, GetRealOutputDerivatives, vr, nvr, order, value);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    FORWARD(NOT_AFTER_ERROR, DoStep, currentCommunicationPoint, communicationStepSize,
            noSetFMUStatePriorToCurrentPoint);
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, "fmi2CancelStep", ANY_STATE, &status))
        return status;
    return finish(in, runtime.api.CancelStep(in->inner));
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    FORWARD(ANY_STATE, GetStatus, s, value);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    FORWARD(ANY_STATE, GetRealStatus, s, value);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    FORWARD(ANY_STATE, GetIntegerStatus, s, value);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    FORWARD(ANY_STATE, GetBooleanStatus, s, value);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    FORWARD(ANY_STATE, GetStringStatus, s, value);
}
