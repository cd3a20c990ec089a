/*
 * What a native model's C core provides to the FMI layer: the same life cycle as
 * the Python core it mirrors (plant.FrictionJoint, controller.FuzzyFrictionController,
 * controller.ReferenceTrajectory), on the variables struct generated from the same
 * declarations (build_fmus.native_header: <Model>_variables.h).
 *
 * A core struct starts with its <Model>Variables (member `v`), so the layer reads and
 * writes any variable at VariableInfo.offset from the core's address. Functions that can
 * refuse return 0 on success and -1 with the message the Python core's exception would
 * carry (its str()) in `message`; a refused step leaves the core exactly as it was.
 * No function keeps mutable state outside its core (instances may run on different
 * threads).
 */
#ifndef SERVO_COSIM_NATIVE_MODEL_H
#define SERVO_COSIM_NATIVE_MODEL_H

#include <stddef.h>

typedef struct {
    const char *identifier;   /* model identifier, e.g. "FrictionJoint" */
    size_t core_size;         /* sizeof the core struct */
    const void *start;        /* the <Model>Variables holding the start values */
    size_t variables_size;    /* sizeof <Model>Variables */
    const void *variables;    /* the VariableInfo table, value reference = position */
    size_t n_variables;
    /* The constructor's work: variables set to their start values, nothing validated. */
    void (*init)(void *core);
    /* core.reset(): validate the parameters, take the initial state, compute the outputs. */
    int (*reset)(void *core, char *message, size_t size);
    /* core.step(h): advance by the communication step h [s]; all or nothing. */
    int (*step)(void *core, double h, char *message, size_t size);
    /* core.get_state(), flattened to doubles in its order (ints and bools exactly); after reset. */
    size_t (*state_length)(const void *core);
    void (*get_state)(const void *core, double *state);
    /* core.set_state(): restore what get_state wrote (same parameters); checked, unchanged on refusal. */
    int (*set_state)(void *core, const double *state, size_t length, char *message, size_t size);
    /* Optional (NULL when the model does not use it): the experiment's start time [s] that the next
     * reset starts at, for a core whose Python reset takes it (ReferenceTrajectory.reset(start_time));
     * the layer calls it before every reset. */
    void (*set_start_time)(void *core, double start_time);
} NativeModel;

#endif
