/* The few FMI 2.0 types the test hosts need (the ABI: ints, doubles, pointers), and status names. */
#ifndef SERVO_COSIM_TEST_FMI2_HOST_H
#define SERVO_COSIM_TEST_FMI2_HOST_H

#include <stddef.h>

typedef void *Component;
typedef int Status; /* 0 OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal, 5 Pending */
typedef void (*Logger)(void *env, const char *instance, Status status, const char *category,
                       const char *message, ...);
typedef struct {
    Logger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, Status);
    void *componentEnvironment;
} Callbacks;

static inline const char *status_name(Status s)
{
    static const char *const names[] = {"OK", "Warning", "Discard", "Error", "Fatal", "Pending"};
    return s >= 0 && s <= 5 ? names[s] : "?";
}

#endif
