/*
 * The registry of the joint's friction laws (plant/laws/): one FrictionLaw entry per
 * law, by number, with its start, step, friction, bristle state and saved fields.
 */
#include <math.h>
#include <stdio.h>

#include "joint.h"
#include "pymath.h"

/* The outputs of plant.FrictionJoint._update_outputs at state s with the applied torque tau_app. */
void joint_update_outputs(const FrictionJointCore *core, const JointState *s, double tau_app, JointOutputs *out,
                          Failure *failure)
{
    const FrictionLaw *law = core->law;
    double F = law->friction(core, s, tau_app, failure);
    out->q = s->q;
    out->qd = s->v;
    out->qdd = law->held(s) ? 0.0 : (tau_app - F) / core->p.J;
    out->friction_torque = F;
    out->bristle_state = law->bristle_state(core, s, failure);
}

/* The step of a law with an advance: advance, outputs, then the overflow check. */
static void step_with_outputs(const FrictionJointCore *core, JointState *s, double tau_app, JointOutputs *out,
                              Failure *failure)
{
    joint_update_outputs(core, s, tau_app, out, failure);
    if (!(-INFINITY < out->qdd && out->qdd < INFINITY) ||
        !(-INFINITY < out->bristle_state && out->bristle_state < INFINITY)) {
        char vr[32], tr[32];
        joint_fail(failure, "the joint's acceleration overflows at v = %s rad/s, tau + tau_load = %s N.m",
                   repr(s->v, vr), repr(tau_app, tr));
    }
}

static int never_held(const JointState *s)
{
    (void)s;
    return 0;
}

/* --- the single-bristle laws (Dahl, LuGre, local TS): one state z --- */

static size_t one_field(const FrictionJointParameters *p)
{
    (void)p;
    return 1;
}

static void get_z(const FrictionJointParameters *p, const JointState *s, double *out)
{
    (void)p;
    out[0] = s->z;
}

static void set_z(const FrictionJointParameters *p, const double *in, JointState *s)
{
    (void)p;
    s->z = in[0];
}

static double bristle_deflection(const FrictionJointCore *core, const JointState *s, Failure *failure)
{
    (void)core;
    (void)failure;
    return s->z;
}

static void bristle_start(FrictionJointCore *core, JointState *s)
{
    s->z = core->p.z0;
    core->kinks[0] = 0.0; /* |v| bends the right-hand side at v = 0 */
    core->n_kinks = 1;
}

static double dahl_friction(const FrictionJointCore *core, const JointState *s, double tau_app, Failure *failure)
{
    BristleRates r;
    dahl_rates(s->v, s->z, tau_app, &core->p, failure, &r);
    return r.F;
}

static void dahl_step(const FrictionJointCore *core, JointState *s, double h, double tau_app, JointOutputs *out,
                      Failure *failure)
{
    bristle_advance(s, h, tau_app, dahl_rates, &core->p, core->kinks, core->n_kinks, failure);
    step_with_outputs(core, s, tau_app, out, failure);
}

static void lugre_start(FrictionJointCore *core, JointState *s)
{
    s->z = core->p.z0;
    bristle_constants(&core->p, core->constants);
    s->has_stribeck = 0;
}

static double lugre_friction(const FrictionJointCore *core, const JointState *s, double tau_app, Failure *failure)
{
    BristleRates r;
    lugre_rates(s->v, s->z, tau_app, &core->p, failure, &r);
    return r.F;
}

/* plant.laws.lugre.step: the inlined kernel, then only qdd checked (F is finite when qdd is). */
static void lugre_step(const FrictionJointCore *core, JointState *s, double h, double tau_app, JointOutputs *out,
                       Failure *failure)
{
    double F, qdd;
    lugre_advance(s, h, tau_app, core->constants, failure, &F, &qdd);
    if (!(-INFINITY < qdd && qdd < INFINITY)) {
        char vr[32], tr[32];
        joint_fail(failure, "the joint's acceleration overflows at v = %s rad/s, tau + tau_load = %s N.m",
                   repr(s->v, vr), repr(tau_app, tr));
    }
    out->q = s->q;
    out->qd = s->v;
    out->bristle_state = s->z;
    out->qdd = qdd;
    out->friction_torque = F;
}

static void local_ts_start(FrictionJointCore *core, JointState *s)
{
    s->z = core->p.z0;
    for (int i = 0; i < core->p.ts_n_rules; i++) /* alpha(v) bends at the rule velocities */
        core->kinks[i] = core->p.ts_rule_velocity[i];
    core->n_kinks = core->p.ts_n_rules;
}

static double local_ts_friction(const FrictionJointCore *core, const JointState *s, double tau_app,
                                Failure *failure)
{
    BristleRates r;
    local_ts_rates(s->v, s->z, tau_app, &core->p, failure, &r);
    return r.F;
}

static void local_ts_step(const FrictionJointCore *core, JointState *s, double h, double tau_app,
                          JointOutputs *out, Failure *failure)
{
    bristle_advance(s, h, tau_app, local_ts_rates, &core->p, core->kinks, core->n_kinks, failure);
    step_with_outputs(core, s, tau_app, out, failure);
}

/* --- static: stuck and direction --- */

static void static_start(FrictionJointCore *core, JointState *s)
{
    (void)core;
    s->stuck = s->v == 0.0;
    s->direction = s->v > 0.0 ? 1 : (s->v < 0.0 ? -1 : 0);
}

static void static_step(const FrictionJointCore *core, JointState *s, double h, double tau_app, JointOutputs *out,
                        Failure *failure)
{
    static_advance(s, h, tau_app, &core->p, failure);
    step_with_outputs(core, s, tau_app, out, failure);
}

static double static_law_friction(const FrictionJointCore *core, const JointState *s, double tau_app,
                                  Failure *failure)
{
    return static_friction(s->v, s->stuck, s->direction, tau_app, &core->p, failure);
}

static double no_bristle(const FrictionJointCore *core, const JointState *s, Failure *failure)
{
    (void)core;
    (void)s;
    (void)failure;
    return 0.0;
}

static int static_held(const JointState *s)
{
    return s->stuck;
}

static size_t two_fields(const FrictionJointParameters *p)
{
    (void)p;
    return 2;
}

static void get_static(const FrictionJointParameters *p, const JointState *s, double *out)
{
    (void)p;
    out[0] = s->stuck ? 1.0 : 0.0;
    out[1] = s->direction;
}

static void set_static(const FrictionJointParameters *p, const double *in, JointState *s)
{
    (void)p;
    s->stuck = in[0] != 0.0;
    s->direction = in[1];
}

/* --- GMS: the element forces and their modes --- */

static void gms_start(FrictionJointCore *core, JointState *s)
{
    const FrictionJointParameters *p = &core->p;
    double g0 = py_min(p->Fs_pos, p->Fs_neg);
    for (int i = 0; i < p->gms_n_elements; i++) {
        double limit = p->gms_fraction[i] * g0;
        s->forces[i] = py_max(-limit, py_min(limit, p->gms_stiffness[i] * p->z0));
        s->slipping[i] = 0;
    }
}

static void gms_step(const FrictionJointCore *core, JointState *s, double h, double tau_app, JointOutputs *out,
                     Failure *failure)
{
    gms_advance(s, h, tau_app, &core->p, failure);
    step_with_outputs(core, s, tau_app, out, failure);
}

static double sum_of_forces(const FrictionJointCore *core, const JointState *s, Failure *failure)
{
    double total;
    const char *error;
    if (py_fsum(s->forces, (size_t)core->p.gms_n_elements, &total, &error) != 0)
        joint_fail(failure, "%s", error);
    return total;
}

static double gms_friction(const FrictionJointCore *core, const JointState *s, double tau_app, Failure *failure)
{
    (void)tau_app;
    return sum_of_forces(core, s, failure) + core->p.sigma2 * s->v;
}

static double gms_bristle(const FrictionJointCore *core, const JointState *s, Failure *failure)
{
    return sum_of_forces(core, s, failure) / core->p.sigma0;
}

static size_t gms_fields(const FrictionJointParameters *p)
{
    return 2 * (size_t)p->gms_n_elements;
}

static void get_gms(const FrictionJointParameters *p, const JointState *s, double *out)
{
    int n = p->gms_n_elements;
    for (int i = 0; i < n; i++) {
        out[i] = s->forces[i];
        out[n + i] = s->slipping[i] ? 1.0 : 0.0;
    }
}

static void set_gms(const FrictionJointParameters *p, const double *in, JointState *s)
{
    int n = p->gms_n_elements;
    for (int i = 0; i < n; i++) {
        s->forces[i] = in[i];
        s->slipping[i] = in[n + i] != 0.0;
    }
}

/* friction_model number -> law, in number order (plant.laws.FRICTION_LAWS). */
static const FrictionLaw LAWS[] = {
    {1, "static", 0, static_start, static_step, static_law_friction, no_bristle, static_held, two_fields,
     get_static, set_static, 2, {{"stuck", 'b', 0}, {"direction", 'i', 0}}},
    {2, "Dahl", 1, bristle_start, dahl_step, dahl_friction, bristle_deflection, never_held, one_field, get_z, set_z,
     1, {{"z", 'f', 0}}},
    {3, "LuGre", 1, lugre_start, lugre_step, lugre_friction, bristle_deflection, never_held, one_field, get_z, set_z,
     1, {{"z", 'f', 0}}},
    {4, "local TS", 0, local_ts_start, local_ts_step, local_ts_friction, bristle_deflection, never_held, one_field,
     get_z, set_z, 1, {{"z", 'f', 0}}},
    {5, "GMS", 1, gms_start, gms_step, gms_friction, gms_bristle, never_held, gms_fields, get_gms, set_gms, 2,
     {{"forces", 'f', 1}, {"slipping", 'b', 1}}},
};

const FrictionLaw *friction_law(int number)
{
    for (size_t i = 0; i < sizeof LAWS / sizeof LAWS[0]; i++)
        if (LAWS[i].number == number)
            return &LAWS[i];
    return NULL;
}

const FrictionLaw *friction_law_at(size_t i)
{
    return i < sizeof LAWS / sizeof LAWS[0] ? &LAWS[i] : NULL;
}
