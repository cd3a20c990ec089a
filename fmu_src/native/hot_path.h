/*
 * The hot path of a co-simulation step (hot_path.c): the Real inputs a host
 * sets and the Real outputs it reads are kept in C, and fmi2DoStep makes one
 * Python call, the slave's own do_step.
 *
 * pythonfmu answers every fmi2SetReal, fmi2GetReal and fmi2DoStep with a
 * Python method looked up by name, argument lists built for the call and the
 * slave's per-value table lookups in Python. A servo-cosim slave
 * (fmu_src/core_slave.py, CoreSlave.take_hot_path) declares which Real
 * variables are plain attributes of its core object; for those the layer
 * (fmi2_layer.c) does here what the slave's accessors do there:
 *
 *   fmi2SetReal  of inputs only:         the values are kept, marked pending;
 *   fmi2DoStep:                           the pending inputs are written into the
 *                                         core (setattr, as the slave's setters do),
 *                                         do_step(t, h) is called, every input and
 *                                         output is read back (getattr, as the
 *                                         slave's getters do);
 *   fmi2GetReal  of kept values only:     answered from C.
 *
 * Every other call goes to pythonfmu as before, after hot_path_sync() has
 * written the pending inputs (so Python always sees each value the host set)
 * and, unless the call only reads values, forgotten the kept ones (the call
 * may change them). A call naming any other variable is forwarded whole.
 */
#ifndef SERVO_COSIM_HOT_PATH_H
#define SERVO_COSIM_HOT_PATH_H

#include <stddef.h>

#include "fmi2_abi.h"

/* Environment variable: "0" turns the hot path off (every call then goes to pythonfmu). */
#define HOT_PATH_ENV "SERVO_COSIM_HOT_PATH"

typedef struct HotPath HotPath;

/*
 * The hot path of the slave pythonfmu constructed last on this thread (call it
 * right after pythonfmu's fmi2Instantiate or fmi2Reset returned): the slave
 * module named by `folder`/slavemodule.txt has the class `class_name`, whose
 * take_hot_path() describes it. NULL when there is none (a slave that is not a
 * servo-cosim CoreSlave, Python's API not found, HOT_PATH_ENV=0): the instance
 * then forwards every call.
 */
HotPath *hot_path_bind(const char *folder, const char *class_name);

/* Drop the hot path's references to the slave (takes the GIL) and free it; NULL is ignored. */
void hot_path_release(HotPath *hot);

/* Keep the values when every vr is a Real input of the hot path (returns 1); else 0, nothing changed. */
int hot_path_set_real(HotPath *hot, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]);

/* Write the kept values when every vr has one (returns 1); else 0, nothing written. */
int hot_path_get_real(const HotPath *hot, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]);

/*
 * Before a call that pythonfmu answers: write the pending inputs into the core
 * and, when `reads_only` is 0, forget every kept value. Returns 0; -1 when
 * Python raised, with the message pythonfmu would log for it in `fatal`.
 */
int hot_path_sync(HotPath *hot, int reads_only, char *fatal, size_t size);

typedef enum {
    HOT_STEP_TRUE,   /* do_step returned a true value (pythonfmu: fmi2OK) */
    HOT_STEP_FALSE,  /* it returned a false value (pythonfmu: fmi2Discard) */
    HOT_STEP_RAISED, /* Python raised (pythonfmu: fmi2Fatal); the message pythonfmu logs is in `fatal` */
} HotStep;

/* Where the messages the slave logs go: as pythonfmu's logger passes them (category NULL for none). */
typedef void (*HotLogger)(void *environment, fmi2Status status, const char *category, const char *message);

/*
 * fmi2DoStep on the hot path: pending inputs written, do_step(t, h) called,
 * the inputs and outputs read back and kept, the messages the slave queued
 * passed to `logger` (as pythonfmu does after each of its calls).
 */
HotStep hot_path_do_step(HotPath *hot, double t, double h, HotLogger logger, void *environment, char *fatal,
                         size_t size);

#endif
