/*
 * The hot path of a co-simulation step (see hot_path.h).
 *
 * The layer links no libpython: like pythonfmu's binary it uses the C API of
 * the interpreter already in the process, resolved here once with dlsym. Only
 * functions of CPython's stable ABI are used, and objects are only touched
 * through them (no struct layouts, no macros), so one binary serves every
 * supported CPython.
 *
 * The values are those the slave's own accessors give: an input is written
 * with setattr(core, attribute, float(value)) as the slave's setter does, at
 * the latest before Python next runs, and an output is read with
 * getattr(core, attribute) and converted by PyFloat_AsDouble as pythonfmu's
 * fmi2GetReal converts it, right after the step that set it; only pythonfmu's
 * calls (hot_path_sync) and the next step change a core between two steps.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>

#include "fmi2_checks.h"
#include "hot_path.h"

typedef void PyObj; /* a PyObject, opaque here */

/* The C API functions the hot path uses, from the process's interpreter. */
static struct {
    int (*gil_ensure)(void);
    void (*gil_release)(int);
    PyObj *(*import_module)(const char *);
    PyObj *(*get_attr_string)(PyObj *, const char *);
    PyObj *(*get_attr)(PyObj *, PyObj *);
    int (*set_attr)(PyObj *, PyObj *, PyObj *);
    PyObj *(*call_object)(PyObj *, PyObj *);
    PyObj *(*call_function_obj_args)(PyObj *, ...);
    PyObj *(*float_from_double)(double);
    double (*float_as_double)(PyObj *);
    int (*is_true)(PyObj *);
    PyObj *(*err_occurred)(void);
    void (*err_clear)(void);
    void (*err_fetch)(PyObj **, PyObj **, PyObj **);
    PyObj *(*repr)(PyObj *);
    const char *(*as_utf8)(PyObj *);
    ssize_t (*tuple_size)(PyObj *);
    PyObj *(*tuple_get_item)(PyObj *, ssize_t);
    long (*long_as_long)(PyObj *);
    ssize_t (*list_size)(PyObj *);
    PyObj *(*list_get_item)(PyObj *, ssize_t);
    int (*list_set_slice)(PyObj *, ssize_t, ssize_t, PyObj *);
    PyObj *(*as_encoded_string)(PyObj *, const char *, const char *);
    char *(*bytes_as_string)(PyObj *);
    void (*incref)(PyObj *);
    void (*decref)(PyObj *);
    PyObj *none;
    int found; /* every pointer above is set */
} py;

static pthread_once_t py_once = PTHREAD_ONCE_INIT;

static void resolve_python(void)
{
#define FIND(field, symbol) (*(void **)&py.field = dlsym(RTLD_DEFAULT, symbol))
    int found = FIND(gil_ensure, "PyGILState_Ensure") && FIND(gil_release, "PyGILState_Release")
                && FIND(import_module, "PyImport_ImportModule")
                && FIND(get_attr_string, "PyObject_GetAttrString") && FIND(get_attr, "PyObject_GetAttr")
                && FIND(set_attr, "PyObject_SetAttr") && FIND(call_object, "PyObject_CallObject")
                && FIND(call_function_obj_args, "PyObject_CallFunctionObjArgs")
                && FIND(float_from_double, "PyFloat_FromDouble") && FIND(float_as_double, "PyFloat_AsDouble")
                && FIND(is_true, "PyObject_IsTrue") && FIND(err_occurred, "PyErr_Occurred")
                && FIND(err_clear, "PyErr_Clear") && FIND(err_fetch, "PyErr_Fetch")
                && FIND(repr, "PyObject_Repr") && FIND(as_utf8, "PyUnicode_AsUTF8")
                && FIND(tuple_size, "PyTuple_Size") && FIND(tuple_get_item, "PyTuple_GetItem")
                && FIND(long_as_long, "PyLong_AsLong") && FIND(list_size, "PyList_Size")
                && FIND(list_get_item, "PyList_GetItem") && FIND(list_set_slice, "PyList_SetSlice")
                && FIND(as_encoded_string, "PyUnicode_AsEncodedString")
                && FIND(bytes_as_string, "PyBytes_AsString")
                && FIND(incref, "Py_IncRef") && FIND(decref, "Py_DecRef") && FIND(none, "_Py_NoneStruct");
#undef FIND
    py.found = found;
}

/* One Real variable kept in C. */
typedef struct {
    PyObj *attribute; /* its attribute on the core (a str, borrowed from HotPath.description) */
    double value;
    char known;       /* value is the variable's current value */
    char pending;     /* an input set by the host and not yet written into the core */
} Slot;

struct HotPath {
    PyObj *description; /* take_hot_path()'s tuple: holds everything below alive */
    PyObj *core, *do_step, *log_queue;
    size_t n_inputs, n_slots;  /* slots: the inputs, then the outputs */
    Slot *slots;
    size_t n_vr;               /* slot_of covers value references 0 .. n_vr - 1 */
    int *slot_of;              /* value reference -> slot, -1 for a variable not on the hot path */
    int pending;               /* some input is pending */
};

static Slot *slot(const HotPath *hot, fmi2ValueReference vr)
{
    return vr < hot->n_vr && hot->slot_of[vr] >= 0 ? &hot->slots[hot->slot_of[vr]] : NULL;
}

/* The items of a tuple of `n` entries (n < 0: any length) into items[]; its length, or -1. */
static ssize_t tuple_items(PyObj *tuple, ssize_t n, PyObj **items, ssize_t capacity)
{
    ssize_t size = tuple ? py.tuple_size(tuple) : -1;
    if (size < 0 || (n >= 0 && size != n) || size > capacity)
        return -1;
    for (ssize_t i = 0; i < size; ++i)
        items[i] = py.tuple_get_item(tuple, i);
    return size;
}

/* Add the (value reference, attribute) pairs of `pairs` as slots; 0, or -1 when they are not such pairs. */
static int add_slots(HotPath *hot, PyObj *pairs, size_t *count)
{
    PyObj *items[512], *pair[2];
    ssize_t n = tuple_items(pairs, -1, items, 512);
    if (n < 0)
        return -1;
    for (ssize_t i = 0; i < n; ++i) {
        if (tuple_items(items[i], 2, pair, 2) < 0)
            return -1;
        long vr = py.long_as_long(pair[0]);
        if (vr < 0 || (size_t)vr >= hot->n_vr || hot->slot_of[vr] >= 0 || !py.as_utf8(pair[1]))
            return -1;
        hot->slot_of[vr] = (int)hot->n_slots;
        hot->slots[hot->n_slots++] = (Slot){.attribute = pair[1]};
    }
    *count = (size_t)n;
    return 0;
}

/* Build the hot path from take_hot_path()'s tuple (the GIL held); NULL when it does not describe one. */
static HotPath *from_description(PyObj *description)
{
    PyObj *parts[5];
    if (tuple_items(description, 5, parts, 5) < 0)
        return NULL;
    HotPath *hot = calloc(1, sizeof *hot);
    if (!hot)
        return NULL;
    hot->description = description;
    hot->core = parts[0];
    hot->do_step = parts[1];
    hot->log_queue = parts[2];
    ssize_t n_in = py.tuple_size(parts[3]), n_out = py.tuple_size(parts[4]);
    size_t n_outputs = 0;
    hot->n_vr = 4096; /* value references beyond it are answered by pythonfmu */
    hot->slot_of = malloc(hot->n_vr * sizeof *hot->slot_of);
    hot->slots = n_in >= 0 && n_out >= 0 ? calloc((size_t)(n_in + n_out) + 1, sizeof *hot->slots) : NULL;
    if (hot->slot_of && hot->slots)
        for (size_t i = 0; i < hot->n_vr; ++i)
            hot->slot_of[i] = -1;
    if (!hot->slot_of || !hot->slots || add_slots(hot, parts[3], &hot->n_inputs) != 0
        || add_slots(hot, parts[4], &n_outputs) != 0 || py.list_size(hot->log_queue) < 0) {
        free(hot->slot_of);
        free(hot->slots);
        free(hot);
        return NULL;
    }
    return hot;
}

HotPath *hot_path_bind(const char *folder, const char *class_name)
{
    const char *switch_ = getenv(HOT_PATH_ENV);
    char module_name[256];
    if ((switch_ && strcmp(switch_, "0") == 0) || slave_module_name(folder, module_name, sizeof module_name) != 0)
        return NULL;
    pthread_once(&py_once, resolve_python);
    if (!py.found)
        return NULL;
    int gil = py.gil_ensure();
    HotPath *hot = NULL;
    PyObj *module = py.import_module(module_name);
    PyObj *cls = module ? py.get_attr_string(module, class_name) : NULL;
    PyObj *take = cls ? py.get_attr_string(cls, "take_hot_path") : NULL;
    PyObj *description = take ? py.call_object(take, NULL) : NULL;
    if (description && description != py.none)
        hot = from_description(description);
    if (!hot && description)
        py.decref(description);
    if (take)
        py.decref(take);
    if (cls)
        py.decref(cls);
    if (module)
        py.decref(module);
    py.err_clear(); /* a slave without a hot path (no take_hot_path) is not an error */
    py.gil_release(gil);
    return hot;
}

void hot_path_release(HotPath *hot)
{
    if (!hot)
        return;
    if (hot->description) {
        int gil = py.gil_ensure();
        py.decref(hot->description);
        py.gil_release(gil);
    }
    free(hot->slot_of);
    free(hot->slots);
    free(hot);
}

int hot_path_set_real(HotPath *hot, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    for (size_t i = 0; i < nvr; ++i) {
        const Slot *s = slot(hot, vr[i]);
        if (!s || s - hot->slots >= (ptrdiff_t)hot->n_inputs)
            return 0;
    }
    for (size_t i = 0; i < nvr; ++i) { /* in order: a value reference named twice keeps the last value */
        Slot *s = slot(hot, vr[i]);
        s->value = value[i];
        s->known = s->pending = 1;
    }
    hot->pending |= nvr > 0;
    return 1;
}

int hot_path_get_real(const HotPath *hot, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    for (size_t i = 0; i < nvr; ++i) {
        const Slot *s = slot(hot, vr[i]);
        if (!s || !s->known)
            return 0;
    }
    for (size_t i = 0; i < nvr; ++i)
        value[i] = slot(hot, vr[i])->value;
    return 1;
}

/*
 * The message pythonfmu logs for a Python exception in one of its calls
 * (`what` names the call as pythonfmu does), from the pending exception,
 * which is cleared. The GIL is held.
 */
static void exception_text(const char *what, char *text, size_t size)
{
    PyObj *type = NULL, *value = NULL, *traceback = NULL;
    py.err_fetch(&type, &value, &traceback);
    PyObj *repr = value ? py.repr(value) : NULL;
    const char *detail = repr ? py.as_utf8(repr) : NULL;
    snprintf(text, size, "Fatal py exception encountered: %s\n%s", what,
             detail ? detail : (value ? "" : "unknown error"));
    if (repr)
        py.decref(repr);
    py.err_clear();
    for (PyObj **o = (PyObj *[]){type, value, traceback}, **end = o + 3; o < end; ++o)
        if (*o)
            py.decref(*o);
}

/* setattr(core, attribute, float(value)) for every pending input (the GIL held); 0, or -1 with an exception. */
static int write_pending(HotPath *hot)
{
    for (size_t i = 0; i < hot->n_inputs && hot->pending; ++i) {
        Slot *s = &hot->slots[i];
        if (!s->pending)
            continue;
        PyObj *number = py.float_from_double(s->value);
        int failed = !number || py.set_attr(hot->core, s->attribute, number) != 0;
        if (number)
            py.decref(number);
        if (failed)
            return -1;
        s->pending = 0;
    }
    hot->pending = 0;
    return 0;
}

int hot_path_sync(HotPath *hot, int reads_only, char *fatal, size_t size)
{
    int result = 0;
    if (hot->pending) {
        int gil = py.gil_ensure();
        if (write_pending(hot) != 0) {
            exception_text("[setReal] PyObject_CallMethod", fatal, size);
            result = -1;
        }
        py.gil_release(gil);
    }
    if (!reads_only)
        for (size_t i = 0; i < hot->n_slots; ++i)
            hot->slots[i].known = hot->slots[i].pending = 0;
    return result;
}

/*
 * Read every kept variable back from the core after a step (the GIL held):
 * the outputs, and the inputs too, so that a value kept in C is the core's
 * whatever its step does. One that cannot be read is left to pythonfmu.
 */
static void read_values(HotPath *hot)
{
    for (size_t i = 0; i < hot->n_slots; ++i) {
        Slot *s = &hot->slots[i];
        PyObj *number = py.get_attr(hot->core, s->attribute);
        double value = number ? py.float_as_double(number) : -1.0;
        if (number)
            py.decref(number);
        s->known = !(value == -1.0 && py.err_occurred());
        if (s->known)
            s->value = value;
        else
            py.err_clear();
    }
}

/*
 * Pass the slave's queued log messages on and empty the queue, with the C API
 * calls of pythonfmu's clearLogBuffer in its order (the GIL held), so a host
 * gets what pythonfmu would give it, also while an exception is pending
 * (pythonfmu passes the messages on before it reads the exception).
 */
static void pass_on_messages(HotPath *hot, HotLogger logger, void *environment)
{
    ssize_t n = py.list_size(hot->log_queue);
    for (ssize_t i = 0; i < n; ++i) {
        PyObj *entry = py.list_get_item(hot->log_queue, i);
        PyObj *text = py.get_attr_string(entry, "msg"), *category = py.get_attr_string(entry, "category");
        PyObj *status = py.get_attr_string(entry, "status");
        long level = py.long_as_long(status);
        PyObj *text_bytes = py.as_encoded_string(text, "utf-8", NULL), *category_bytes = NULL;
        const char *message = py.bytes_as_string(text_bytes), *name = "";
        if (category != py.none) {
            category_bytes = py.as_encoded_string(category, "utf-8", NULL);
            name = py.bytes_as_string(category_bytes);
        }
        logger(environment, (fmi2Status)level, name && name[0] ? name : NULL, message ? message : "");
        for (PyObj **o = (PyObj *[]){text, category, status, text_bytes, category_bytes}, **end = o + 5; o < end; ++o)
            if (*o)
                py.decref(*o);
    }
    if (n > 0)
        py.list_set_slice(hot->log_queue, 0, n, NULL);
}

HotStep hot_path_do_step(HotPath *hot, double t, double h, HotLogger logger, void *environment, char *fatal,
                         size_t size)
{
    HotStep result;
    int gil = py.gil_ensure();
    if (write_pending(hot) != 0) {
        pass_on_messages(hot, logger, environment);
        exception_text("[setReal] PyObject_CallMethod", fatal, size);
        result = HOT_STEP_RAISED;
    } else {
        PyObj *time = py.float_from_double(t), *step = py.float_from_double(h);
        PyObj *returned = time && step ? py.call_function_obj_args(hot->do_step, time, step, NULL) : NULL;
        if (time)
            py.decref(time);
        if (step)
            py.decref(step);
        if (!returned) {
            pass_on_messages(hot, logger, environment);
            exception_text("[doStep] PyObject_CallMethod", fatal, size);
            result = HOT_STEP_RAISED;
        } else {
            int truth = py.is_true(returned);
            py.decref(returned);
            if (truth < 0)
                py.err_clear();
            result = truth ? HOT_STEP_TRUE : HOT_STEP_FALSE; /* pythonfmu: static_cast<bool>(-1) is true */
            read_values(hot);
            pass_on_messages(hot, logger, environment);
        }
    }
    py.gil_release(gil);
    return result;
}
