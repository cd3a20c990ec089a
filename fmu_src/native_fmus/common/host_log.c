/*
 * What the FMI layers tell a host's logger, and when (host_log.h).
 */
#include "host_log.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char *host_log_category(fmi2Status status)
{
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

int host_log_is_failure(fmi2Status status)
{
    return status == fmi2Error || status == fmi2Fatal;
}

int host_log_wants(const HostLogFilter *filter, fmi2Status status, const char *category)
{
    if (host_log_is_failure(status))
        return 1;
    if (!filter->logging_on)
        return 0;
    if (filter->n_categories == 0)
        return 1;
    for (size_t i = 0; i < filter->n_categories; ++i)
        if (strcmp(filter->categories[i], category) == 0)
            return 1;
    return 0;
}

int host_log_set(HostLogFilter *filter, fmi2Boolean logging_on, size_t n_categories,
                 const fmi2String categories[])
{
    char **copy = n_categories ? calloc(n_categories, sizeof *copy) : NULL;
    if (n_categories && !copy)
        return -1;
    for (size_t i = 0; i < n_categories; ++i) {
        const char *category = categories[i] ? categories[i] : "";
        if (!(copy[i] = malloc(strlen(category) + 1))) { /* not strdup: C11 has none */
            while (i--)
                free(copy[i]);
            free(copy);
            return -1;
        }
        strcpy(copy[i], category);
    }
    host_log_clear(filter);
    filter->categories = copy;
    filter->n_categories = n_categories;
    filter->logging_on = logging_on;
    return 0;
}

void host_log_clear(HostLogFilter *filter)
{
    for (size_t i = 0; i < filter->n_categories; ++i)
        free(filter->categories[i]);
    free(filter->categories);
    filter->categories = NULL;
    filter->n_categories = 0;
}

void host_log_instantiate_failed(const fmi2CallbackFunctions *functions, fmi2String instance_name,
                                 const char *text)
{
    if (functions && functions->logger)
        functions->logger(functions->componentEnvironment, instance_name ? instance_name : "", fmi2Error,
                          "logStatusError", "%s", text);
    else
        fprintf(stderr, "%s\n", text);
}
