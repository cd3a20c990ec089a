/*
 * The FMI 2.0 co-simulation state machine in one table (see fmi2_lifecycle.h).
 *
 * The permissions follow the standard's table of section 4.2.4, with two
 * deliberate allowances for the error state: fmi2Terminate (hosts clean up
 * with it after any failure) and the FMU-state functions (FMI 2.0 names
 * restoring a saved state as the way out of fmi2Error). pythonfmu never steps
 * asynchronously, so the state stepInProgress, and with it fmi2CancelStep,
 * never occurs.
 */
#include <stdio.h>
#include <string.h>

#include "fmi2_lifecycle.h"

#define BIT(state) (1u << (state))
#define I BIT(STATE_INSTANTIATED)
#define N BIT(STATE_INITIALIZATION_MODE)
#define C BIT(STATE_STEP_COMPLETE)
#define F BIT(STATE_STEP_FAILED)
#define T BIT(STATE_TERMINATED)
#define E BIT(STATE_ERROR)
#define X BIT(STATE_FATAL)

static const char *const STATE_NAMES[STATE_COUNT] = {
    "Instantiated", "InitializationMode", "StepComplete", "StepFailed", "Terminated", "Error", "Fatal",
};

static const char *const CALL_NAMES[CALL_COUNT] = {
#define CALL_NAME(name) "fmi2" #name,
    LIFECYCLE_CALLS(CALL_NAME)
#undef CALL_NAME
};

/* The states each call is allowed in. */
static const unsigned ALLOWED[CALL_COUNT] = {
    [CALL_SetDebugLogging] = I | N | C | F | T | E,
    [CALL_SetupExperiment] = I,
    [CALL_EnterInitializationMode] = I,
    [CALL_ExitInitializationMode] = N,
    [CALL_Terminate] = C | F | E,
    [CALL_Reset] = I | N | C | F | T | E,
    [CALL_FreeInstance] = I | N | C | F | T | E | X,
    [CALL_GetReal] = N | C | F | T | E,
    [CALL_GetInteger] = N | C | F | T | E,
    [CALL_GetBoolean] = N | C | F | T | E,
    [CALL_GetString] = N | C | F | T | E,
    [CALL_SetReal] = I | N | C,
    [CALL_SetInteger] = I | N | C,
    [CALL_SetBoolean] = I | N | C,
    [CALL_SetString] = I | N | C,
    [CALL_GetFMUstate] = I | N | C | F | T | E,
    [CALL_SetFMUstate] = I | N | C | F | T | E,
    [CALL_FreeFMUstate] = I | N | C | F | T | E,
    [CALL_SerializedFMUstateSize] = I | N | C | F | T | E,
    [CALL_SerializeFMUstate] = I | N | C | F | T | E,
    [CALL_DeSerializeFMUstate] = I | N | C | F | T | E,
    [CALL_GetDirectionalDerivative] = N | C | F | T | E,
    [CALL_SetRealInputDerivatives] = I | N | C,
    [CALL_GetRealOutputDerivatives] = C | F | T | E,
    [CALL_DoStep] = C,
    [CALL_CancelStep] = 0, /* only in stepInProgress, which never occurs */
    [CALL_GetStatus] = C | F | T | E,
    [CALL_GetRealStatus] = C | F | T | E,
    [CALL_GetIntegerStatus] = C | F | T | E,
    [CALL_GetBooleanStatus] = C | F | T | E,
    [CALL_GetStringStatus] = C | F | T | E,
};

const char *lifecycle_state_name(int state)
{
    return state >= 0 && state < STATE_COUNT ? STATE_NAMES[state] : "?";
}

const char *lifecycle_call_name(LifecycleCall call)
{
    return call < CALL_COUNT ? CALL_NAMES[call] : "?";
}

/* What a host does next, by state: the way on that the standard allows. */
static const char *way_on(LifecycleState state)
{
    switch (state) {
    case STATE_ERROR: return "call fmi2Reset (then set the instance up again), restore a saved state "
                             "with fmi2SetFMUstate, or fmi2FreeInstance";
    case STATE_FATAL: return "only fmi2FreeInstance may be called";
    case STATE_TERMINATED: return "call fmi2Reset to start again, or fmi2FreeInstance";
    default: return "see the FMI 2.0 co-simulation state machine (section 4.2.4)";
    }
}

const char *lifecycle_refusal(LifecycleCall call, LifecycleState state, char *text, size_t size)
{
    if (call >= CALL_COUNT || state >= STATE_COUNT)
        return snprintf(text, size, "unknown call or state"), text;
    unsigned allowed = ALLOWED[call];
    if (allowed & BIT(state))
        return NULL;
    char list[256] = "";
    for (int s = 0; s < STATE_COUNT; ++s) {
        if (allowed & BIT(s)) {
            if (list[0])
                strncat(list, ", ", sizeof list - strlen(list) - 1);
            strncat(list, STATE_NAMES[s], sizeof list - strlen(list) - 1);
        }
    }
    snprintf(text, size, "%s is not allowed in state %s (allowed in: %s); %s", CALL_NAMES[call],
             STATE_NAMES[state], list[0] ? list : "no state this FMU reaches, it never steps asynchronously",
             way_on(state));
    return text;
}

LifecycleState lifecycle_after(LifecycleCall call, LifecycleState before, fmi2Status result)
{
    if (result == fmi2Fatal || before == STATE_FATAL)
        return STATE_FATAL;
    if (result == fmi2Error)
        return STATE_ERROR;
    switch (call) {
    case CALL_EnterInitializationMode: return STATE_INITIALIZATION_MODE;
    case CALL_ExitInitializationMode: return STATE_STEP_COMPLETE;
    case CALL_Terminate: return before == STATE_ERROR ? STATE_ERROR : STATE_TERMINATED;
    case CALL_Reset: return STATE_INSTANTIATED;
    case CALL_DoStep: return result == fmi2Discard ? STATE_STEP_FAILED : STATE_STEP_COMPLETE;
    default: return before;
    }
}
