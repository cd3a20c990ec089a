/*
 * What every servo-cosim FMU in one process shares (process_shared.c).
 *
 * Each FMU's layer is a library of its own, loaded by the host with
 * RTLD_LOCAL: its statics, and so its locks, are its own. The few things that
 * concern the whole process (starting the one Python interpreter, which code
 * runs under which package name) live in one ProcessShared, that of the
 * servo-cosim layer loaded first; every copy of the layer finds it at run time.
 */
#ifndef SERVO_COSIM_PROCESS_SHARED_H
#define SERVO_COSIM_PROCESS_SHARED_H

#include <pthread.h>

/*
 * The exported function that hands out a layer's ProcessShared. The version
 * in its name is that of the struct's layout: a layout change renames it, so
 * copies of different layouts never read each other's.
 */
#define PROCESS_SHARED_SYMBOL "servo_cosim_process_shared_v1"

/* A module name some FMU's Python code is imported under, and the digest of that code (code_identity.h). */
typedef struct CodeClaim {
    struct CodeClaim *next;
    char module[256];     /* the slave module named in resources/slavemodule.txt */
    char digest[17];      /* of the Python sources imported with it (16 hex digits) */
    char folder[4096];    /* the resources folder they came from */
} CodeClaim;

typedef struct {
    pthread_mutex_t lock;        /* recursive: held while Python starts (python_ready is 0) */
    int python_ready;            /* Python runs: pythonfmu may start instances without the lock */
    pthread_mutex_t claims_lock; /* held only to read or add claims (never while Python runs code) */
    CodeClaim *claims;           /* every slave module name instantiated so far in this process */
} ProcessShared;

/* The ProcessShared of this process (found once, then cached). Never NULL. */
ProcessShared *process_shared(void);

#endif
