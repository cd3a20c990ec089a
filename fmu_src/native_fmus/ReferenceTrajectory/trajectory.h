/*
 * The ReferenceTrajectory core in C: the same computation as controller/trajectory.py,
 * double for double (trajectory.c: the profiles, the time keeping, validation, the
 * saved state and ReferenceTrajectory_MODEL).
 */
#ifndef SERVO_COSIM_REFERENCE_TRAJECTORY_H
#define SERVO_COSIM_REFERENCE_TRAJECTORY_H

#include "ReferenceTrajectory_variables.h"
#include "model.h"

#define TRAJECTORY_MAX_SEGMENTS 16

typedef struct {
    ReferenceTrajectoryVariables v; /* first: the FMI layer addresses variables from here */
    /* The time the next reset starts at [s] (Python's reset(start_time)): set_start_time; 0 after init. */
    double start_time;
    int configured;
    /* _configure(): what evaluate reads, fixed at reset */
    int profile, n_segments;
    double amplitude, frequency, envelope_ratio, offset, torque_amplitude, torque_period, step_height, step_time;
    double duration, transition;
    /* segment k's start velocity, target velocity and start position; k = n_segments is the return to rest */
    double segment_start_velocity[TRAJECTORY_MAX_SEGMENTS + 1], segment_velocity[TRAJECTORY_MAX_SEGMENTS + 1];
    double segment_position[TRAJECTORY_MAX_SEGMENTS + 1];
    /* the state: the time the outputs belong to and its compensated-summation carry */
    double time, carry;
} ReferenceTrajectoryCore;

extern const NativeModel ReferenceTrajectory_MODEL;

#endif
