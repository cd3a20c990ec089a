/*
 * Finding a CPython at run time for a host process without Python.
 *
 * pythonfmu's binary uses only Python's stable C API, so any CPython 3 that
 * runs the FMU's Python code will do; what the binary cannot do is find one.
 * This file finds one (see python_runtime.h for the order), makes its symbols
 * global with dlopen(RTLD_GLOBAL) before pythonfmu's binary is loaded, and
 * tells it where its standard library is (Py_SetPythonHome before pythonfmu's
 * Py_Initialize): an embedded interpreter otherwise guesses its home from the
 * first python3 on PATH, which may be another version, and then Py_Initialize
 * aborts the host. No path of the machine that built the FMU is used.
 */
#define _GNU_SOURCE
#include "python_runtime.h"

#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>
#include <wchar.h>

#ifndef PYTHON_MIN_MINOR
#define PYTHON_MIN_MINOR 10 /* oldest CPython 3 minor version the FMU's Python code runs on */
#endif
#define PYTHON_MAX_MINOR 40 /* newest libpython3.N.so.1.0 looked for on the library search path */

extern char **environ;

/* What was searched, for the message when nothing works. */
typedef struct {
    char text[3072];
    size_t length;
} Trail;

__attribute__((format(printf, 2, 3))) static void note(Trail *trail, const char *format, ...)
{
    if (trail->length >= sizeof trail->text - 1)
        return;
    if (trail->length)
        trail->length += (size_t)snprintf(trail->text + trail->length, sizeof trail->text - trail->length, "; ");
    if (trail->length >= sizeof trail->text - 1)
        return;
    va_list args;
    va_start(args, format);
    int n = vsnprintf(trail->text + trail->length, sizeof trail->text - trail->length, format, args);
    va_end(args);
    if (n > 0)
        trail->length += (size_t)n;
    if (trail->length > sizeof trail->text - 1)
        trail->length = sizeof trail->text - 1;
}

static int is_file(const char *path)
{
    return access(path, R_OK) == 0;
}

/* Does home/lib/python3.N hold a standard library? */
static int has_stdlib(const char *home, int minor)
{
    char landmark[PATH_MAX + 64];
    snprintf(landmark, sizeof landmark, "%s/lib/python3.%d/os.py", home, minor);
    return is_file(landmark);
}

/*
 * The installation prefix of a libpython at real_path: the nearest of its
 * folder's ancestors (up to four levels: prefix/lib, prefix/lib/<multiarch>,
 * prefix/lib64, ...) that holds lib/python3.N/os.py. Returns 0 when found.
 */
static int home_above(const char *real_path, int minor, char *home, size_t size)
{
    char folder[PATH_MAX];
    snprintf(folder, sizeof folder, "%s", real_path);
    for (int level = 0; level < 5; ++level) {
        char *slash = strrchr(folder, '/');
        if (!slash)
            return -1;
        *slash = '\0';
        const char *candidate = folder[0] ? folder : "/";
        if (level > 0 && has_stdlib(candidate, minor)) {
            snprintf(home, size, "%s", candidate);
            return 0;
        }
    }
    return -1;
}

/* Python's home for the interpreter about to start; PYTHONHOME set by the user wins. */
static void name_home(const char *home, int minor)
{
    int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    wchar_t *(*decode)(const char *, size_t *) =
        (wchar_t * (*)(const char *, size_t *)) dlsym(RTLD_DEFAULT, "Py_DecodeLocale");
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(RTLD_DEFAULT, "Py_SetPythonHome");
    void (*set_program)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(RTLD_DEFAULT, "Py_SetProgramName");
    if (!is_initialized || is_initialized() || !decode)
        return;
    const char *user_home = getenv("PYTHONHOME");
    if (user_home && user_home[0])
        return;
    /* Python keeps these pointers: the decoded strings are deliberately never freed. */
    char program[PATH_MAX + 32];
    snprintf(program, sizeof program, "%s/bin/python3.%d", home, minor);
    if (set_program && access(program, X_OK) == 0) {
        wchar_t *name = decode(program, NULL);
        if (name)
            set_program(name); /* a true sys.executable; the home below decides the paths */
    }
    wchar_t *wide = decode(home, NULL);
    if (set_home && wide)
        set_home(wide);
    else if (!set_home)
        setenv("PYTHONHOME", home, 0); /* a CPython without the call reads the variable */
}

/*
 * Try one libpython (a file name for the search path, or a path). home_hint,
 * when not NULL, is the home its interpreter reported. On success the library's
 * symbols are global and its home is named; returns 0. Otherwise notes why.
 */
static int try_library(const char *library, const char *home_hint, Trail *trail, int quiet)
{
    void *probe = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!probe) {
        if (!quiet)
            note(trail, "%s does not load (%s)", library, dlerror());
        return -1;
    }
    const char *(*get_version)(void) = (const char *(*)(void))dlsym(probe, "Py_GetVersion");
    int major = 0, minor = 0;
    if (!get_version || sscanf(get_version(), "%d.%d", &major, &minor) != 2) {
        note(trail, "%s is not a CPython library (no Py_GetVersion)", library);
        dlclose(probe);
        return -1;
    }
    Dl_info info;
    char real_path[PATH_MAX] = "";
    if (dladdr((void *)get_version, &info) && info.dli_fname && !realpath(info.dli_fname, real_path))
        snprintf(real_path, sizeof real_path, "%s", info.dli_fname);
    if (major != 3 || minor < PYTHON_MIN_MINOR) {
        note(trail, "%s is CPython %d.%d, older than 3.%d", real_path[0] ? real_path : library, major, minor,
             PYTHON_MIN_MINOR);
        dlclose(probe);
        return -1;
    }
    char home[PATH_MAX] = "";
    if (home_hint && home_hint[0] && has_stdlib(home_hint, minor))
        snprintf(home, sizeof home, "%s", home_hint);
    else if (!real_path[0] || home_above(real_path, minor, home, sizeof home) != 0) {
        note(trail, "%s (CPython 3.%d) has no standard library lib/python3.%d/os.py above its folder",
             real_path[0] ? real_path : library, minor, minor);
        dlclose(probe);
        return -1;
    }
    /* NODELETE: pythonfmu keeps interpreter state in it for the life of the process */
    void *global = dlopen(real_path[0] ? real_path : library, RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE);
    dlclose(probe);
    if (!global) {
        note(trail, "%s loaded, but not with global symbols (%s)", library, dlerror());
        return -1;
    }
    name_home(home, minor);
    return 0;
}

/* Run `interpreter -I -S -c ...` and read what it prints (version, home, libpython candidates). */
static int ask_interpreter(const char *interpreter, int search_path, char *out, size_t size)
{
    static const char script[] =
        "import os, sys, sysconfig\n"
        "v = sysconfig.get_config_var\n"
        "print(sys.base_prefix)\n"
        "d = v('LIBDIR') or ''\n"
        "for name in (v('INSTSONAME'), v('LDLIBRARY')):\n"
        "    for folder in (d, os.path.join(d, v('MULTIARCH') or '')):\n"
        "        if name and '.so' in name and os.path.isfile(os.path.join(folder, name)):\n"
        "            print(os.path.join(folder, name))\n";
    int pipe_fds[2];
    if (pipe(pipe_fds) != 0)
        return -1;
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&actions, pipe_fds[0]);
    posix_spawn_file_actions_addclose(&actions, pipe_fds[1]);
    posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, "/dev/null", 0, 0);
    char *argv[] = {(char *)interpreter, "-I", "-S", "-c", (char *)script, NULL};
    pid_t pid;
    int spawned = search_path ? posix_spawnp(&pid, interpreter, &actions, NULL, argv, environ)
                              : posix_spawn(&pid, interpreter, &actions, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&actions);
    close(pipe_fds[1]);
    if (spawned != 0) {
        close(pipe_fds[0]);
        return -1;
    }
    size_t used = 0;
    ssize_t n;
    while ((n = read(pipe_fds[0], out + used, size - 1 - used)) > 0 || (n < 0 && errno == EINTR))
        if (n > 0)
            used += (size_t)n;
    out[used] = '\0';
    close(pipe_fds[0]);
    int status = 0;
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR)
        ;
    return (WIFEXITED(status) && WEXITSTATUS(status) == 0) ? 0 : -1;
}

/* Load the libpython of an interpreter (a path, or a name looked up on PATH). */
static int try_interpreter(const char *interpreter, int search_path, Trail *trail)
{
    char answer[8192];
    if (ask_interpreter(interpreter, search_path, answer, sizeof answer) != 0) {
        note(trail, "%s did not run (or is not a CPython with sysconfig)", interpreter);
        return -1;
    }
    char *line = strtok(answer, "\n");
    char home[PATH_MAX];
    snprintf(home, sizeof home, "%s", line ? line : "");
    int candidates = 0;
    while ((line = strtok(NULL, "\n")) != NULL) {
        ++candidates;
        if (try_library(line, home, trail, 0) == 0)
            return 0;
    }
    if (!candidates)
        note(trail, "%s has no shared libpython (a CPython built without --enable-shared)", interpreter);
    return -1;
}

int python_runtime_ensure(const char *who, char *problem, size_t size)
{
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL)
        return 0; /* a Python host: its own interpreter runs the FMU */
    Trail trail = {"", 0};
    const char *chosen = getenv(PYTHON_RUNTIME_ENV);
    if (chosen && chosen[0]) {
        const char *base = strrchr(chosen, '/');
        base = base ? base + 1 : chosen;
        int library = strncmp(base, "libpython", 9) == 0 || strstr(base, ".so") != NULL;
        if ((library ? try_library(chosen, NULL, &trail, 0) : try_interpreter(chosen, 0, &trail)) == 0)
            return 0;
        snprintf(problem, size,
                 "%s: %s=%s names no usable CPython 3.%d or newer: %s. Point %s to a CPython interpreter "
                 "(e.g. /usr/bin/python3.12) or its shared library (libpython3.12.so.1.0), or unset it to let "
                 "the FMU search the library path and PATH",
                 who, PYTHON_RUNTIME_ENV, chosen, PYTHON_MIN_MINOR, trail.text, PYTHON_RUNTIME_ENV);
        return -1;
    }
    char name[64];
    for (int minor = PYTHON_MAX_MINOR; minor >= PYTHON_MIN_MINOR; --minor) {
        snprintf(name, sizeof name, "libpython3.%d.so.1.0", minor);
        if (try_library(name, NULL, &trail, 1) == 0)
            return 0;
    }
    if (try_library("libpython3.so", NULL, &trail, 1) == 0)
        return 0;
    if (try_interpreter("python3", 1, &trail) == 0)
        return 0;
    snprintf(problem, size,
             "%s: found no CPython 3.%d or newer to run its Python code. Searched: $%s (not set); "
             "libpython3.%d.so.1.0 down to libpython3.%d.so.1.0, then libpython3.so, on the library search path "
             "(LD_LIBRARY_PATH=%s, the ldconfig cache, the default folders); python3 on PATH. %s%s%s"
             "Install a CPython 3.%d or newer with its shared library (Debian/Ubuntu: `apt-get install "
             "libpython3-dev` or `libpython3.N`; pyenv: `PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install 3.12`), "
             "then add its lib folder to LD_LIBRARY_PATH or set %s to the interpreter "
             "(e.g. /opt/python3.12/bin/python3.12)",
             who, PYTHON_MIN_MINOR, PYTHON_RUNTIME_ENV, PYTHON_MAX_MINOR, PYTHON_MIN_MINOR,
             getenv("LD_LIBRARY_PATH") ? getenv("LD_LIBRARY_PATH") : "not set",
             trail.length ? "What was found: " : "", trail.text, trail.length ? ". " : "",
             PYTHON_MIN_MINOR, PYTHON_RUNTIME_ENV);
    return -1;
}
