/*
 * ReferenceTrajectory (controller/trajectory.py): TrajectoryParameters.validate(), the five
 * profiles with their analytic derivatives, the time kept by compensated summation, the
 * saved state, and the table the FMI layer drives.
 */
#include "trajectory.h"
#include "parameter_checks.h"
#include "pyfloat.h"
#include "pynumbers.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#define OWNER "TrajectoryParameters"
#define MAX_COMMUNICATION_STEP 1.0 /* [s] */
#define STATE_VERSION 2
#define STATE_LENGTH 7 /* version, time, carry, q_ref, qd_ref, qdd_ref, tau_ref */
#define TWO_PI (2.0 * PY_MATH_PI)

typedef ReferenceTrajectoryCore Core;
typedef ReferenceTrajectoryParameters Parameters;

/* -- TrajectoryParameters.validate() -- */

#define AT(member) offsetof(Parameters, member)
#define REAL(member) #member, PARAMETER_REAL, AT(member), 1
#define INTEGER(member) #member, PARAMETER_INTEGER, AT(member), 1
#define NONE 0, 0, 0, 0.0, 0.0, NULL
#define POSITIVE 1, 1, 0, 0.0, 0.0, "> 0"

static const ParameterField FIELDS[] = {
    {INTEGER(profile), 1, 0, 1, 1, 5, "1 (paper), 2 (sine), 3 (segments), 4 (torque triangle), 5 (step)"},
    {REAL(amplitude), NONE},
    {REAL(frequency), POSITIVE},
    {REAL(envelope_ratio), POSITIVE},
    {REAL(offset), NONE},
    {INTEGER(n_segments), 1, 0, 1, 1, TRAJECTORY_MAX_SEGMENTS, "1..16"},
    {"segment_velocity", PARAMETER_REAL_ARRAY, AT(segment_velocity), TRAJECTORY_MAX_SEGMENTS, NONE},
    {REAL(segment_duration), POSITIVE},
    {REAL(transition_time), 1, 0, 0, 0.0, 0.0, ">= 0"},
    {REAL(torque_amplitude), NONE},
    {REAL(torque_period), POSITIVE},
    {REAL(step_height), NONE},
    {REAL(step_time), NONE},
};

static int validate(const Parameters *p, char *message, size_t size)
{
    if (check_parameter_fields(p, FIELDS, sizeof FIELDS / sizeof FIELDS[0], OWNER, message, size) != 0)
        return -1;
    /* the array always holds TRAJECTORY_MAX_SEGMENTS >= n_segments entries */
    if (!(0.0 <= p->transition_time && p->transition_time <= p->segment_duration)) {
        char allowed[80], duration[40];
        py_float_repr(p->segment_duration, duration, sizeof duration);
        snprintf(allowed, sizeof allowed, "0 .. segment_duration = %s", duration);
        return fail_real_parameter(OWNER, "transition_time", p->transition_time, allowed, message, size);
    }
    return 0;
}

/* -- the profiles -- */

/* _segment_displacement: displacement [rad] after tau s into a segment going from v0 to v1. */
static double segment_displacement(const Core *c, double v0, double v1, double tau)
{
    double tr = c->transition;
    if (tau < tr) {
        double x = tau / tr;
        return v0 * tau + (v1 - v0) * tr * x * x * x * (1.0 - 0.5 * x);
    }
    return v0 * tr + 0.5 * (v1 - v0) * tr + v1 * (tau - tr);
}

static int configure(Core *c, char *message, size_t size)
{
    const Parameters *p = &c->v.parameters;
    if (validate(p, message, size) != 0)
        return -1;
    c->profile = p->profile;
    c->amplitude = p->amplitude;
    c->frequency = p->frequency;
    c->envelope_ratio = p->envelope_ratio;
    c->offset = p->offset;
    c->torque_amplitude = p->torque_amplitude;
    c->torque_period = p->torque_period;
    c->step_height = p->step_height;
    c->step_time = p->step_time;
    int n = p->n_segments;
    c->duration = p->segment_duration;
    c->transition = p->transition_time;
    for (int k = 0; k < n; k++)
        c->segment_velocity[k] = p->segment_velocity[k];
    c->segment_velocity[n] = 0.0; /* segment n: the final return to rest */
    c->segment_start_velocity[0] = 0.0;
    for (int k = 1; k <= n; k++)
        c->segment_start_velocity[k] = c->segment_velocity[k - 1];
    c->segment_position[0] = 0.0;
    for (int k = 0; k < n; k++)
        c->segment_position[k + 1] = c->segment_position[k] + segment_displacement(
            c, c->segment_start_velocity[k], c->segment_velocity[k], c->duration);
    c->n_segments = n;
    c->configured = 1;
    return 0;
}

/* paper_profile: eq. 13, q = A sin(a t) sin(b t), a = 2 pi f, b = a / N. */
static int paper_profile(double t, double amplitude, double frequency, double envelope_ratio, double out[3],
                         char *message, size_t size)
{
    double a = TWO_PI * frequency;
    double b = a / envelope_ratio;
    double sa, ca, sb, cb;
    if (pynum_sin(a * t, &sa, message, size) != 0 || pynum_cos(a * t, &ca, message, size) != 0
        || pynum_sin(b * t, &sb, message, size) != 0 || pynum_cos(b * t, &cb, message, size) != 0)
        return -1;
    out[0] = amplitude * sa * sb;
    out[1] = amplitude * (a * ca * sb + b * sa * cb);
    out[2] = amplitude * (2.0 * a * b * ca * cb - (a * a + b * b) * sa * sb);
    return 0;
}

/* sine_profile: q = A sin(2 pi f t). */
static int sine_profile(double t, double amplitude, double frequency, double out[3], char *message, size_t size)
{
    double a = TWO_PI * frequency;
    double s, c;
    if (pynum_sin(a * t, &s, message, size) != 0)
        return -1;
    out[0] = amplitude * s;
    if (pynum_cos(a * t, &c, message, size) != 0)
        return -1;
    out[1] = amplitude * a * c;
    out[2] = -amplitude * a * a * s;
    return 0;
}

/* triangle_wave: 0 rising, peak amplitude at period / 4. */
static double triangle_wave(double t, double amplitude, double period)
{
    double phase = pynum_modulo(t / period, 1.0);
    if (phase < 0.25)
        return 4.0 * amplitude * phase;
    if (phase < 0.75)
        return amplitude * (2.0 - 4.0 * phase);
    return amplitude * (4.0 * phase - 4.0);
}

/* evaluate(t): (q_ref, qd_ref, qdd_ref, tau_ref) at t. */
static int evaluate(const Core *c, double t, double out[4], char *message, size_t size)
{
    out[3] = 0.0;
    switch (c->profile) {
    case 1:
        if (paper_profile(t, c->amplitude, c->frequency, c->envelope_ratio, out, message, size) != 0)
            return -1;
        out[0] = c->offset + out[0];
        return 0;
    case 2:
        if (sine_profile(t, c->amplitude, c->frequency, out, message, size) != 0)
            return -1;
        out[0] = c->offset + out[0];
        return 0;
    case 3: {
        if (t < 0.0) {
            out[0] = c->offset;
            out[1] = out[2] = 0.0;
            return 0;
        }
        double segments = t / c->duration;
        long long k;
        if (!isfinite(segments))
            return pynum_int(segments, &k, message, size); /* int() refuses it */
        /* int(segments), capped at the return to rest (a quotient beyond it is capped without converting) */
        k = segments >= c->n_segments + 1.0 ? c->n_segments : (long long)segments;
        if (k > c->n_segments)
            k = c->n_segments;
        double tau = t - k * c->duration;
        if (tau < 0.0) { /* rounding of t / duration */
            k -= 1;
            tau = t - k * c->duration;
        }
        double v0 = c->segment_start_velocity[k], v1 = c->segment_velocity[k];
        out[0] = c->offset + c->segment_position[k] + segment_displacement(c, v0, v1, tau);
        double tr = c->transition;
        if (tau < tr) {
            double x = tau / tr;
            out[1] = v0 + (v1 - v0) * x * x * (3.0 - 2.0 * x);
            out[2] = (v1 - v0) * 6.0 * x * (1.0 - x) / tr;
        } else {
            out[1] = v1;
            out[2] = 0.0;
        }
        return 0;
    }
    case 4:
        out[0] = c->offset;
        out[1] = out[2] = 0.0;
        out[3] = triangle_wave(t, c->torque_amplitude, c->torque_period);
        return 0;
    default: /* 5 */
        out[0] = t >= c->step_time ? c->offset + c->step_height : c->offset;
        out[1] = out[2] = 0.0;
        return 0;
    }
}

/* The parameters a profile's outputs depend on, as the message names them (_PROFILE_PARAMETERS). */
static void used_parameters(const Core *c, char *text, size_t size)
{
    const Parameters *p = &c->v.parameters;
    char a[40], b[40], d[40], e[40];
    py_float_repr(p->offset, e, sizeof e);
    switch (c->profile) {
    case 1:
        py_float_repr(p->amplitude, a, sizeof a);
        py_float_repr(p->frequency, b, sizeof b);
        py_float_repr(p->envelope_ratio, d, sizeof d);
        snprintf(text, size, "amplitude = %s, frequency = %s, envelope_ratio = %s, offset = %s", a, b, d, e);
        return;
    case 2:
        py_float_repr(p->amplitude, a, sizeof a);
        py_float_repr(p->frequency, b, sizeof b);
        snprintf(text, size, "amplitude = %s, frequency = %s, offset = %s", a, b, e);
        return;
    case 3: {
        char list[16 * 28] = "";
        size_t used = 0;
        for (int i = 0; i < TRAJECTORY_MAX_SEGMENTS; i++) {
            py_float_repr(p->segment_velocity[i], a, sizeof a);
            used += snprintf(list + used, sizeof list - used, "%s%s", i ? ", " : "", a);
        }
        py_float_repr(p->segment_duration, b, sizeof b);
        py_float_repr(p->transition_time, d, sizeof d);
        snprintf(text, size, "segment_velocity = [%s], segment_duration = %s, transition_time = %s, offset = %s",
                 list, b, d, e);
        return;
    }
    case 4:
        py_float_repr(p->torque_amplitude, a, sizeof a);
        py_float_repr(p->torque_period, b, sizeof b);
        snprintf(text, size, "torque_amplitude = %s, torque_period = %s, offset = %s", a, b, e);
        return;
    default:
        py_float_repr(p->step_height, a, sizeof a);
        snprintf(text, size, "step_height = %s, offset = %s", a, e);
        return;
    }
}

/* _finite_outputs(t): evaluate, refused when an output is not finite. */
static int finite_outputs(const Core *c, double t, double out[4], char *message, size_t size)
{
    if (evaluate(c, t, out, message, size) != 0)
        return -1;
    double total = pynum_sum(out, 4);
    if (-INFINITY < total && total < INFINITY)
        return 0;
    char time[40], values[4][40], used[900];
    py_float_repr(t, time, sizeof time);
    for (int i = 0; i < 4; i++)
        py_float_repr(out[i], values[i], sizeof values[i]);
    used_parameters(c, used, sizeof used);
    snprintf(message, size, "ReferenceTrajectory: the outputs at t = %s s are not finite (%s, %s, %s, %s); profile %d "
             "uses %s: bring them to a physical scale", time, values[0], values[1], values[2], values[3], c->profile,
             used);
    return -1;
}

static void set_outputs(Core *c, const double out[4])
{
    c->v.outputs.q_ref = out[0];
    c->v.outputs.qd_ref = out[1];
    c->v.outputs.qdd_ref = out[2];
    c->v.outputs.tau_ref = out[3];
}

/* -- the life cycle -- */

static void init(void *core)
{
    Core *c = core;
    memset(c, 0, sizeof *c);
    c->v = ReferenceTrajectory_START;
}

static void set_start_time(void *core, double start_time)
{
    ((Core *)core)->start_time = start_time;
}

static int reset(void *core, char *message, size_t size)
{
    Core *c = core;
    double start_time = c->start_time;
    if (!isfinite(start_time)) {
        char text[40];
        py_float_repr(start_time, text, sizeof text);
        snprintf(message, size, "ReferenceTrajectory: start_time = %s is invalid; allowed: finite", text);
        return -1;
    }
    if (configure(c, message, size) != 0)
        return -1;
    c->time = start_time; /* set before the outputs are checked, as in Python */
    c->carry = 0.0;
    double out[4];
    if (finite_outputs(c, start_time, out, message, size) != 0)
        return -1;
    set_outputs(c, out);
    return 0;
}

static int step(void *core, double h, char *message, size_t size)
{
    Core *c = core;
    if (!(0.0 < h && h <= MAX_COMMUNICATION_STEP)) {
        char a[40], b[40];
        py_float_repr(h, a, sizeof a);
        py_float_repr(MAX_COMMUNICATION_STEP, b, sizeof b);
        snprintf(message, size, "h = %s is out of range: the communication step must be > 0 and <= %s s", a, b);
        return -1;
    }
    if (!c->configured && configure(c, message, size) != 0) /* evaluate's first call configures */
        return -1;
    /* Kahan summation: the rounding of each addition is carried to the next. */
    double y = h - c->carry;
    double t = c->time + y;
    double out[4];
    if (finite_outputs(c, t, out, message, size) != 0)
        return -1;
    c->carry = (t - c->time) - y;
    c->time = t;
    set_outputs(c, out);
    return 0;
}

/* -- the saved state: version, time, carry and the outputs -- */

static size_t state_length(const void *core)
{
    (void)core;
    return STATE_LENGTH;
}

static void get_state(const void *core, double *state)
{
    const Core *c = core;
    const double values[STATE_LENGTH] = {STATE_VERSION, c->time, c->carry, c->v.outputs.q_ref, c->v.outputs.qd_ref,
                                         c->v.outputs.qdd_ref, c->v.outputs.tau_ref};
    memcpy(state, values, sizeof values);
}

static const char *const STATE_NAMES[STATE_LENGTH - 1] = {"time", "carry", "q_ref", "qd_ref", "qdd_ref", "tau_ref"};

static int set_state(void *core, const double *state, size_t length, char *message, size_t size)
{
    Core *c = core;
    if (length == 0 || state[0] != STATE_VERSION) {
        char version[40] = "None";
        if (length > 0)
            pynum_number_repr(state[0], version, sizeof version);
        snprintf(message, size, "not a state of this ReferenceTrajectory (state_of 'ReferenceTrajectory', version %d): "
                 "it has state_of 'ReferenceTrajectory', version %s", STATE_VERSION, version);
        return -1;
    }
    if (length < STATE_LENGTH) {
        char missing[200] = "";
        size_t used = 0;
        for (size_t i = length; i < STATE_LENGTH; i++)
            used += snprintf(missing + used, sizeof missing - used, "%s%s", used ? ", " : "", STATE_NAMES[i - 1]);
        snprintf(message, size, "a ReferenceTrajectory state with the entries %s missing and none unknown", missing);
        return -1;
    }
    if (length > STATE_LENGTH) {
        snprintf(message, size, "a ReferenceTrajectory state has %zu values, not %d: it is not a state of this "
                 "layout version", length, STATE_LENGTH);
        return -1;
    }
    if (configure(c, message, size) != 0)
        return -1;
    c->time = state[1];
    c->carry = state[2];
    c->v.outputs.q_ref = state[3];
    c->v.outputs.qd_ref = state[4];
    c->v.outputs.qdd_ref = state[5];
    c->v.outputs.tau_ref = state[6];
    return 0;
}

const NativeModel ReferenceTrajectory_MODEL = {
    .identifier = "ReferenceTrajectory",
    .core_size = sizeof(Core),
    .start = &ReferenceTrajectory_START,
    .variables_size = sizeof(ReferenceTrajectoryVariables),
    .variables = ReferenceTrajectory_VARIABLES,
    .n_variables = REFERENCETRAJECTORY_N_VARIABLES,
    .init = init,
    .reset = reset,
    .step = step,
    .state_length = state_length,
    .get_state = get_state,
    .set_state = set_state,
    .set_start_time = set_start_time,
};
