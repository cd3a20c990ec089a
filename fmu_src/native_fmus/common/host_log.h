/*
 * What the FMI layers tell a host's logger, and when: the native FMUs' layer (fmi2_native.c)
 * and the pythonfmu FMUs' layer (fmu_src/native/fmi2_layer.c) both follow these rules.
 * Portable C (linux64 and win64).
 */
#ifndef SERVO_COSIM_HOST_LOG_H
#define SERVO_COSIM_HOST_LOG_H

#include <stddef.h>

#include "fmi2_abi.h"

/* The host's choice of messages: fmi2Instantiate's loggingOn, then fmi2SetDebugLogging's. */
typedef struct {
    int logging_on;
    size_t n_categories; /* 0: every category */
    char **categories;
} HostLogFilter;

/* The FMI 2.0 standard category of a message of this status ("logStatusError", ... "logAll"). */
const char *host_log_category(fmi2Status status);

/* fmi2Error or fmi2Fatal. */
int host_log_is_failure(fmi2Status status);

/*
 * Does the host want this message? Error and Fatal always go through: FMI 2.0 defines both
 * statuses as "the logger was called with the explanation", so a host that switched debug
 * logging off must still learn why a call failed. Everything else follows loggingOn and the
 * categories of fmi2SetDebugLogging.
 */
int host_log_wants(const HostLogFilter *filter, fmi2Status status, const char *category);

/* fmi2SetDebugLogging: copies the categories (NULL ones as ""); 0, or -1 out of memory (filter unchanged). */
int host_log_set(HostLogFilter *filter, fmi2Boolean logging_on, size_t n_categories,
                 const fmi2String categories[]);

/* Free the copied categories; every category is wanted again. */
void host_log_clear(HostLogFilter *filter);

/* A refused fmi2Instantiate's message: to the host's logger when it gave one, else on stderr. */
void host_log_instantiate_failed(const fmi2CallbackFunctions *functions, fmi2String instance_name,
                                 const char *text);

#endif
