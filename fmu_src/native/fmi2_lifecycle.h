/*
 * The FMI 2.0 co-simulation call sequence (the state machine of the standard's
 * sections 2.1 and 4.2.4), kept in one table: which function may be called in
 * which state, and which state a call leads to. fmi2_layer.c asks
 * lifecycle_refusal() before it forwards any call and lifecycle_after() once
 * the call has returned.
 */
#ifndef SERVO_COSIM_FMI2_LIFECYCLE_H
#define SERVO_COSIM_FMI2_LIFECYCLE_H

#include "fmi2_abi.h"

typedef enum {
    STATE_INSTANTIATED,        /* after fmi2Instantiate or fmi2Reset */
    STATE_INITIALIZATION_MODE, /* between fmi2EnterInitializationMode and fmi2ExitInitializationMode */
    STATE_STEP_COMPLETE,       /* initialized, ready for fmi2DoStep */
    STATE_STEP_FAILED,         /* the last fmi2DoStep returned fmi2Discard */
    STATE_TERMINATED,          /* after fmi2Terminate */
    STATE_ERROR,               /* a call returned fmi2Error */
    STATE_FATAL,               /* a call returned fmi2Fatal: only fmi2FreeInstance */
    STATE_COUNT
} LifecycleState;

/* Every function that takes an instance, in the order of the standard's table. */
#define LIFECYCLE_CALLS(X)                                                                         \
    X(SetDebugLogging) X(SetupExperiment) X(EnterInitializationMode) X(ExitInitializationMode)    \
    X(Terminate) X(Reset) X(FreeInstance) X(GetReal) X(GetInteger) X(GetBoolean) X(GetString)      \
    X(SetReal) X(SetInteger) X(SetBoolean) X(SetString) X(GetFMUstate) X(SetFMUstate)              \
    X(FreeFMUstate) X(SerializedFMUstateSize) X(SerializeFMUstate) X(DeSerializeFMUstate)         \
    X(GetDirectionalDerivative) X(SetRealInputDerivatives) X(GetRealOutputDerivatives) X(DoStep)  \
    X(CancelStep) X(GetStatus) X(GetRealStatus) X(GetIntegerStatus) X(GetBooleanStatus)            \
    X(GetStringStatus)

typedef enum {
#define LIFECYCLE_ENUM(name) CALL_##name,
    LIFECYCLE_CALLS(LIFECYCLE_ENUM)
#undef LIFECYCLE_ENUM
    CALL_COUNT
} LifecycleCall;

/* "Instantiated", "StepComplete", ... (the standard's names); "?" out of range. */
const char *lifecycle_state_name(int state);

/* "fmi2DoStep", ... */
const char *lifecycle_call_name(LifecycleCall call);

/*
 * NULL when `call` is allowed in `state`; else writes into text (size bytes) why
 * not, naming the call, the state and the states it is allowed in, and returns text.
 */
const char *lifecycle_refusal(LifecycleCall call, LifecycleState state, char *text, size_t size);

/* The state after `call`, made in `before`, returned `result` (discard, error, fatal included).
 * fmi2SetFMUstate is not covered: its state is that of the restored FMU state. */
LifecycleState lifecycle_after(LifecycleCall call, LifecycleState before, fmi2Status result);

#endif
