/*
 * The FrictionJoint core (plant.FrictionJoint) behind the NativeModel interface of
 * model.h: reset, step, get_state and set_state with the Python core's rules and
 * messages, and the sensing (plant/sensing.py) with Python's Mersenne Twister.
 */
#include "joint.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "pyfloat.h"
#include "pynumbers.h"

#define FIRST_SUBSTEP 1e-4 /* [s] first sub-step after reset */
#define N_COMMON 7         /* q, qd, h_sub, tau, tau_load, qdd, friction_torque */

void joint_fail(Failure *failure, const char *format, ...)
{
    va_list arguments;
    va_start(arguments, format);
    vsnprintf(failure->message, failure->size, format, arguments);
    va_end(arguments);
    longjmp(failure->jump, 1);
}

const char *repr(double x, char *buffer)
{
    py_float_repr(x, buffer, 32);
    return buffer;
}

double py_pow(double x, double y, Failure *failure)
{
    double r;
    if (pynum_pow(x, y, &r, failure->message, failure->size) != 0)
        longjmp(failure->jump, 1);
    return r;
}

double py_div(double a, double b, Failure *failure)
{
    double r;
    if (pynum_divide(a, b, &r, failure->message, failure->size) != 0)
        longjmp(failure->jump, 1);
    return r;
}

/* --- sensing (plant.sensing.Sensing.read) --- */

/* The readings of position q [rad] and velocity qd [rad/s] into the core and its outputs. */
static void sensing_read(FrictionJointCore *core, double q, double qd, Failure *failure)
{
    const FrictionJointParameters *p = &core->p;
    if (p->position_noise_std > 0.0)
        q = q + pyrandom_normalvariate(&core->generator, 0.0, p->position_noise_std);
    if (p->velocity_noise_std > 0.0)
        qd = qd + pyrandom_normalvariate(&core->generator, 0.0, p->velocity_noise_std);
    double r = p->encoder_resolution, q_measured = q;
    if (r != 0.0) {
        double x = q / r + 0.5;
        if (isnan(x))  /* math.floor refuses what has no integer */
            joint_fail(failure, "cannot convert float NaN to integer");
        if (isinf(x))
            joint_fail(failure, "cannot convert float infinity to integer");
        q_measured = r * floor(x);
    }
    core->q_measured = core->v.outputs.q_measured = q_measured;
    core->qd_measured = core->v.outputs.qd_measured = qd;
}

/* --- the NativeModel functions --- */

static void joint_init(void *instance)
{
    FrictionJointCore *core = instance;
    memset(core, 0, sizeof *core);
    core->v = FrictionJoint_START;
}

static int joint_reset(void *instance, char *message, size_t size)
{
    FrictionJointCore *core = instance;
    if (validate_parameters(&core->v.parameters, message, size) != 0)
        return -1;
    static const FrictionJointCore zero;
    FrictionJointCore work = zero;
    work.v = core->v;
    work.p = core->v.parameters; /* a private copy: edits take effect at the next reset */
    work.law = friction_law(work.p.friction_model);
    work.s.q = work.p.q0;
    work.s.v = work.p.qd0;
    work.s.h_sub = FIRST_SUBSTEP;
    pyrandom_seed(&work.generator, (unsigned long long)work.p.noise_seed);
    Failure failure = {.message = message, .size = size};
    if (setjmp(failure.jump))
        return -1; /* the core is unchanged */
    work.law->start(&work, &work.s);
    double tau_app = work.v.inputs.tau + work.v.inputs.tau_load;
    joint_update_outputs(&work, &work.s, tau_app, &work.v.outputs, &failure);
    sensing_read(&work, work.s.q, work.s.v, &failure);
    work.ready = 1;
    *core = work;
    return 0;
}

static int joint_step(void *instance, double h, char *message, size_t size)
{
    FrictionJointCore *core = instance;
    char text[32];
    if (!core->ready) {
        snprintf(message, size, "the joint has not been reset");
        return -1;
    }
    if (!(0.0 < h && h <= MAX_COMMUNICATION_STEP)) {
        snprintf(message, size, "h = %s is out of range: the communication step must be > 0 and <= 1.0 s",
                 repr(h, text));
        return -1;
    }
    double tau_app = core->v.inputs.tau + core->v.inputs.tau_load;
    if (!(-INFINITY < tau_app && tau_app < INFINITY)) {
        snprintf(message, size, "tau + tau_load = %s is out of range: the inputs must be finite",
                 repr(tau_app, text));
        return -1;
    }
    JointState work = core->s;
    JointOutputs out = core->v.outputs;
    Failure failure = {.message = message, .size = size};
    if (setjmp(failure.jump))
        return -1; /* a failed step leaves the core as it was */
    core->law->step(core, &work, h, tau_app, &out, &failure);
    core->s = work;
    core->v.outputs = out;
    /* As in Python, the readings come after the step has been committed. */
    sensing_read(core, core->s.q, core->s.v, &failure);
    return 0;
}

static size_t joint_state_length(const void *instance)
{
    const FrictionJointCore *core = instance;
    if (!core->ready)
        return 0; /* no state before the first reset */
    return 2 + N_COMMON + core->law->state_length(&core->p) + SENSING_STATE_LENGTH;
}

static void joint_get_state(const void *instance, double *state)
{
    const FrictionJointCore *core = instance;
    if (!core->ready)
        return;
    double *x = state;
    *x++ = STATE_VERSION;
    *x++ = core->law->number;
    *x++ = core->s.q;
    *x++ = core->s.v;
    *x++ = core->s.h_sub;
    *x++ = core->v.inputs.tau;
    *x++ = core->v.inputs.tau_load;
    *x++ = core->v.outputs.qdd;
    *x++ = core->v.outputs.friction_torque;
    core->law->get_state(&core->p, &core->s, x);
    x += core->law->state_length(&core->p);
    *x++ = core->q_measured;
    *x++ = core->qd_measured;
    for (int i = 0; i < PYRANDOM_WORDS; i++)
        *x++ = core->generator.words[i];
    *x++ = core->generator.index;
}

/* An entry as Python writes it: an integral value as an int (how such entries come), else a float. */
static const char *entry_repr(double x, char *buffer)
{
    if (isfinite(x) && x == floor(x) && fabs(x) < 1e17)
        snprintf(buffer, 32, "%.0f", x == 0.0 ? 0.0 : x);
    else
        py_float_repr(x, buffer, 32);
    return buffer;
}

/* StateLayout's field kinds: 'f' float, 'i' int, 'b' bool, 'a' any finite number. */
static const char *kind_problem(char kind, double x)
{
    switch (kind) {
    case 'i':
        return isfinite(x) && x == floor(x) ? NULL : "an integer";
    case 'b':
        return x == 0.0 || x == 1.0 ? NULL : "true or false";
    default:
        return isfinite(x) ? NULL : "a finite number";
    }
}

typedef struct {
    const char *name;
    char kind;
    size_t count;
} StateField;

static int refuse(char *message, size_t size, const char *format, ...) PRINTF_FORMAT(3, 4);
static int refuse(char *message, size_t size, const char *format, ...)
{
    va_list arguments;
    va_start(arguments, format);
    vsnprintf(message, size, format, arguments);
    va_end(arguments);
    return -1;
}

/* common.state.StateLayout.unpack's checks and Sensing.set_state's, in their order. */
static int check_state(const FrictionJointCore *core, const double *state, size_t length, char *message,
                       size_t size)
{
    const FrictionLaw *law = core->law;
    char text[32];
    if (length == 0)
        return refuse(message, size, "not a FrictionJoint state of layout version %d (empty)", STATE_VERSION);
    if (state[0] != STATE_VERSION)
        return refuse(message, size, "not a FrictionJoint state of layout version %d (first entry %s)",
                      STATE_VERSION, entry_repr(state[0], text));
    StateField fields[2 + N_COMMON + 2];
    size_t n_fields = 0;
    static const char *const common[N_COMMON] = {"q", "qd", "h_sub", "tau", "tau_load", "qdd", "friction_torque"};
    fields[n_fields++] = (StateField){"friction_model", 'i', 1};
    for (int i = 0; i < N_COMMON; i++)
        fields[n_fields++] = (StateField){common[i], 'f', 1};
    for (size_t i = 0; i < law->n_fields; i++)
        fields[n_fields++] = (StateField){law->fields[i].name, law->fields[i].kind,
                                          law->fields[i].per_element ? (size_t)core->p.gms_n_elements : 1};
    fields[n_fields++] = (StateField){"sensing", 'a', SENSING_STATE_LENGTH};
    size_t position = 1, expected = 1;
    char names[256];
    size_t used = 0;
    for (size_t k = 0; k < n_fields; k++) {
        expected += fields[k].count;
        used += (size_t)snprintf(names + used, sizeof names - used, "%s%s", k ? ", " : "", fields[k].name);
    }
    for (size_t k = 0; k < n_fields; k++) {
        const StateField *f = &fields[k];
        if (position + f->count > length)
            break;
        for (size_t i = 0; i < f->count; i++) {
            const char *problem = kind_problem(f->kind, state[position + i]);
            if (problem) {
                char where[64];
                if (f->count == 1 && !(k >= 2 + N_COMMON && law->fields[k - 1 - N_COMMON].per_element))
                    snprintf(where, sizeof where, "%s", f->name);
                else
                    snprintf(where, sizeof where, "%s[%zu]", f->name, i + 1);
                return refuse(message, size, "FrictionJoint state field %s = %s is not %s", where,
                              entry_repr(state[position + i], text), problem);
            }
        }
        if (k == 0 && state[position] != law->number)
            return refuse(message, size, "a FrictionJoint state with friction_model = %s given to one with "
                          "friction_model = %d", entry_repr(state[position], text), law->number);
        position += f->count;
    }
    if (length != expected)
        return refuse(message, size, "a FrictionJoint state of layout version %d has %zu entries (%s), this one %zu",
                      STATE_VERSION, expected, names, length);
    const double *words = state + length - (PYRANDOM_WORDS + 1);
    for (int i = 0; i < PYRANDOM_WORDS; i++)
        if (!(words[i] == floor(words[i]) && 0.0 <= words[i] && words[i] < 4294967296.0))
            return refuse(message, size, "noise generator word %d = %s is not a 32-bit unsigned integer", i,
                          entry_repr(words[i], text));
    double index = words[PYRANDOM_WORDS];
    if (!(index == floor(index) && 0.0 <= index && index <= PYRANDOM_WORDS))
        return refuse(message, size, "noise generator index = %s is not in 0..%d", entry_repr(index, text),
                      PYRANDOM_WORDS);
    int any = 0;
    for (int i = 0; i < PYRANDOM_WORDS; i++)
        any = any || words[i] != 0.0;
    if (!any)
        return refuse(message, size,
                      "noise generator words are all 0, which no seed gives (the generator would stall)");
    return 0;
}

static int joint_set_state(void *instance, const double *state, size_t length, char *message, size_t size)
{
    FrictionJointCore *core = instance;
    if (!core->ready)
        return refuse(message, size, "the joint has not been reset");
    if (check_state(core, state, length, message, size) != 0)
        return -1;
    FrictionJointCore copy = *core, *work = &copy; /* all or nothing */
    const double *x = state + 2;
    work->s.q = *x++;
    work->s.v = *x++;
    work->s.h_sub = *x++;
    work->v.inputs.tau = *x++;
    work->v.inputs.tau_load = *x++;
    double qdd = *x++, friction_torque = *x++;
    work->law->set_state(&work->p, x, &work->s);
    x += work->law->state_length(&work->p);
    work->q_measured = *x++;
    work->qd_measured = *x++;
    for (int i = 0; i < PYRANDOM_WORDS; i++)
        work->generator.words[i] = (uint32_t)*x++;
    work->generator.index = (int)*x++;
    Failure failure = {.message = message, .size = size};
    if (setjmp(failure.jump))
        return -1;
    joint_update_outputs(work, &work->s, work->v.inputs.tau + work->v.inputs.tau_load, &work->v.outputs, &failure);
    work->v.outputs.qdd = qdd;
    work->v.outputs.friction_torque = friction_torque;
    work->v.outputs.q_measured = work->q_measured;
    work->v.outputs.qd_measured = work->qd_measured;
    *core = *work;
    return 0;
}

const NativeModel FrictionJoint_MODEL = {
    .identifier = "FrictionJoint",
    .core_size = sizeof(FrictionJointCore),
    .start = &FrictionJoint_START,
    .variables_size = sizeof(FrictionJointVariables),
    .variables = FrictionJoint_VARIABLES,
    .n_variables = FRICTIONJOINT_N_VARIABLES,
    .init = joint_init,
    .reset = joint_reset,
    .step = joint_step,
    .state_length = joint_state_length,
    .get_state = joint_get_state,
    .set_state = joint_set_state,
};
