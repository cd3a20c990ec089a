/* The layer's input checks (see fmi2_checks.h). */
#define _GNU_SOURCE
#include <ctype.h>
#include <elf.h>
#include <errno.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "fmi2_checks.h"
#include "resource_uri.h" /* the file-URI decoding the native FMUs use too */

#define FAIL(...) return snprintf(problem, problem_size, __VA_ARGS__), -1

int resource_folder(const char *location, char *folder, size_t folder_size, char *problem,
                    size_t problem_size)
{
    if (uri_decode_location(location, folder, folder_size, problem, problem_size) != 0)
        return -1;
    if (!uri_is_utf8(folder))
        FAIL("the resources folder '%s' (from '%s') is not valid UTF-8, which Python cannot name; "
             "extract the FMU into a folder with a UTF-8 name", folder, location);
    /* pythonfmu edits the text it is given: it turns every %20 into a space and drops "file://" */
    if (strstr(folder, "%20") || strstr(folder, "file://"))
        FAIL("the resources folder '%s' contains '%s', which pythonfmu's binary would rewrite; "
             "extract the FMU into a folder whose name does not contain it", folder,
             strstr(folder, "%20") ? "%20" : "file://");
    struct stat info;
    int found = stat(folder, &info) == 0;
    if (!found || !S_ISDIR(info.st_mode))
        FAIL("the resources folder '%s' (resource location '%s') %s; pass the resources folder of the "
             "extracted FMU", folder, location, found ? "is not a folder" : "does not exist");
    char file[4200];
    snprintf(file, sizeof file, "%s/slavemodule.txt", folder);
    FILE *stream = fopen(file, "r");
    if (!stream)
        FAIL("the FMU is incomplete: %s is missing (%s); extract the complete FMU again or rebuild it "
             "with `python build_fmus.py`", file, strerror(errno));
    char module[256] = "";
    char *line = fgets(module, sizeof module, stream);
    fclose(stream);
    if (line)
        module[strcspn(module, "\r\n")] = '\0';
    int identifier = module[0] && !isdigit((unsigned char)module[0]);
    for (const char *p = module; *p; ++p)
        identifier = identifier && (isalnum((unsigned char)*p) || *p == '_');
    if (!identifier)
        FAIL("the FMU is damaged: %s does not name a Python module on its first line; rebuild it with "
             "`python build_fmus.py`", file);
    snprintf(file, sizeof file, "%s/%s.py", folder, module);
    if (stat(file, &info) != 0 || !S_ISREG(info.st_mode))
        FAIL("the FMU is incomplete: its slave module %s is missing; extract the complete FMU again or "
             "rebuild it with `python build_fmus.py`", file);
    return 0;
}

int library_is_complete(const char *path, char *problem, size_t problem_size)
{
    FILE *stream = fopen(path, "rb");
    if (!stream)
        FAIL("cannot open %s: %s", path, strerror(errno));
    struct stat info;
    Elf64_Ehdr header;
    int ok = fstat(fileno(stream), &info) == 0 && fread(&header, sizeof header, 1, stream) == 1;
    if (!ok || memcmp(header.e_ident, ELFMAG, SELFMAG) != 0 || header.e_ident[EI_CLASS] != ELFCLASS64) {
        fclose(stream);
        FAIL("%s is not a complete 64-bit ELF library (%lld bytes)", path, (long long)info.st_size);
    }
    unsigned long long size = (unsigned long long)info.st_size;
    unsigned long long end = header.e_phoff + (unsigned long long)header.e_phnum * header.e_phentsize;
    unsigned long long sections = header.e_shoff + (unsigned long long)header.e_shnum * header.e_shentsize;
    if (sections > end)
        end = sections;
    for (unsigned i = 0; ok && i < header.e_phnum && end <= size; ++i) {
        Elf64_Phdr segment;
        ok = fseek(stream, (long)(header.e_phoff + (unsigned long long)i * header.e_phentsize), SEEK_SET) == 0
             && fread(&segment, sizeof segment, 1, stream) == 1;
        if (ok && segment.p_offset + segment.p_filesz > end)
            end = segment.p_offset + segment.p_filesz;
    }
    fclose(stream);
    if (!ok || end > size)
        FAIL("%s is truncated: it has %llu bytes but its headers describe %llu", path, size, end);
    return 0;
}

int slave_module_name(const char *folder, char *module, size_t size)
{
    char file[PATH_MAX + 32];
    snprintf(file, sizeof file, "%s/slavemodule.txt", folder);
    FILE *stream = fopen(file, "r");
    if (!stream)
        return -1;
    char *line = fgets(module, (int)size, stream);
    fclose(stream);
    if (!line)
        return -1;
    module[strcspn(module, "\n")] = '\0';
    return 0;
}
