/* The layer's input checks (see fmi2_checks.h). */
#define _GNU_SOURCE
#include <ctype.h>
#include <elf.h>
#include <errno.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

#include "fmi2_checks.h"

static int hex_value(char c)
{
    if (c >= '0' && c <= '9')
        return c - '0';
    c = (char)tolower((unsigned char)c);
    return c >= 'a' && c <= 'f' ? c - 'a' + 10 : -1;
}

int is_utf8(const char *text)
{
    const unsigned char *s = (const unsigned char *)text;
    while (*s) {
        unsigned char c = *s;
        int extra = c < 0x80 ? 0 : (c & 0xE0) == 0xC0 ? 1 : (c & 0xF0) == 0xE0 ? 2 : (c & 0xF8) == 0xF0 ? 3 : -1;
        if (extra < 0 || (extra == 1 && c < 0xC2) || (c == 0xF4 && s[1] > 0x8F) || c > 0xF4)
            return 0;
        if (extra == 2 && ((c == 0xE0 && s[1] < 0xA0) || (c == 0xED && s[1] > 0x9F)))
            return 0; /* overlong, or a UTF-16 surrogate */
        if (extra == 3 && c == 0xF0 && s[1] < 0x90)
            return 0;
        for (int i = 1; i <= extra; ++i)
            if ((s[i] & 0xC0) != 0x80)
                return 0;
        s += 1 + extra;
    }
    return 1;
}

#define FAIL(...) return snprintf(problem, problem_size, __VA_ARGS__), -1

/* The path of a file URI, percent-decoded, into folder. */
static int decode_location(const char *location, char *folder, size_t folder_size, char *problem,
                           size_t problem_size)
{
    const char *rest;
    if (strncasecmp(location, "file:", 5) != 0)
        FAIL("the resource location '%s' is not a file URI: an FMI 2.0 host passes the FMU's resources "
             "folder as file:///absolute/path (or file:/absolute/path)", location);
    rest = location + 5;
    if (strncmp(rest, "//", 2) == 0) { /* an authority: empty or localhost */
        rest += 2;
        if (strncasecmp(rest, "localhost/", 10) == 0)
            rest += 9;
        else if (rest[0] != '/')
            FAIL("the resource location '%s' names another host; only local folders (file:///path) "
                 "can be loaded", location);
    }
    if (rest[0] != '/')
        FAIL("the resource location '%s' has no absolute path: pass file:///absolute/path", location);
    size_t n = 0;
    for (const char *p = rest; *p; ++p) {
        char c = *p;
        if (c == '?' || c == '#')
            FAIL("the resource location '%s' has a query or fragment ('%c'); percent-encode it in a "
                 "folder name (%%%02X)", location, c, (unsigned char)c);
        if (c == '%') {
            int high = hex_value(p[1]), low = high < 0 ? -1 : hex_value(p[2]);
            if (low < 0)
                FAIL("the resource location '%s' has a malformed percent-encoding at '%.3s'; "
                     "'%%' must be followed by two hex digits", location, p);
            c = (char)(high * 16 + low);
            if (c == '\0')
                FAIL("the resource location '%s' encodes a NUL byte (%%00)", location);
            p += 2;
        }
        if (n + 1 >= folder_size)
            FAIL("the resource location '%s' is longer than a path can be here (%zu bytes)", location,
                 folder_size - 1);
        folder[n++] = c;
    }
    while (n > 1 && folder[n - 1] == '/') /* file:///x/resources/ */
        --n;
    folder[n] = '\0';
    return 0;
}

int resource_folder(const char *location, char *folder, size_t folder_size, char *problem,
                    size_t problem_size)
{
    if (decode_location(location, folder, folder_size, problem, problem_size) != 0)
        return -1;
    if (!is_utf8(folder))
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
