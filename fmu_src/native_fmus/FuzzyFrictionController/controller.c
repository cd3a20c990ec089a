/*
 * FuzzyFrictionController's life cycle (controller/core.py): reset, the step's five
 * stages in Python's order, the saved state, and the table the FMI layer drives.
 */
#include "controller.h"
#include "pyfloat.h"
#include "pynumbers.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* The largest communication step accepted [s] (MAX_COMMUNICATION_STEP). */
#define MAX_COMMUNICATION_STEP 1.0
/* The layout version of the saved state (STATE_VERSION). */
#define STATE_VERSION 3
/* The saved state: the version, the mode, the controller's fields, then the mode's. */
static const char *const STATE_NAMES[] = {
    "q_ref", "qd_ref", "qdd_ref", "q", "qd", "tau", "z_hat", "friction_estimate", "tracking_error", "velocity",
    "filter_x", "q_prev", "h_prev", "filter_started", "eso_started", "eso_q_hat", "eso_v_hat", "eso_d_hat",
    "eso_gain_step",
};
#define IDENTITY_LENGTH 2
#define OWN_LENGTH (sizeof STATE_NAMES / sizeof STATE_NAMES[0])
#define OWNER "FuzzyFrictionController"

typedef FuzzyFrictionControllerCore Core;

/* _initial_state(z_hat0) of a configured controller. */
static void initial_state(Core *c, double z_hat0)
{
    c->v.outputs.tau = 0.0;
    c->v.outputs.z_hat = z_hat0;
    c->v.outputs.friction_estimate = 0.0;
    c->v.outputs.tracking_error = 0.0;
    c->velocity = 0.0;
    c->filter_x = 0.0;
    c->q_prev = 0.0;
    c->h_prev = 0.0;
    c->filter_started = 0;
    c->eso_started = 0;
    memset(c->eso_state, 0, sizeof c->eso_state);
    c->eso_gain_step = 0.0;
    memset(c->eso_gain, 0, sizeof c->eso_gain);
    memset(c->mode_state, 0, sizeof c->mode_state);
    c->mode_state[0] = z_hat0; /* Compensation.initial_state: (z_hat0,) or (z_hat0, 0.0, 0.0) */
}

static void init(void *core)
{
    Core *c = core;
    memset(c, 0, sizeof *c);
    c->v = FuzzyFrictionController_START;
    initial_state(c, c->v.parameters.z_hat0);
}

/* _configure(): validate, pick the mode, keep what the step reads. */
static int configure(Core *c, char *message, size_t size)
{
    const FuzzyFrictionControllerParameters *p = &c->v.parameters;
    if (ffc_validate(p, message, size) != 0)
        return -1;
    c->mode = ffc_mode(p->mode);
    memset(&c->compensation, 0, sizeof c->compensation);
    c->mode->configure(&c->compensation, p);
    c->J = p->J;
    c->K = p->K;
    c->lambda = p->lambda;
    c->tau_max = p->tau_max;
    c->velocity_source = p->velocity_source;
    c->wc = 2.0 * PY_MATH_PI * p->velocity_filter_cutoff;
    c->eso = p->disturbance_observer == 1;
    c->eso_bandwidth = p->disturbance_bandwidth;
    c->configured = 1;
    return 0;
}

static int reset(void *core, char *message, size_t size)
{
    Core *c = core;
    if (configure(c, message, size) != 0)
        return -1;
    initial_state(c, c->v.parameters.z_hat0);
    return 0;
}

/* _non_finite_input(): the inputs that are not finite, or all of them when only their sum overflows. */
static int non_finite_input(const Core *c, char *message, size_t size)
{
    static const char *const names[] = {"q_ref", "qd_ref", "qdd_ref", "q", "qd"};
    const double values[] = {c->v.inputs.q_ref, c->v.inputs.qd_ref, c->v.inputs.qdd_ref, c->v.inputs.q,
                             c->v.inputs.qd};
    int any = 0;
    for (int i = 0; i < 5; i++)
        any |= !isfinite(values[i]);
    char text[400] = "", number[40];
    size_t used = 0;
    for (int i = 0; i < 5; i++) {
        if (any && isfinite(values[i]))
            continue;
        py_float_repr(values[i], number, sizeof number);
        used += snprintf(text + used, sizeof text - used, "%s%s = %s", used ? ", " : "", names[i], number);
    }
    snprintf(message, size, "%s: out of range, the inputs must be finite", text);
    return -1;
}

static int step(void *core, double h, char *message, size_t size)
{
    Core *c = core;
    char a[40], b[40], d[40], e_text[40];
    if (!(0.0 < h && h <= MAX_COMMUNICATION_STEP)) {
        py_float_repr(h, a, sizeof a);
        py_float_repr(MAX_COMMUNICATION_STEP, b, sizeof b);
        snprintf(message, size, "h = %s is out of range: the communication step must be > 0 and <= %s s", a, b);
        return -1;
    }
    const double q_ref = c->v.inputs.q_ref, qd_ref = c->v.inputs.qd_ref, qdd_ref = c->v.inputs.qdd_ref;
    const double q = c->v.inputs.q;
    const double inputs = q_ref + qd_ref + qdd_ref + q + c->v.inputs.qd; /* finite only when every term is */
    if (!(-INFINITY < inputs && inputs < INFINITY))
        return non_finite_input(c, message, size);
    if (!c->configured && reset(c, message, size) != 0)
        return -1;

    /* (1) The samples at t; the new state goes to locals, committed in (5). */
    double filter_x = c->filter_x;
    int filter_started = c->filter_started;
    double eso_state[3] = {0.0, 0.0, 0.0};
    if (c->eso) { /* correct the prediction with the position innovation */
        if (!c->eso_started) {
            eso_state[0] = q;
        } else {
            ffc_eso_correct(c->eso_state, q, c->eso_gain, eso_state);
        }
    }
    double v;
    if (c->velocity_source == 1) {
        v = c->v.inputs.qd;
    } else if (c->velocity_source == 3) {
        v = eso_state[1];
    } else {
        double wc = c->wc;
        if (filter_started) {
            if (c->h_prev > 0.0) { /* laws.ramp_filter_step */
                double y = wc * c->h_prev, em1, weight;
                if (pynum_expm1(-y, &em1, message, size) != 0 || ffc_ramp_weight(-y, &weight, message, size) != 0)
                    return -1;
                filter_x = filter_x + em1 * (filter_x - c->q_prev) + (q - c->q_prev) * y * weight;
            }
        } else {
            filter_x = q; /* start at rest */
            filter_started = 1;
        }
        v = wc * (q - filter_x);
    }
    double e = q_ref - q;
    double r = qd_ref - v + c->lambda * e;

    /* (2) The mode: its friction compensation and its state at t + h. */
    double friction, z_hat, mode_state[FFC_MAX_MODE_STATE];
    memcpy(mode_state, c->mode_state, sizeof mode_state);
    if (c->mode->compensate(&c->compensation, c->mode_state, v, r, qd_ref, h, &friction, &z_hat, mode_state,
                            message, size) != 0)
        return -1;
    double tau = c->J * qdd_ref + c->K * r;
    tau += friction;
    if (c->eso)
        tau -= eso_state[2]; /* the lumped disturbance estimate d_hat */

    /* (3) The applied torque, saturated; the disturbance observer predicts with it. */
    double tau_max = c->tau_max;
    if (tau_max > 0.0) {
        if (tau > tau_max)
            tau = tau_max;
        else if (tau < -tau_max)
            tau = -tau_max;
    }
    double eso_next[3] = {0.0, 0.0, 0.0}, eso_gain[3];
    memcpy(eso_gain, c->eso_gain, sizeof eso_gain);
    if (c->eso) {
        if (h != c->eso_gain_step && ffc_eso_gains(c->eso_bandwidth, h, c->J, eso_gain, message, size) != 0)
            return -1;
        ffc_eso_predict(eso_state, tau, friction, h, c->J, eso_next);
        double total = pynum_sum(eso_next, 3);
        if (!(-INFINITY < total && total < INFINITY)) {
            py_float_repr(eso_state[2], a, sizeof a);
            py_float_repr(q, b, sizeof b);
            snprintf(message, size, "the disturbance observer overflows (d_hat = %s N.m) at q = %s rad: the inputs, "
                     "the gains or disturbance_bandwidth are far out of scale", a, b);
            return -1;
        }
    }

    /* (4) tau may be clipped to tau_max: the other outputs and the states are checked too. */
    double check = tau + mode_state[0] + z_hat + friction + e + v + filter_x;
    if (!(-INFINITY < check && check < INFINITY)) {
        py_float_repr(tau, a, sizeof a);
        py_float_repr(z_hat, b, sizeof b);
        py_float_repr(q, d, sizeof d);
        py_float_repr(q_ref, e_text, sizeof e_text);
        snprintf(message, size, "the controller's torque or friction estimate overflows (tau = %s N.m, z_hat = %s "
                 "rad) at q = %s rad, q_ref = %s rad: the inputs or the gains are far out of scale", a, b, d, e_text);
        return -1;
    }

    /* (5) Commit: nothing above changed the controller. */
    if (c->velocity_source != 1) { /* the measured velocity leaves the filter as it is */
        c->filter_x = filter_x;
        c->filter_started = filter_started;
        c->q_prev = q;
        c->h_prev = h;
    }
    memcpy(c->mode_state, mode_state, sizeof mode_state);
    if (c->eso) {
        memcpy(c->eso_state, eso_next, sizeof eso_next);
        c->eso_started = 1;
        memcpy(c->eso_gain, eso_gain, sizeof eso_gain);
        c->eso_gain_step = h;
    }
    c->velocity = v;
    c->v.outputs.tau = tau;
    c->v.outputs.z_hat = z_hat;
    c->v.outputs.friction_estimate = friction;
    c->v.outputs.tracking_error = e;
    return 0;
}

/* -- the saved state: version, mode, the fields of _STATE, the mode's Compensation.STATE -- */

/* The mode whose state get_state writes: the configured one (the parameters' before a first reset,
 * which get_state is not meant for). */
static const FfcMode *saved_mode(const Core *c)
{
    if (c->configured)
        return c->mode;
    const FfcMode *mode = ffc_mode(c->v.parameters.mode);
    return mode ? mode : ffc_mode(1);
}

static size_t state_length(const void *core)
{
    return IDENTITY_LENGTH + OWN_LENGTH + saved_mode(core)->state_length;
}

static void get_state(const void *core, double *state)
{
    const Core *c = core;
    const double own[] = {
        c->v.inputs.q_ref, c->v.inputs.qd_ref, c->v.inputs.qdd_ref, c->v.inputs.q, c->v.inputs.qd,
        c->v.outputs.tau, c->v.outputs.z_hat, c->v.outputs.friction_estimate, c->v.outputs.tracking_error,
        c->velocity, c->filter_x, c->q_prev, c->h_prev, c->filter_started ? 1.0 : 0.0,
        c->eso_started ? 1.0 : 0.0,
        c->eso_started ? c->eso_state[0] : 0.0, c->eso_started ? c->eso_state[1] : 0.0,
        c->eso_started ? c->eso_state[2] : 0.0, c->eso_gain_step,
    };
    state[0] = STATE_VERSION;
    const FfcMode *mode = saved_mode(c);
    state[1] = mode->number;
    memcpy(state + IDENTITY_LENGTH, own, sizeof own);
    memcpy(state + IDENTITY_LENGTH + OWN_LENGTH, c->mode_state, mode->state_length * sizeof(double));
}

/* StateLayout.problem() of the flattened state: 0, or -1 with its sentence. */
static int state_problem(const FfcMode *mode, const double *state, size_t length, char *message, size_t size)
{
    size_t expected = IDENTITY_LENGTH + OWN_LENGTH + mode->state_length;
    int version_ok = length > 0 && state[0] == STATE_VERSION;
    int mode_ok = length > 1 && state[1] == mode->number;
    if (!version_ok || !mode_ok) {
        char version[40] = "None", number[40] = "None";
        if (length > 0)
            pynum_number_repr(state[0], version, sizeof version);
        if (length > 1)
            pynum_number_repr(state[1], number, sizeof number);
        snprintf(message, size, "not a state of this " OWNER " (state_of '" OWNER "', version %d, mode %d): it has "
                 "state_of '" OWNER "', version %s, mode %s", STATE_VERSION, mode->number, version, number);
        return -1;
    }
    if (length < expected) {
        char missing[600] = "";
        size_t used = 0;
        for (size_t i = length; i < expected; i++) {
            size_t k = i - IDENTITY_LENGTH;
            const char *name = k < OWN_LENGTH ? STATE_NAMES[k] : mode->state_names[k - OWN_LENGTH];
            used += snprintf(missing + used, sizeof missing - used, "%s%s", used ? ", " : "", name);
        }
        snprintf(message, size, "a " OWNER " state with the entries %s missing and none unknown", missing);
        return -1;
    }
    if (length > expected) {
        snprintf(message, size, "a " OWNER " state of mode %d has %zu values, not %zu: it is not a state of this "
                 "mode and layout version", mode->number, length, expected);
        return -1;
    }
    static const size_t flags[] = {13, 14}; /* filter_started, eso_started: true or false */
    for (size_t i = 0; i < 2; i++) {
        double x = state[IDENTITY_LENGTH + flags[i]];
        if (x != 0.0 && x != 1.0) {
            char text[40];
            py_float_repr(x, text, sizeof text);
            snprintf(message, size, OWNER " state entry %s = %s is not true or false", STATE_NAMES[flags[i]], text);
            return -1;
        }
    }
    return 0;
}

static int set_state(void *core, const double *state, size_t length, char *message, size_t size)
{
    Core *c = core;
    const FuzzyFrictionControllerParameters *p = &c->v.parameters;
    if (ffc_validate(p, message, size) != 0)
        return -1;
    if (state_problem(ffc_mode(p->mode), state, length, message, size) != 0)
        return -1;
    configure(c, message, size); /* validated above: cannot refuse */
    const double *own = state + IDENTITY_LENGTH;
    c->v.inputs.q_ref = own[0];
    c->v.inputs.qd_ref = own[1];
    c->v.inputs.qdd_ref = own[2];
    c->v.inputs.q = own[3];
    c->v.inputs.qd = own[4];
    c->v.outputs.tau = own[5];
    c->v.outputs.z_hat = own[6];
    c->v.outputs.friction_estimate = own[7];
    c->v.outputs.tracking_error = own[8];
    c->velocity = own[9];
    c->filter_x = own[10];
    c->q_prev = own[11];
    c->h_prev = own[12];
    c->filter_started = own[13] != 0.0;
    c->eso_started = own[14] != 0.0;
    c->eso_state[0] = own[15];
    c->eso_state[1] = own[16];
    c->eso_state[2] = own[17];
    c->eso_gain_step = own[18];
    memset(c->mode_state, 0, sizeof c->mode_state);
    memcpy(c->mode_state, own + OWN_LENGTH, c->mode->state_length * sizeof(double));
    if (c->eso && c->eso_gain_step > 0.0) {
        /* the gains of that step; refused as in Python, after the fields are restored */
        if (ffc_eso_gains(c->eso_bandwidth, c->eso_gain_step, c->J, c->eso_gain, message, size) != 0)
            return -1;
    }
    return 0;
}

const NativeModel FuzzyFrictionController_MODEL = {
    .identifier = "FuzzyFrictionController",
    .core_size = sizeof(Core),
    .start = &FuzzyFrictionController_START,
    .variables_size = sizeof(FuzzyFrictionControllerVariables),
    .variables = FuzzyFrictionController_VARIABLES,
    .n_variables = FUZZYFRICTIONCONTROLLER_N_VARIABLES,
    .init = init,
    .reset = reset,
    .step = step,
    .state_length = state_length,
    .get_state = get_state,
    .set_state = set_state,
};
