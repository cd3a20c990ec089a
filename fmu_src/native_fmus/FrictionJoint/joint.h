/*
 * The FrictionJoint core in C: the same computation as the Python core plant.FrictionJoint
 * (plant/joint.py, plant/integrator.py, plant/friction.py, plant/laws/, plant/sensing.py),
 * operation for operation, so that both give the same bits on linux64.
 *
 * Files: joint.c (the NativeModel FrictionJoint_MODEL: reset, step, state), parameters.c
 * (JointParameters.validate), friction.c (the laws' right-hand sides), integrator.c (the
 * Rosenbrock kernels and the step control), laws.c (the registry of the five laws).
 */
#ifndef SERVO_COSIM_FRICTIONJOINT_JOINT_H
#define SERVO_COSIM_FRICTIONJOINT_JOINT_H

#include <setjmp.h>
#include <stddef.h>

#include "FrictionJoint_variables.h"
#include "model.h"
#include "pyrandom.h"

#define TS_MAX_RULES 15
#define GMS_MAX_ELEMENTS 8
#define STATE_VERSION 4
#define MAX_COMMUNICATION_STEP 1.0 /* [s] the largest step accepted */
#define SENSING_STATE_LENGTH (2 + PYRANDOM_WORDS + 1)

/* A failure inside a step: the message of the Python exception, then a jump back to
 * the caller, who leaves the joint as it was (the step works on a copy). */
typedef struct {
    jmp_buf jump;
    char *message;
    size_t size;
} Failure;

#if defined(__MINGW32__) /* MinGW's C99 printf (__USE_MINGW_ANSI_STDIO): %zu */
#define PRINTF_FORMAT(f, a) __attribute__((format(gnu_printf, f, a)))
#elif defined(__GNUC__)
#define PRINTF_FORMAT(f, a) __attribute__((format(printf, f, a)))
#else
#define PRINTF_FORMAT(f, a)
#endif

/* Raise: write the message (printf format) and jump to the Failure's setjmp. */
_Noreturn void joint_fail(Failure *failure, const char *format, ...) PRINTF_FORMAT(2, 3);

/* repr(x) of a Python float into buffer (at least 32 chars); returns buffer. */
const char *repr(double x, char *buffer);

/* x ** y and x / y of Python floats (common/pynumbers.h), raising through the Failure. */
double py_pow(double x, double y, Failure *failure);
double py_div(double x, double y, Failure *failure);

/* What the joint's integration changes: its internal state (plant.FrictionJoint's _q, _v, ...). */
typedef struct {
    double q;      /* position [rad] */
    double v;      /* velocity [rad/s] */
    double h_sub;  /* next internal sub-step [s] */
    int stuck;         /* static law: held at v = 0 */
    double direction;  /* static law: side of the last motion (+1 / -1), 0 = none yet (an int) */
    double z;      /* Dahl, LuGre, local TS: bristle deflection [rad] */
    double forces[GMS_MAX_ELEMENTS]; /* GMS element forces [N.m] */
    int slipping[GMS_MAX_ELEMENTS];  /* GMS element modes */
    int has_stribeck;      /* LuGre: the kernel's Stribeck term at the end of the last step */
    double stribeck[3];    /* (v, e, |v| dg/d|v|) */
    long n_substeps;  /* accepted sub-steps of the last step */
    long n_rejected;  /* rejected ones */
} JointState;

/*
 * The floats of plant.integrator.bristle_constants, in its order, then what
 * the Python module computes once at import (the P weights, ERR_FLOOR **
 * PI_MEMORY): here once per reset, not at every step.
 */
enum {
    K_INV_J, K_S0, K_S1, K_S2, K_FC_P, K_DFS_P, K_FC_N, K_DFS_N, K_INV_VS, K_DELTA,
    K_RTOL, K_ATOL_Q, K_ATOL_V, K_ATOL_Z, K_V_CUT, K_S0_J, K_S1_J, K_S2_J, K_RATE_P, K_RATE_N,
    K_Q1, K_Q2, K_Q3, K_Q4, K_P1, K_P2, K_P4, K_ERR_FLOOR_MEMORY, K_COUNT
};

struct FrictionLaw;

typedef struct {
    FrictionJointVariables v;    /* first: the FMI layer addresses the variables from here */
    FrictionJointParameters p;   /* the parameters of the last reset (edits take effect at the next) */
    const struct FrictionLaw *law;
    double constants[K_COUNT];   /* LuGre: bristle_constants(p) */
    double kinks[TS_MAX_RULES];  /* Dahl, local TS: velocities where the right-hand side bends */
    int n_kinks;
    JointState s;
    PyRandom generator;          /* the sensing's noise generator */
    double q_measured, qd_measured; /* the sensing's last readings */
    int ready;                   /* reset has succeeded once */
} FrictionJointCore;

/* The outputs a step or reset computes, committed with the state. */
typedef FrictionJointOutputs JointOutputs;

/* One friction law (plant/laws/): the registry entry the joint dispatches on. */
typedef struct FrictionLaw {
    int number;          /* friction_model */
    const char *name;    /* "LuGre", as in plant.laws */
    int needs_coulomb_levels; /* its check: Fc_pos and Fc_neg > 0 */
    void (*start)(FrictionJointCore *core, JointState *s);
    /* A whole step on the copy s: advance, then the outputs into out (finite checks included). */
    void (*step)(const FrictionJointCore *core, JointState *s, double h, double tau_app, JointOutputs *out,
                 Failure *failure);
    double (*friction)(const FrictionJointCore *core, const JointState *s, double tau_app, Failure *failure);
    double (*bristle_state)(const FrictionJointCore *core, const JointState *s, Failure *failure);
    int (*held)(const JointState *s);
    /* The law's own state fields, after the common ones. */
    size_t (*state_length)(const FrictionJointParameters *p);
    void (*get_state)(const FrictionJointParameters *p, const JointState *s, double *out);
    void (*set_state)(const FrictionJointParameters *p, const double *in, JointState *s);
    /* The fields' names and kinds for set_state's checks: kind 'f' float, 'i' int, 'b' bool. */
    size_t n_fields;
    struct { const char *name; char kind; int per_element; } fields[2];
} FrictionLaw;

/* laws.c */
const FrictionLaw *friction_law(int number); /* NULL when none has that number */
const FrictionLaw *friction_law_at(size_t i); /* the registry in number order, NULL past the end */
void joint_update_outputs(const FrictionJointCore *core, const JointState *s, double tau_app, JointOutputs *out,
                          Failure *failure);

/* parameters.c: JointParameters.validate(); 0, or -1 with its message. */
int validate_parameters(const FrictionJointParameters *p, char *message, size_t size);

/* friction.c (plant/friction.py and common/stribeck.py) */
typedef struct {
    double vd, zd, jvv, jvz, jzv, jzz, F; /* v', z', dv'/dv, dv'/dz, dz'/dv, dz'/dz, friction [N.m] */
} BristleRates;
typedef void (*BristleRatesFunction)(double v, double z, double tau_app, const FrictionJointParameters *p,
                                     Failure *failure, BristleRates *out);
double stribeck_level_of(double v, const FrictionJointParameters *p, Failure *failure);
void stribeck_level_and_slope(double v, const FrictionJointParameters *p, Failure *failure, double *g, double *dg);
int breakaway_holds(double tau_app, const FrictionJointParameters *p);
double static_friction(double v, int stuck, double direction, double tau_app, const FrictionJointParameters *p,
                       Failure *failure);
void static_sliding_rates(double v, double direction, double tau_app, const FrictionJointParameters *p,
                          Failure *failure, double *vd, double *dvd_dv);
void lugre_rates(double v, double z, double tau_app, const FrictionJointParameters *p, Failure *failure,
                 BristleRates *out);
void dahl_rates(double v, double z, double tau_app, const FrictionJointParameters *p, Failure *failure,
                BristleRates *out);
void local_ts_rates(double v, double z, double tau_app, const FrictionJointParameters *p, Failure *failure,
                    BristleRates *out);
void gms_element_rates(double v, const double *forces, const int *slipping, const FrictionJointParameters *p,
                       double direction, Failure *failure, double *rates, double *d_dv, double *d_dF);
double gms_slip_margin(double v, double force, double fraction, const FrictionJointParameters *p,
                       Failure *failure);

/* integrator.c (plant/integrator.py) */
void bristle_constants(const FrictionJointParameters *p, double *c);
void lugre_advance(JointState *s, double h, double tau_app, const double *c, Failure *failure, double *F,
                   double *qdd);
void bristle_advance(JointState *s, double h, double tau_app, BristleRatesFunction rates,
                     const FrictionJointParameters *p, const double *kinks, int n_kinks, Failure *failure);
void static_advance(JointState *s, double h, double tau_app, const FrictionJointParameters *p, Failure *failure);
void gms_advance(JointState *s, double h, double tau_app, const FrictionJointParameters *p, Failure *failure);

/* Python's min(a, b) and max(a, b) of floats: the first unless the second is smaller / larger. */
static inline double py_min(double a, double b) { return b < a ? b : a; }
static inline double py_max(double a, double b) { return b > a ? b : a; }

#endif
