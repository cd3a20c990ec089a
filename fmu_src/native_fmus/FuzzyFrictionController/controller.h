/*
 * The FuzzyFrictionController core in C: the same computation as the Python core
 * (controller/core.py and the modes of controller/modes/), double for double.
 *
 * controller.c   the life cycle, the step's stages, the saved state, FuzzyFrictionController_MODEL
 * parameters.c   ControllerParameters.validate()
 * modes.c        the mode registry (controller/modes/): each mode's friction compensation
 * disturbance.c  the extended-state observer (controller/disturbance.py)
 */
#ifndef SERVO_COSIM_FUZZY_FRICTION_CONTROLLER_H
#define SERVO_COSIM_FUZZY_FRICTION_CONTROLLER_H

#include <stddef.h>

#include "FuzzyFrictionController_variables.h"
#include "model.h"

#define FFC_MAX_RULES 15
#define FFC_MAX_MODE_STATE 3 /* the longest state of a mode (the sampled observers') */

/* What a mode reads from the parameters at reset (the Python compensation's attributes). */
typedef struct {
    int ramp; /* observer_discretization = 2 */
    /* the fuzzy observer (modes 2, 3) */
    double sigma0, d0;
    int n_rules;
    double rule_velocity[FFC_MAX_RULES], rule_alpha[FFC_MAX_RULES], rule_gain[FFC_MAX_RULES];
    double inv_width[FFC_MAX_RULES - 1], alpha_slope[FFC_MAX_RULES - 1], gain_slope[FFC_MAX_RULES - 1];
    /* the controller's Stribeck level g(v) (modes 4, 5, controller/modes/stribeck.py) */
    double Fc_pos, dF_pos, Fc_neg, dF_neg, inv_vs, delta;
    /* the LuGre observer (mode 5) */
    double sigma1, sigma2, lugre_gain;
} FfcCompensation;

/* One entry of the mode registry (controller/modes/__init__.py MODES). */
typedef struct {
    int number;        /* the FMU parameter mode */
    const char *name;  /* its constant, e.g. "FUZZY_OBSERVER" */
    size_t state_length;                 /* entries of its Compensation.STATE */
    const char *const *state_names;      /* their names */
    void (*configure)(FfcCompensation *c, const FuzzyFrictionControllerParameters *p);
    /* Compensation.compensate: friction [N.m], z_hat [rad] and the state at t + h from the state
     * at t; 0, or -1 with the message of what Python raises. */
    int (*compensate)(const FfcCompensation *c, const double *state, double v, double r, double qd_ref,
                      double h, double *friction, double *z_hat, double *next, char *message, size_t size);
} FfcMode;

/* The mode registered under `number`, or NULL. */
const FfcMode *ffc_mode(int number);

/* ControllerParameters.validate(): 0, or -1 with its message. */
int ffc_validate(const FuzzyFrictionControllerParameters *p, char *message, size_t size);

/* laws.ramp_weight(x): (exp(x) - 1 - x) / x^2 without cancellation. */
int ffc_ramp_weight(double x, double *weight, char *message, size_t size);

/* controller/disturbance.py */
int ffc_eso_gains(double bandwidth, double h, double J, double gain[3], char *message, size_t size);
void ffc_eso_correct(const double state[3], double q, const double gain[3], double corrected[3]);
void ffc_eso_predict(const double state[3], double tau, double friction, double h, double J, double next[3]);

typedef struct {
    FuzzyFrictionControllerVariables v; /* first: the FMI layer addresses variables from here */
    int configured;
    /* _configure(): what the step reads, fixed at reset */
    const FfcMode *mode;
    FfcCompensation compensation;
    double J, K, lambda, tau_max, wc, eso_bandwidth;
    int velocity_source, eso;
    /* the state (controller/core.py _STATE, then the mode's) */
    double velocity, filter_x, q_prev, h_prev;
    int filter_started;
    int eso_started;       /* _eso_state is not None */
    double eso_state[3];   /* (q_hat, v_hat, d_hat) predicted for the next sample */
    double eso_gain_step;  /* the step [s] eso_gain is for (0: none yet) */
    double eso_gain[3];
    double mode_state[FFC_MAX_MODE_STATE];
} FuzzyFrictionControllerCore;

extern const NativeModel FuzzyFrictionController_MODEL;

#endif
