/*
 * Finding the ProcessShared of the servo-cosim layer loaded first.
 *
 * Hosts load every FMU binary with RTLD_LOCAL, so no layer can name another's
 * symbols, and dlsym(RTLD_DEFAULT, ...) does not see them either. What every
 * copy can see is the list of loaded objects (dl_iterate_phdr, in load order,
 * new objects appended at its end) and, given an object's name, its symbols
 * (dlopen with RTLD_NOLOAD, then dlsym on that handle). Each copy walks the
 * list and takes the ProcessShared of the first object that exports
 * PROCESS_SHARED_SYMBOL. The layer is linked with -z nodelete, so that first
 * object stays loaded and stays first: every copy, whenever it looks, finds
 * the same one. No file, no environment variable, no global symbol is added
 * to the host process; a layer without the symbol (an older build) takes no
 * part.
 */
#define _GNU_SOURCE
#include "process_shared.h"

#include <dlfcn.h>
#include <link.h>
#include <stdlib.h>
#include <string.h>

static ProcessShared own = {PTHREAD_RECURSIVE_MUTEX_INITIALIZER_NP, 0, PTHREAD_MUTEX_INITIALIZER, NULL};

/* Exported (the layer hides everything else): how the other copies reach `own`. */
__attribute__((visibility("default"))) ProcessShared *servo_cosim_process_shared_v1(void)
{
    return &own;
}

/* The names of the loaded objects, in load order. */
typedef struct {
    char **names;
    size_t count, capacity;
} Objects;

static int collect(struct dl_phdr_info *info, size_t size, void *data)
{
    (void)size;
    Objects *objects = data;
    if (!info->dlpi_name || !info->dlpi_name[0])
        return 0; /* the executable (and the vDSO): not a layer */
    if (objects->count == objects->capacity) {
        size_t capacity = objects->capacity ? 2 * objects->capacity : 64;
        char **grown = realloc(objects->names, capacity * sizeof *grown);
        if (!grown)
            return 1; /* stop: the objects seen so far are still in order */
        objects->names = grown;
        objects->capacity = capacity;
    }
    char *name = strdup(info->dlpi_name);
    if (!name)
        return 1;
    objects->names[objects->count++] = name;
    return 0;
}

/* The ProcessShared that `name` defines itself (not one of its dependencies), or NULL. */
static ProcessShared *shared_of(const char *name)
{
    void *handle = dlopen(name, RTLD_LAZY | RTLD_NOLOAD);
    if (!handle)
        return NULL;
    ProcessShared *(*get)(void) = (ProcessShared * (*)(void)) dlsym(handle, PROCESS_SHARED_SYMBOL);
    Dl_info info;
    ProcessShared *found = NULL;
    if (get && dladdr((void *)get, &info) && info.dli_fname && strcmp(info.dli_fname, name) == 0)
        found = get();
    dlclose(handle);
    return found;
}

static ProcessShared *shared;
static pthread_once_t shared_once = PTHREAD_ONCE_INIT;

static void find_shared(void)
{
    Objects objects = {NULL, 0, 0};
    dl_iterate_phdr(collect, &objects); /* names only: no dlopen while the loader's list is locked */
    for (size_t i = 0; i < objects.count && !shared; ++i)
        shared = shared_of(objects.names[i]);
    for (size_t i = 0; i < objects.count; ++i)
        free(objects.names[i]);
    free(objects.names);
    if (!shared)
        shared = &own; /* this copy is always in the list; only out of memory lands here */
}

ProcessShared *process_shared(void)
{
    pthread_once(&shared_once, find_shared);
    return shared;
}
