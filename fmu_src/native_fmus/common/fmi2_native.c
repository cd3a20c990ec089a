/*
 * The FMI 2.0 co-simulation API of a native FMU over its C core (fmi2_native.h, model.h).
 *
 * What a host sees is what the pythonfmu FMU of the same model answers
 * (fmu_src/core_slave.py behind fmu_src/native/fmi2_layer.c), with no Python:
 *
 * - the call sequence of the standard (the one table of fmu_src/native/fmi2_lifecycle.c,
 *   shared with the pythonfmu layer); a call out of order is fmi2Error with a message;
 * - every variable by value reference = position in the model's VariableInfo table;
 *   a wrong type, causality or value reference is fmi2Error naming it; parameters only
 *   before fmi2ExitInitializationMode (core_slave.py's messages);
 * - fmi2ExitInitializationMode validates (the core's reset), fmi2DoStep steps all or
 *   nothing; a refusal is fmi2Error with the core's message, the instance in the error
 *   state until fmi2Reset or fmi2SetFMUstate;
 * - FMU states: the variables, the place in the state machine, the times and the core's
 *   get_state(); serialized in a versioned, checked byte layout (see SERIAL_*), a foreign
 *   or damaged buffer refused with the reason.
 *
 * No mutable global state: everything lives in the Instance (and its states).
 */
#include <math.h>
#include <stdatomic.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_abi.h"
#include "fmi2_lifecycle.h"
#include "fmi2_native.h"
#include "host_log.h"
#include "model.h"
#include "pyfloat.h"
#include "resource_uri.h"
#include "variable_info.h"

#define MESSAGE_SIZE 1024

/* printf-style checks of the C99 formats (%zu) also for MinGW, built with __USE_MINGW_ANSI_STDIO */
#ifdef _WIN32
#define FORMAT(a, b) __attribute__((format(gnu_printf, a, b)))
#else
#define FORMAT(a, b) __attribute__((format(printf, a, b)))
#endif

/* ================================================================================================
 * FMU states
 * ============================================================================================== */
#define STATE_TAG 0x5343535441544531ull /* "SCSTATE1": marks a live state of this layer */

typedef struct NativeState {
    uint64_t tag;
    struct NativeState *next; /* the instance's live states */
    LifecycleState state;     /* where the instance was (never Error or Fatal) */
    double time, start_time, last_successful_time;
    unsigned char *variables; /* a copy of the <Model>Variables */
    double *core_state;       /* the core's get_state(), when initialized */
    size_t core_length;
} NativeState;

#define INSTANCE_TAG 0x5343494e53543031ull /* "SCINST01": marks a live instance of this layer */
#define FREED_TAG 0x5343465245454431ull    /* "SCFREED1": an instance fmi2FreeInstance ended, kept a while */

typedef struct {
    uint64_t tag;
    const NativeModel *model;
    void *core; /* model->core_size bytes, starting with the <Model>Variables */
    fmi2CallbackFunctions host;
    char *name;
    HostLogFilter log; /* loggingOn and the categories of fmi2SetDebugLogging */
    LifecycleState state;
    LifecycleState state_before_error; /* the state an fmi2Error interrupted (what a saved state records) */
    double time;                       /* the next doStep starts here */
    double start_time;
    double last_successful_time;       /* NaN before the first step */
    char first_error[512];             /* the message that put the instance in Error */
    NativeState *states;
} Instance;

static const VariableInfo *variable(const Instance *in, fmi2ValueReference vr)
{
    return vr < in->model->n_variables ? (const VariableInfo *)in->model->variables + vr : NULL;
}

static void *value_at(const Instance *in, const VariableInfo *info)
{
    return (unsigned char *)in->core + info->offset;
}

/* ================================================================================================
 * Logging and the error state
 * ============================================================================================== */
FORMAT(3, 4) static void layer_log(Instance *in, fmi2Status status, const char *format,
                                                            ...)
{
    char text[2048];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    if (host_log_is_failure(status) && !in->first_error[0])
        snprintf(in->first_error, sizeof in->first_error, "%.511s", text);
    const char *category = host_log_category(status);
    if (in->host.logger && host_log_wants(&in->log, status, category)) /* as "%s": a '%' in the text stays text */
        in->host.logger(in->host.componentEnvironment, in->name, status, category, "%s", text);
}

static void enter_state(Instance *in, LifecycleState next)
{
    if (next == STATE_ERROR && in->state != STATE_ERROR && in->state != STATE_FATAL)
        in->state_before_error = in->state;
    if (next != STATE_ERROR && next != STATE_FATAL)
        in->first_error[0] = '\0';
    in->state = next;
}

/* The gate of every call: 1 (status in *status) when the state machine refuses it. */
static int refuse(Instance *in, LifecycleCall call, fmi2Status *status)
{
    char why[1024];
    if (in && in->tag == FREED_TAG) { /* freed lately: its logger is still known */
        layer_log(in, fmi2Error, "%s: %s: the instance '%s' was freed with fmi2FreeInstance already; its handle "
                  "is no longer valid and nothing was done (instantiate again)", NATIVE_MODEL->identifier,
                  lifecycle_call_name(call), in->name);
        *status = fmi2Error;
        return 1;
    }
    if (!in || in->tag != INSTANCE_TAG) { /* NULL, or not an instance of this layer */
        *status = fmi2Error; /* nobody to log to */
        return 1;
    }
    if (in->state == STATE_FATAL && call != CALL_FreeInstance) {
        layer_log(in, fmi2Fatal, "%s refused: this instance stopped with a fatal error (%s); only "
                  "fmi2FreeInstance may be called", lifecycle_call_name(call), in->first_error);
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
    return 0;
}

/* An argument the layer refuses: fmi2Error with the reason, the instance in the error state. */
FORMAT(2, 3) static fmi2Status refuse_argument(Instance *in, const char *format, ...)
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

/* A user error the Python slave reports (core_slave.CoreSlave._refuse): "<model> '<name>': <function>: ...". */
FORMAT(3, 4) static void slave_refuses(Instance *in, LifecycleCall call,
                                                                const char *format, ...)
{
    char problem[1600];
    va_list args;
    va_start(args, format);
    vsnprintf(problem, sizeof problem, format, args);
    va_end(args);
    layer_log(in, fmi2Error, "%s '%s': %s: %s", in->model->identifier, in->name, lifecycle_call_name(call), problem);
}

/* The status of a call that ran (fmi2Error when it refused something), the state moved on. */
static fmi2Status finish(Instance *in, LifecycleCall call, fmi2Status result)
{
    enter_state(in, lifecycle_after(call, in->state, result));
    return result;
}

/* ================================================================================================
 * Instances
 * ============================================================================================== */
static void free_state(NativeState *s)
{
    if (!s)
        return;
    s->tag = 0;
    free(s->variables);
    free(s->core_state);
    free(s);
}

/*
 * The one process-wide state of this layer: the last KEPT_FREED instances fmi2FreeInstance ended,
 * their core and states already freed, kept so that a host that calls one again (or frees it
 * twice) gets fmi2Error with a logged message instead of a read of freed memory. The oldest is
 * released when a newer one comes; a spin lock of C11 atomics guards the ring (instances may be
 * freed on different threads; no thread library is needed on any platform).
 */
#define KEPT_FREED 64
static Instance *kept_freed[KEPT_FREED];
static size_t kept_next;
static atomic_flag kept_lock = ATOMIC_FLAG_INIT;

static void keep_freed(Instance *in)
{
    while (atomic_flag_test_and_set_explicit(&kept_lock, memory_order_acquire))
        ;
    Instance *oldest = kept_freed[kept_next];
    kept_freed[kept_next] = in;
    kept_next = (kept_next + 1) % KEPT_FREED;
    atomic_flag_clear_explicit(&kept_lock, memory_order_release);
    if (oldest) {
        free(oldest->name);
        free(oldest);
    }
}

static void free_instance(Instance *in)
{
    while (in->states) {
        NativeState *next = in->states->next;
        free_state(in->states);
        in->states = next;
    }
    host_log_clear(&in->log);
    free(in->core);
    in->core = NULL;
    in->tag = FREED_TAG; /* its name and logger stay: a later call on it is answered, not a crash */
    in->model = NULL;
    keep_freed(in);
}

/* The constructor's work (also fmi2Reset's): the core at its start values, time 0. */
static void start_over(Instance *in)
{
    memset(in->core, 0, in->model->core_size);
    in->model->init(in->core);
    in->time = 0.0;
    in->start_time = 0.0;
    in->last_successful_time = NAN;
}

FMI2_EXPORT const char *fmi2GetTypesPlatform(void)
{
    return "default";
}

FMI2_EXPORT const char *fmi2GetVersion(void)
{
    return "2.0";
}

FMI2_EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)visible;
    const char *id = NATIVE_MODEL->identifier;
    char text[4200], folder[4096], problem[3000];
    if (!functions || !instanceName || !fmuGUID || !fmuResourceLocation) {
        snprintf(text, sizeof text, "%s: fmi2Instantiate needs an instance name, a GUID, a resource "
                 "location and the callback functions; one of them is NULL", id);
        host_log_instantiate_failed(functions, instanceName, text);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        snprintf(text, sizeof text, "%s is a co-simulation FMU: instantiate it with fmi2CoSimulation", id);
        host_log_instantiate_failed(functions, instanceName, text);
        return NULL;
    }
    if (NATIVE_GUID[0] && strcmp(fmuGUID, NATIVE_GUID) != 0) {
        snprintf(text, sizeof text, "%s: fmi2Instantiate was given the GUID '%.200s', but this binary "
                 "belongs to the build with GUID '%s': the modelDescription.xml the host read is not the "
                 "one this binary was built with (edited, or from another build). Use the FMU as built, "
                 "or rebuild it with `servo-cosim build --native`", id, fmuGUID, NATIVE_GUID);
        host_log_instantiate_failed(functions, instanceName, text);
        return NULL;
    }
    if (!uri_is_utf8(instanceName)) {
        snprintf(text, sizeof text, "%s: the instance name is not valid UTF-8; pass a UTF-8 name", id);
        host_log_instantiate_failed(functions, "", text);
        return NULL;
    }
    if (uri_resource_folder(fmuResourceLocation, folder, sizeof folder, problem, sizeof problem) != 0) {
        snprintf(text, sizeof text, "%s: fmi2Instantiate: %s", id, problem);
        host_log_instantiate_failed(functions, instanceName, text);
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    size_t name_size = strlen(instanceName) + 1;
    if (!in || !(in->name = malloc(name_size)) || !(in->core = calloc(1, NATIVE_MODEL->core_size))) {
        if (in)
            free(in->name);
        free(in);
        host_log_instantiate_failed(functions, instanceName, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memcpy(in->name, instanceName, name_size);
    in->tag = INSTANCE_TAG;
    in->model = NATIVE_MODEL;
    in->host = *functions;
    in->log.logging_on = loggingOn;
    in->state = STATE_INSTANTIATED;
    start_over(in);
    return in;
}

FMI2_EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Instance *in = c;
    if (in && in->tag == FREED_TAG)
        layer_log(in, fmi2Error, "%s: fmi2FreeInstance: the instance '%s' was freed with fmi2FreeInstance "
                  "already; its handle is no longer valid and nothing was done (instantiate again)",
                  NATIVE_MODEL->identifier, in->name);
    else if (in && in->tag == INSTANCE_TAG)
        free_instance(in);
}

FMI2_EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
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

/* ================================================================================================
 * The life cycle
 * ============================================================================================== */
FMI2_EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                           fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined, (void)tolerance;
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_SetupExperiment, &status))
        return status;
    if (!isfinite(startTime))
        return refuse_argument(in, "fmi2SetupExperiment: the start time %g s is not finite; pass a "
                               "finite start time", startTime);
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))
        return refuse_argument(in, "fmi2SetupExperiment: the stop time %g s is %s; pass a finite stop time "
                               "not before the start time %g s (or stopTimeDefined = fmi2False)", stopTime,
                               isfinite(stopTime) ? "before the start time" : "not finite", startTime);
    in->start_time = startTime;
    in->time = startTime;
    return finish(in, CALL_SetupExperiment, fmi2OK);
}

FMI2_EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_EnterInitializationMode, &status))
        return status;
    return finish(in, CALL_EnterInitializationMode, fmi2OK);
}

FMI2_EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *in = c;
    fmi2Status status;
    char message[MESSAGE_SIZE] = "";
    if (refuse(in, CALL_ExitInitializationMode, &status))
        return status;
    if (in->model->set_start_time)
        in->model->set_start_time(in->core, in->start_time);
    if (in->model->reset(in->core, message, sizeof message) != 0) {
        slave_refuses(in, CALL_ExitInitializationMode, "%s. Set a valid value, then fmi2Reset and initialize again",
                      message);
        return finish(in, CALL_ExitInitializationMode, fmi2Error);
    }
    return finish(in, CALL_ExitInitializationMode, fmi2OK);
}

FMI2_EXPORT fmi2Status fmi2Terminate(fmi2Component c)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_Terminate, &status))
        return status;
    return finish(in, CALL_Terminate, fmi2OK);
}

FMI2_EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_Reset, &status))
        return status;
    start_over(in);
    return finish(in, CALL_Reset, fmi2OK);
}

/*
 * The communication point must be the instance's time (the end of the last step, or the
 * start time), up to a host's rounding of t + h (1e-9 relative), as in the pythonfmu layer.
 */
FMI2_EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *in = c;
    fmi2Status status;
    char message[MESSAGE_SIZE], t_text[40];
    message[0] = '\0'; /* not the whole buffer: this runs at every step */
    if (refuse(in, CALL_DoStep, &status))
        return status;
    double t = currentCommunicationPoint, tolerance = 1e-9 * fmax(1.0, fabs(in->time));
    if (!isfinite(t) || fabs(t - in->time) > tolerance)
        return refuse_argument(in, "fmi2DoStep: the communication point %.17g s is not the instance's time "
                               "%.17g s (the end of the last step, or the start time); step from there, or "
                               "restore a saved state with fmi2SetFMUstate", t, in->time);
    if (in->model->step(in->core, communicationStepSize, message, sizeof message) != 0) {
        py_float_repr(t, t_text, sizeof t_text);
        slave_refuses(in, CALL_DoStep, "at t = %s s, refused and the state kept as it was: %s", t_text, message);
        return finish(in, CALL_DoStep, fmi2Error);
    }
    in->time = t + communicationStepSize;
    in->last_successful_time = in->time;
    return finish(in, CALL_DoStep, fmi2OK);
}

FMI2_EXPORT fmi2Status fmi2CancelStep(fmi2Component c)
{
    Instance *in = c;
    fmi2Status status;
    refuse(in, CALL_CancelStep, &status); /* allowed in no state this FMU reaches */
    return status;
}

/* ================================================================================================
 * Values
 * ============================================================================================== */
static const char *const TYPE_NAMES[] = {"Real", "Integer", "Boolean", "String"};
enum { KIND_REAL, KIND_INTEGER, KIND_BOOLEAN, KIND_STRING };

/* core_slave.CoreSlave._not_a_variable */
static void not_a_variable(Instance *in, LifecycleCall call, int kind, fmi2ValueReference vr)
{
    const VariableInfo *info = variable(in, vr);
    if (info)
        slave_refuses(in, call, "value reference %u (%s) is not a %s variable that can be accessed this way; "
                      "see modelDescription.xml for its type and causality", vr, info->name, TYPE_NAMES[kind]);
    else
        slave_refuses(in, call, "value reference %u is not a variable of this FMU; see modelDescription.xml", vr);
}

static int has_kind(const VariableInfo *info, int kind)
{
    return info && ((kind == KIND_REAL && info->type == TYPE_REAL) || (kind == KIND_INTEGER && info->type == TYPE_INTEGER));
}

/* fmi2Get<kind>: each value, a refused value reference logged and its value left 0. */
static fmi2Status get_values(Instance *in, LifecycleCall call, int kind, const fmi2ValueReference vr[], size_t nvr,
                             void *values)
{
    fmi2Status status;
    if (refuse(in, call, &status))
        return status;
    if (nvr && (!vr || !values))
        return refuse_argument(in, "%s: nvr = %zu but the %s array is NULL", lifecycle_call_name(call), nvr,
                               !vr ? "value reference" : "value");
    status = fmi2OK;
    for (size_t i = 0; i < nvr; ++i) {
        const VariableInfo *info = variable(in, vr[i]);
        if (!has_kind(info, kind)) {
            not_a_variable(in, call, kind, vr[i]);
            status = fmi2Error;
        }
        switch (kind) {
        case KIND_REAL: ((fmi2Real *)values)[i] = has_kind(info, kind) ? *(double *)value_at(in, info) : 0.0; break;
        case KIND_INTEGER: ((fmi2Integer *)values)[i] = has_kind(info, kind) ? *(int *)value_at(in, info) : 0; break;
        case KIND_BOOLEAN: ((fmi2Boolean *)values)[i] = fmi2False; break;
        default: ((fmi2String *)values)[i] = ""; break;
        }
    }
    return finish(in, call, status);
}

/* fmi2Set<kind>: inputs always, parameters before fmi2ExitInitializationMode; the rest refused one by one. */
static fmi2Status set_values(Instance *in, LifecycleCall call, int kind, const fmi2ValueReference vr[], size_t nvr,
                             const void *values)
{
    fmi2Status status;
    if (refuse(in, call, &status))
        return status;
    if (nvr && (!vr || !values))
        return refuse_argument(in, "%s: nvr = %zu but the %s array is NULL", lifecycle_call_name(call), nvr,
                               !vr ? "value reference" : "value");
    int parameters_open = in->state == STATE_INSTANTIATED || in->state == STATE_INITIALIZATION_MODE;
    status = fmi2OK;
    for (size_t i = 0; i < nvr; ++i) {
        const VariableInfo *info = variable(in, vr[i]);
        if (!has_kind(info, kind) || info->causality == CAUSALITY_OUTPUT) {
            not_a_variable(in, call, kind, vr[i]);
            status = fmi2Error;
            continue;
        }
        if (info->causality == CAUSALITY_PARAMETER && !parameters_open) {
            slave_refuses(in, call, "%s is a fixed parameter: set it before fmi2ExitInitializationMode (after "
                          "fmi2Reset to change it)", info->name);
            status = fmi2Error;
            continue;
        }
        if (kind == KIND_REAL)
            *(double *)value_at(in, info) = ((const fmi2Real *)values)[i];
        else
            *(int *)value_at(in, info) = ((const fmi2Integer *)values)[i];
    }
    return finish(in, call, status);
}

FMI2_EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return get_values(c, CALL_GetReal, KIND_REAL, vr, nvr, value);
}

FMI2_EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    return get_values(c, CALL_GetInteger, KIND_INTEGER, vr, nvr, value);
}

FMI2_EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    return get_values(c, CALL_GetBoolean, KIND_BOOLEAN, vr, nvr, value);
}

FMI2_EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    return get_values(c, CALL_GetString, KIND_STRING, vr, nvr, value);
}

FMI2_EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    return set_values(c, CALL_SetReal, KIND_REAL, vr, nvr, value);
}

FMI2_EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer value[])
{
    return set_values(c, CALL_SetInteger, KIND_INTEGER, vr, nvr, value);
}

FMI2_EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Boolean value[])
{
    return set_values(c, CALL_SetBoolean, KIND_BOOLEAN, vr, nvr, value);
}

FMI2_EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     const fmi2String value[])
{
    return set_values(c, CALL_SetString, KIND_STRING, vr, nvr, value);
}

/* ================================================================================================
 * FMU states
 * ============================================================================================== */
static int is_initialized(LifecycleState state)
{
    return state == STATE_STEP_COMPLETE || state == STATE_STEP_FAILED;
}

static int is_live(const Instance *in, const NativeState *wanted)
{
    for (const NativeState *s = in->states; s; s = s->next)
        if (s == wanted)
            return s->tag == STATE_TAG;
    return 0;
}

static NativeState *new_state(Instance *in, size_t core_length)
{
    NativeState *s = calloc(1, sizeof *s);
    if (!s)
        return NULL;
    s->variables = malloc(in->model->variables_size);
    s->core_state = core_length ? malloc(core_length * sizeof(double)) : NULL;
    if (!s->variables || (core_length && !s->core_state)) {
        free_state(s);
        return NULL;
    }
    s->core_length = core_length;
    s->tag = STATE_TAG;
    s->next = in->states;
    in->states = s;
    return s;
}

static void drop_state(Instance *in, NativeState *gone)
{
    for (NativeState **s = &in->states; *s; s = &(*s)->next) {
        if (*s == gone) {
            *s = gone->next;
            break;
        }
    }
    free_state(gone);
}

/* Put the instance where state s was; 0, or -1 with the reason (the instance then unchanged). */
static int restore(Instance *in, const NativeState *s, char *problem, size_t size)
{
    void *kept = malloc(in->model->core_size);
    if (!kept)
        return snprintf(problem, size, "out of memory"), -1;
    memcpy(kept, in->core, in->model->core_size);
    char message[MESSAGE_SIZE] = "";
    memset(in->core, 0, in->model->core_size);
    in->model->init(in->core);
    memcpy(in->core, s->variables, in->model->variables_size);
    int failed = 0;
    if (is_initialized(s->state)) {
        if (in->model->set_start_time)
            in->model->set_start_time(in->core, s->start_time);
        failed = in->model->reset(in->core, message, sizeof message) != 0
                 || in->model->set_state(in->core, s->core_state, s->core_length, message, sizeof message) != 0;
        memcpy(in->core, s->variables, in->model->variables_size); /* the inputs and outputs as they were */
    }
    if (failed) {
        memcpy(in->core, kept, in->model->core_size);
        snprintf(problem, size, "the state does not fit this instance (%s); nothing was changed", message);
    }
    free(kept);
    return failed ? -1 : 0;
}

/* A new state, or an earlier state of this instance updated in place (FMI 2.0 allows both). */
FMI2_EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetFMUstate, &status))
        return status;
    if (!state)
        return refuse_argument(in, "fmi2GetFMUstate: the pointer for the state is NULL");
    NativeState *s = *state;
    if (s && !is_live(in, s))
        return refuse_argument(in, "fmi2GetFMUstate: *FMUstate is neither NULL nor a live state of this instance; "
                               "pass NULL to get a new state");
    LifecycleState where = in->state == STATE_ERROR ? in->state_before_error : in->state;
    size_t length = is_initialized(where) ? in->model->state_length(in->core) : 0;
    if (s && s->core_length != length) { /* another length (other parameters): the same state, resized */
        double *resized = length ? realloc(s->core_state, length * sizeof(double)) : NULL;
        if (length && !resized)
            return refuse_argument(in, "fmi2GetFMUstate: out of memory");
        if (!length)
            free(s->core_state);
        s->core_state = resized;
        s->core_length = length;
    }
    if (!s && !(s = new_state(in, length)))
        return refuse_argument(in, "fmi2GetFMUstate: out of memory");
    memcpy(s->variables, in->core, in->model->variables_size);
    if (length)
        in->model->get_state(in->core, s->core_state);
    s->state = where;
    s->time = in->time;
    s->start_time = in->start_time;
    s->last_successful_time = in->last_successful_time;
    *state = s;
    return finish(in, CALL_GetFMUstate, fmi2OK);
}

/* FMI 2.0 names restoring an earlier state as a way out of the error state, like fmi2Reset. */
FMI2_EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    Instance *in = c;
    fmi2Status status;
    char problem[MESSAGE_SIZE + 100];
    if (refuse(in, CALL_SetFMUstate, &status))
        return status;
    NativeState *s = state;
    if (!s || !is_live(in, s))
        return refuse_argument(in, "fmi2SetFMUstate: the state is not a live state of this instance (NULL, freed, "
                               "or from another instance); nothing was changed");
    if (restore(in, s, problem, sizeof problem) != 0) {
        slave_refuses(in, CALL_SetFMUstate, "%s", problem);
        enter_state(in, STATE_ERROR);
        return fmi2Error;
    }
    enter_state(in, s->state);
    in->time = s->time;
    in->start_time = s->start_time;
    in->last_successful_time = s->last_successful_time;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_FreeFMUstate, &status))
        return status;
    if (!state || !*state)
        return fmi2OK; /* FMI 2.0: a NULL state is ignored */
    NativeState *s = *state;
    if (!is_live(in, s))
        return refuse_argument(in, "fmi2FreeFMUstate: the state is not a live state of this instance (freed "
                               "already, or from another instance)");
    drop_state(in, s);
    *state = NULL;
    return finish(in, CALL_FreeFMUstate, fmi2OK);
}

/*
 * The serialized layout, version NATIVE_STATE_VERSION, in the byte order of the platform
 * (the byte-order mark refuses another):
 *
 *   0   8 bytes  magic "SCNATIVE"
 *   8   uint32   layout version
 *   12  uint32   byte-order mark 0x01020304
 *   16  64 bytes the model identifier, NUL-padded
 *   80  uint64   size of the <Model>Variables block [bytes]
 *   88  uint64   number of doubles of the core's state
 *   96  int32    the state-machine state (Instantiated .. Terminated)
 *   100 uint32   0
 *   104 double   time [s]; 112 double start time [s]; 120 double last successful time [s]
 *   128          the <Model>Variables block, then the core's state (doubles)
 *   end-8 uint64 FNV-1a 64 checksum of every byte before it
 */
#define SERIAL_MAGIC "SCNATIVE"
#define SERIAL_ORDER 0x01020304u
#define SERIAL_HEADER 128
#define SERIAL_MODEL 64

static uint64_t checksum(const unsigned char *bytes, size_t n)
{
    uint64_t hash = 0xcbf29ce484222325ull;
    for (size_t i = 0; i < n; ++i)
        hash = (hash ^ bytes[i]) * 0x100000001b3ull;
    return hash;
}

static size_t serialized_size(const Instance *in, const NativeState *s)
{
    return SERIAL_HEADER + in->model->variables_size + s->core_length * sizeof(double) + sizeof(uint64_t);
}

FMI2_EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_SerializedFMUstateSize, &status))
        return status;
    NativeState *s = state;
    if (!size || !s || !is_live(in, s))
        return refuse_argument(in, "fmi2SerializedFMUstateSize: %s", !size ? "the pointer for the size is NULL"
                               : "the state is not a live state of this instance");
    *size = serialized_size(in, s);
    return finish(in, CALL_SerializedFMUstateSize, fmi2OK);
}

FMI2_EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serialized[],
                                             size_t size)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_SerializeFMUstate, &status))
        return status;
    NativeState *s = state;
    if (!serialized || !s || !is_live(in, s))
        return refuse_argument(in, "fmi2SerializeFMUstate: %s", !serialized ? "the buffer is NULL"
                               : "the state is not a live state of this instance");
    size_t needed = serialized_size(in, s);
    if (size != needed)
        return refuse_argument(in, "fmi2SerializeFMUstate: a buffer of %zu bytes for a state of %zu bytes; "
                               "pass the size fmi2SerializedFMUstateSize gives", size, needed);
    unsigned char *out = (unsigned char *)serialized;
    uint32_t version = NATIVE_STATE_VERSION, order = SERIAL_ORDER, zero = 0;
    uint64_t variables_size = in->model->variables_size, core_length = s->core_length;
    int32_t where = (int32_t)s->state;
    memset(out, 0, SERIAL_HEADER);
    memcpy(out, SERIAL_MAGIC, 8);
    memcpy(out + 8, &version, 4);
    memcpy(out + 12, &order, 4);
    strncpy((char *)out + 16, in->model->identifier, SERIAL_MODEL - 1);
    memcpy(out + 80, &variables_size, 8);
    memcpy(out + 88, &core_length, 8);
    memcpy(out + 96, &where, 4);
    memcpy(out + 100, &zero, 4);
    memcpy(out + 104, &s->time, 8);
    memcpy(out + 112, &s->start_time, 8);
    memcpy(out + 120, &s->last_successful_time, 8);
    memcpy(out + SERIAL_HEADER, s->variables, variables_size);
    if (core_length)
        memcpy(out + SERIAL_HEADER + variables_size, s->core_state, core_length * sizeof(double));
    uint64_t sum = checksum(out, needed - 8);
    memcpy(out + needed - 8, &sum, 8);
    return finish(in, CALL_SerializeFMUstate, fmi2OK);
}

/* Why the bytes are no state of this model, or NULL; fills s. */
static const char *read_serialized(const Instance *in, const unsigned char *bytes, size_t size, NativeState *s,
                                   char *problem, size_t psize)
{
    uint32_t version, order;
    uint64_t variables_size, core_length, sum;
    int32_t where;
    char model[SERIAL_MODEL];
    if (size < SERIAL_HEADER + 8 || memcmp(bytes, SERIAL_MAGIC, 8) != 0)
        return "the bytes are not a serialized state of a servo-cosim native FMU (no '" SERIAL_MAGIC "' header); "
               "pass bytes written by fmi2SerializeFMUstate";
    memcpy(&version, bytes + 8, 4);
    memcpy(&order, bytes + 12, 4);
    if (order != SERIAL_ORDER)
        return "the state was serialized on a platform of another byte order";
    if (version != NATIVE_STATE_VERSION) {
        snprintf(problem, psize, "the state has layout version %u; this FMU reads version %u", (unsigned)version,
                 NATIVE_STATE_VERSION);
        return problem;
    }
    memcpy(model, bytes + 16, SERIAL_MODEL);
    model[SERIAL_MODEL - 1] = '\0';
    for (char *p = model; *p; ++p) /* quoted below: no control characters */
        if ((unsigned char)*p < 0x20 || (unsigned char)*p >= 0x7f)
            *p = '?';
    if (strcmp(model, in->model->identifier) != 0) {
        snprintf(problem, psize, "a state of %s, not of %s", model, in->model->identifier);
        return problem;
    }
    memcpy(&variables_size, bytes + 80, 8);
    memcpy(&core_length, bytes + 88, 8);
    if (variables_size != in->model->variables_size || core_length > (size - SERIAL_HEADER) / sizeof(double)
        || SERIAL_HEADER + variables_size + core_length * sizeof(double) + 8 != size) {
        snprintf(problem, psize, "the state's sizes (%llu bytes of variables, %llu state values, %zu bytes in all) "
                 "do not fit this build of %s (%zu bytes of variables); it is damaged or from another build",
                 (unsigned long long)variables_size, (unsigned long long)core_length, size, in->model->identifier,
                 in->model->variables_size);
        return problem;
    }
    memcpy(&sum, bytes + size - 8, 8);
    if (sum != checksum(bytes, size - 8))
        return "the state's checksum does not match its bytes: it is damaged";
    memcpy(&where, bytes + 96, 4);
    if (where < STATE_INSTANTIATED || where > STATE_TERMINATED)
        return "the state's state-machine entry is none of Instantiated .. Terminated";
    memcpy(&s->time, bytes + 104, 8);
    memcpy(&s->start_time, bytes + 112, 8);
    memcpy(&s->last_successful_time, bytes + 120, 8);
    if (!isfinite(s->time) || !isfinite(s->start_time))
        return "the state's time or start time is not finite";
    if ((core_length != 0) != is_initialized((LifecycleState)where))
        return "the state has a core state exactly when it is not initialized, which no instance writes";
    s->state = (LifecycleState)where;
    s->core_length = (size_t)core_length;
    return NULL;
}

/* A Real parameter or input of a deserialized state that is not finite (core_slave._state_problem), or -1. */
static long non_finite_variable(const Instance *in, const unsigned char *variables)
{
    const VariableInfo *table = in->model->variables;
    for (size_t i = 0; i < in->model->n_variables; ++i) {
        double value;
        if (table[i].type != TYPE_REAL || table[i].causality == CAUSALITY_OUTPUT)
            continue;
        memcpy(&value, variables + table[i].offset, sizeof value);
        if (!isfinite(value))
            return (long)i;
    }
    return -1;
}

FMI2_EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                               fmi2FMUstate *state)
{
    Instance *in = c;
    fmi2Status status;
    char problem[512];
    if (refuse(in, CALL_DeSerializeFMUstate, &status))
        return status;
    if (!state || (!serialized && size))
        return refuse_argument(in, "fmi2DeSerializeFMUstate: the %s pointer is NULL", state ? "bytes'" : "state's");
    const unsigned char *bytes = (const unsigned char *)serialized;
    NativeState read = {0};
    const char *why = bytes ? read_serialized(in, bytes, size, &read, problem, sizeof problem) : "no bytes given";
    if (why)
        return refuse_argument(in, "fmi2DeSerializeFMUstate: %s", why);
    const unsigned char *variables = bytes + SERIAL_HEADER;
    long bad = non_finite_variable(in, variables);
    if (bad >= 0)
        return refuse_argument(in, "fmi2DeSerializeFMUstate: the state's %s is not a finite number",
                               ((const VariableInfo *)in->model->variables)[bad].name);
    for (size_t i = 0; i < read.core_length; ++i) {
        double value;
        memcpy(&value, variables + in->model->variables_size + i * sizeof value, sizeof value);
        if (!isfinite(value))
            return refuse_argument(in, "fmi2DeSerializeFMUstate: the core state's entry %zu is not a finite "
                                   "number", i);
    }
    NativeState *s = new_state(in, read.core_length);
    if (!s)
        return refuse_argument(in, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(s->variables, variables, in->model->variables_size);
    if (read.core_length)
        memcpy(s->core_state, variables + in->model->variables_size, read.core_length * sizeof(double));
    s->state = read.state;
    s->time = read.time;
    s->start_time = read.start_time;
    s->last_successful_time = read.last_successful_time;
    *state = s;
    return finish(in, CALL_DeSerializeFMUstate, fmi2OK);
}

/* ================================================================================================
 * What the model description says this FMU does not provide, and the status queries
 * ============================================================================================== */
FMI2_EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetDirectionalDerivative, &status))
        return status;
    return refuse_argument(in, "fmi2GetDirectionalDerivative: this FMU provides no directional derivatives "
                           "(providesDirectionalDerivative is false)");
}

FMI2_EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_SetRealInputDerivatives, &status))
        return status;
    return refuse_argument(in, "fmi2SetRealInputDerivatives: this FMU holds its inputs over a step "
                           "(canInterpolateInputs is false)");
}

FMI2_EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetRealOutputDerivatives, &status))
        return status;
    return refuse_argument(in, "fmi2GetRealOutputDerivatives: this FMU provides no output derivatives "
                           "(maxOutputDerivativeOrder is 0)");
}

static fmi2Status no_status(Instance *in, LifecycleCall call, int kind)
{
    return refuse_argument(in, "%s: status kind %d is not one this FMU reports (it steps synchronously)",
                           lifecycle_call_name(call), kind);
}

FMI2_EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetStatus, &status))
        return status;
    if (!value)
        return refuse_argument(in, "fmi2GetStatus: the pointer for the value is NULL");
    if (s != fmi2DoStepStatus)
        return no_status(in, CALL_GetStatus, (int)s);
    *value = fmi2OK; /* no step is ever pending */
    return finish(in, CALL_GetStatus, fmi2OK);
}

FMI2_EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetRealStatus, &status))
        return status;
    if (!value)
        return refuse_argument(in, "fmi2GetRealStatus: the pointer for the value is NULL");
    if (s != fmi2LastSuccessfulTime)
        return no_status(in, CALL_GetRealStatus, (int)s);
    *value = in->last_successful_time;
    return finish(in, CALL_GetRealStatus, fmi2OK);
}

FMI2_EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)value;
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetIntegerStatus, &status))
        return status;
    return no_status(in, CALL_GetIntegerStatus, (int)s);
}

FMI2_EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetBooleanStatus, &status))
        return status;
    if (!value)
        return refuse_argument(in, "fmi2GetBooleanStatus: the pointer for the value is NULL");
    if (s != fmi2Terminated)
        return no_status(in, CALL_GetBooleanStatus, (int)s);
    *value = fmi2False; /* a step never asks to terminate: a refused step is fmi2Error */
    return finish(in, CALL_GetBooleanStatus, fmi2OK);
}

FMI2_EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)value;
    Instance *in = c;
    fmi2Status status;
    if (refuse(in, CALL_GetStringStatus, &status))
        return status;
    return no_status(in, CALL_GetStringStatus, (int)s);
}
