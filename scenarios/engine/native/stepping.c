/*
 * The master's stepping loop in C: one call steps a chunk of communication
 * points (scenarios/engine/stepping.py compiles it with gcc and drives it;
 * scenarios/engine/master.py has the same loop in Python, which runs when
 * this library is missing, and both give bit-identical results).
 *
 * It does exactly what Master._step does in either ordering, on the
 * same memory: the master's value store (one double per exchanged or recorded
 * value), its value-reference arrays and the FMUs' own fmi2SetReal,
 * fmi2DoStep and fmi2GetReal, reached through the pointers ctypes resolved.
 * Per step k, t = times[k] and h = steps[k] (the master's communication
 * points and step sizes), then per component in declared order (Gauss-Seidel)
 * or gathers first, then the calls (Jacobi):
 *
 *   gather: in_values[j] = store[in_source[j]], then each delay line of the
 *           component swaps in the value of `length` steps earlier;
 *   fmi2SetReal(in_vr, n_in, in_values)   when n_in > 0
 *   fmi2DoStep(t, h, fmi2True)
 *   fmi2GetReal(out_vr, n, out_values)    n = n_all on recorded rows
 *                                         ((k + 1) % decimation == 0), else n_every
 *
 * and after the step the whole store is copied to snapshots[k - k0]. Every
 * status is checked: on Discard, Error or Fatal the loop stops and reports
 * the component, the function and the status; the steps before k are done.
 *
 * No Python API is used, so the loop runs with or without the GIL (the
 * Python side calls it through ctypes.PyDLL only when every FMU is a
 * pythonfmu one). It does no arithmetic on the values it moves.
 */
#include <stddef.h>
#include <string.h>

#define SERVO_STEPPING_ABI 2 /* scenarios/stepping.py checks it: change it with the structures */

typedef int (*values_fn)(void *instance, const unsigned int *vr, size_t n, double *values);
typedef int (*do_step_fn)(void *instance, double t, double h, int no_state_reset);

typedef struct {
    void *instance;
    do_step_fn do_step;
    values_fn set_real; /* fmi2SetReal takes const double *: same ABI */
    values_fn get_real;
    const unsigned int *in_vr;
    double *in_values;      /* the component's input slice of the store */
    const long *in_source;  /* store index of each input's source */
    size_t n_in;
    const unsigned int *out_vr;
    double *out_values;     /* the component's output slice of the store */
    size_t n_every;         /* outputs fetched at every step */
    size_t n_all;           /* outputs fetched on recorded rows (n_every first) */
} Component;

typedef struct {
    long component; /* the line follows this component's gather */
    long slot;      /* store index of the delayed input */
    double *ring;   /* the last `length` values the input received from its source */
    long length;    /* the delay, in steps (>= 1) */
    long next;      /* the ring's oldest value, replaced at the next step */
} DelayLine;

typedef struct {
    Component *components;
    long n_components;
    DelayLine *delays;
    long n_delays;
    double *store;
    size_t n_store;
    const double *times; /* t_k [s], one per communication point */
    const double *steps; /* the step of doStep k [s], one per step */
    long decimation;
    int jacobi;
} Loop;

typedef struct {
    long component;
    long function; /* 0 fmi2SetReal, 1 fmi2DoStep, 2 fmi2GetReal */
    long status;
} Failure;

int servo_stepping_abi(void)
{
    return SERVO_STEPPING_ABI;
}

static void gather(const Loop *loop, long i)
{
    const Component *c = &loop->components[i];
    double *store = loop->store;
    for (size_t j = 0; j < c->n_in; ++j)
        c->in_values[j] = store[c->in_source[j]];
    for (long d = 0; d < loop->n_delays; ++d) {
        DelayLine *line = &loop->delays[d];
        if (line->component != i)
            continue;
        double received = store[line->slot];
        store[line->slot] = line->ring[line->next];
        line->ring[line->next] = received;
        line->next = (line->next + 1) % line->length;
    }
}

/* The calls of component i at step k; 0, or the failing status (failure filled in). */
static int call(const Loop *loop, long i, double t, double h, int row, Failure *failure)
{
    const Component *c = &loop->components[i];
    int status;
    if (c->n_in) {
        status = c->set_real(c->instance, c->in_vr, c->n_in, c->in_values);
        if (status > 1) {
            failure->component = i, failure->function = 0, failure->status = status;
            return status;
        }
    }
    status = c->do_step(c->instance, t, h, 1);
    if (status > 1) {
        failure->component = i, failure->function = 1, failure->status = status;
        return status;
    }
    size_t n_out = row ? c->n_all : c->n_every;
    if (n_out) {
        status = c->get_real(c->instance, c->out_vr, n_out, c->out_values);
        if (status > 1) {
            failure->component = i, failure->function = 2, failure->status = status;
            return status;
        }
    }
    return 0;
}

/*
 * Steps k0 .. k1-1; returns k1, or the step k whose call failed (failure says which).
 * snapshots holds (k1 - k0) rows of n_store doubles.
 */
long servo_step(Loop *loop, long k0, long k1, double *snapshots, Failure *failure)
{
    for (long k = k0; k < k1; ++k) {
        double t = loop->times[k], h = loop->steps[k];
        int row = (k + 1) % loop->decimation == 0;
        if (loop->jacobi) {
            for (long i = 0; i < loop->n_components; ++i)
                gather(loop, i);
            for (long i = 0; i < loop->n_components; ++i)
                if (call(loop, i, t, h, row, failure))
                    return k;
        } else {
            for (long i = 0; i < loop->n_components; ++i) {
                gather(loop, i);
                if (call(loop, i, t, h, row, failure))
                    return k;
            }
        }
        memcpy(snapshots + (size_t)(k - k0) * loop->n_store, loop->store, loop->n_store * sizeof(double));
    }
    return k1;
}
