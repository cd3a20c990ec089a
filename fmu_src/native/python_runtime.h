/*
 * Finding a CPython for the FMU's Python code at run time (python_runtime.c).
 *
 * pythonfmu's binary uses Python's C API without linking a libpython; the
 * layer (fmi2_layer.c) calls python_runtime_ensure() once before loading it.
 */
#ifndef SERVO_COSIM_PYTHON_RUNTIME_H
#define SERVO_COSIM_PYTHON_RUNTIME_H

#include <stddef.h>

/* Environment variable naming the CPython to use: an interpreter or its libpython3.N.so. */
#define PYTHON_RUNTIME_ENV "SERVO_COSIM_PYTHON"

/*
 * Make the C API of a CPython 3.PYTHON_MIN_MINOR or newer resolvable in the
 * whole process. A process that already runs Python (a Python host such as
 * fmpy) keeps its own interpreter and nothing is loaded. Otherwise, the first
 * that works of:
 *   1. $SERVO_COSIM_PYTHON: an interpreter, or a libpython file (when set, nothing else is tried);
 *   2. the newest libpython3.N.so.1.0, then libpython3.so, on the library search path
 *      (LD_LIBRARY_PATH, the ldconfig cache, the default folders);
 *   3. the python3 on PATH, asked for its libpython.
 * The standard library that goes with the loaded libpython is found too (from the
 * interpreter, or above the library's folder), and named as Python's home unless
 * PYTHONHOME is set.
 *
 * Returns 0 on success. Otherwise writes one message to problem (size bytes)
 * that starts with who, names everything that was searched and how to fix it.
 */
int python_runtime_ensure(const char *who, char *problem, size_t size);

#endif
