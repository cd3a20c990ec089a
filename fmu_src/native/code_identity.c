/*
 * The digest of an FMU's Python sources, and the process-wide claims of module names.
 */
#define _GNU_SOURCE
#include "code_identity.h"

#include <dirent.h>
#include <errno.h>
#include <limits.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "process_shared.h"

#define FNV_OFFSET 0xcbf29ce484222325ull
#define FNV_PRIME 0x100000001b3ull
#define MAX_DEPTH 16 /* folders below resources/ that are looked into */

static uint64_t fnv(uint64_t hash, const void *bytes, size_t n)
{
    const unsigned char *p = bytes;
    for (size_t i = 0; i < n; ++i)
        hash = (hash ^ p[i]) * FNV_PRIME;
    return hash;
}

/* The relative paths of the *.py files found so far. */
typedef struct {
    char **paths;
    size_t count, capacity;
} Sources;

static int add_source(Sources *sources, const char *path)
{
    if (sources->count == sources->capacity) {
        size_t capacity = sources->capacity ? 2 * sources->capacity : 64;
        char **grown = realloc(sources->paths, capacity * sizeof *grown);
        if (!grown)
            return -1;
        sources->paths = grown;
        sources->capacity = capacity;
    }
    if (!(sources->paths[sources->count] = strdup(path)))
        return -1;
    ++sources->count;
    return 0;
}

static int is_python_file(const char *name)
{
    size_t n = strlen(name);
    return n > 3 && strcmp(name + n - 3, ".py") == 0;
}

/* Collect the *.py files under root/relative (relative: "" or "a/b/"). */
static int walk(const char *root, const char *relative, int depth, Sources *sources)
{
    char folder[PATH_MAX];
    snprintf(folder, sizeof folder, "%s/%s", root, relative);
    DIR *dir = opendir(folder);
    if (!dir)
        return depth == 0 ? -1 : 0; /* an unreadable subfolder: Python could not import from it either */
    int result = 0;
    struct dirent *entry;
    while (result == 0 && (entry = readdir(dir)) != NULL) {
        if (entry->d_name[0] == '.' && (!entry->d_name[1] || (entry->d_name[1] == '.' && !entry->d_name[2])))
            continue;
        char path[PATH_MAX], full[PATH_MAX * 2];
        if (snprintf(path, sizeof path, "%s%s", relative, entry->d_name) >= (int)sizeof path)
            continue;
        snprintf(full, sizeof full, "%s/%s", root, path);
        struct stat info;
        if (lstat(full, &info) != 0 || (S_ISLNK(info.st_mode) && (stat(full, &info) != 0 || S_ISDIR(info.st_mode))))
            continue; /* a symlink is followed to a file, never to a folder (no loops) */
        if (S_ISDIR(info.st_mode) && depth < MAX_DEPTH) {
            size_t n = strlen(path);
            if (n + 1 < sizeof path) {
                path[n] = '/';
                path[n + 1] = '\0';
                result = walk(root, path, depth + 1, sources);
            }
        } else if (S_ISREG(info.st_mode) && is_python_file(entry->d_name)) {
            result = add_source(sources, path);
        }
    }
    closedir(dir);
    return result;
}

static int by_bytes(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

/* Hash one file's path, size and contents into *hash. */
static int hash_file(const char *root, const char *path, uint64_t *hash)
{
    char full[PATH_MAX * 2];
    snprintf(full, sizeof full, "%s/%s", root, path);
    FILE *file = fopen(full, "rb");
    if (!file)
        return -1;
    struct stat info;
    if (fstat(fileno(file), &info) != 0) {
        fclose(file);
        return -1;
    }
    unsigned char size[8];
    for (int i = 0; i < 8; ++i)
        size[i] = (unsigned char)((uint64_t)info.st_size >> (8 * i));
    *hash = fnv(fnv(*hash, path, strlen(path) + 1), size, sizeof size);
    unsigned char buffer[65536];
    size_t n;
    while ((n = fread(buffer, 1, sizeof buffer, file)) > 0)
        *hash = fnv(*hash, buffer, n);
    int failed = ferror(file);
    fclose(file);
    return failed ? -1 : 0;
}

int code_digest(const char *resources, char digest[CODE_DIGEST_HEX + 1], char *problem, size_t size)
{
    Sources sources = {NULL, 0, 0};
    int result = walk(resources, "", 0, &sources);
    if (result != 0)
        snprintf(problem, size, "cannot read the Python files under %s (%s)", resources, strerror(errno));
    qsort(sources.paths, sources.count, sizeof *sources.paths, by_bytes);
    uint64_t hash = FNV_OFFSET;
    for (size_t i = 0; i < sources.count && result == 0; ++i) {
        result = hash_file(resources, sources.paths[i], &hash);
        if (result != 0)
            snprintf(problem, size, "cannot read %s/%s (%s)", resources, sources.paths[i], strerror(errno));
    }
    for (size_t i = 0; i < sources.count; ++i)
        free(sources.paths[i]);
    free(sources.paths);
    snprintf(digest, CODE_DIGEST_HEX + 1, "%016llx", (unsigned long long)hash);
    return result;
}

int code_claim(const char *module, const char *digest, const char *folder, char *other_folder, size_t size,
               char other_digest[CODE_DIGEST_HEX + 1])
{
    ProcessShared *shared = process_shared();
    int result = 0;
    pthread_mutex_lock(&shared->claims_lock);
    CodeClaim *claim = shared->claims;
    while (claim && strcmp(claim->module, module) != 0)
        claim = claim->next;
    if (claim && strcmp(claim->digest, digest) != 0) {
        snprintf(other_folder, size, "%s", claim->folder);
        snprintf(other_digest, CODE_DIGEST_HEX + 1, "%s", claim->digest);
        result = -1;
    } else if (!claim && (claim = calloc(1, sizeof *claim)) != NULL) { /* out of memory: not claimed, not refused */
        snprintf(claim->module, sizeof claim->module, "%s", module);
        snprintf(claim->digest, sizeof claim->digest, "%s", digest);
        snprintf(claim->folder, sizeof claim->folder, "%s", folder);
        claim->next = shared->claims;
        shared->claims = claim;
    }
    pthread_mutex_unlock(&shared->claims_lock);
    return result;
}
