/* fmi2Instantiate's text arguments (see resource_uri.h). */
#include "resource_uri.h"

#include <ctype.h>
#include <stdio.h>
#include <string.h>

static int hex_value(char c)
{
    if (c >= '0' && c <= '9')
        return c - '0';
    c = (char)tolower((unsigned char)c);
    return c >= 'a' && c <= 'f' ? c - 'a' + 10 : -1;
}

static int starts_with_nocase(const char *text, const char *prefix)
{
    for (; *prefix; ++text, ++prefix)
        if (tolower((unsigned char)*text) != tolower((unsigned char)*prefix))
            return 0;
    return 1;
}

int uri_is_utf8(const char *text)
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

int uri_decode_location(const char *location, char *folder, size_t folder_size, char *problem,
                        size_t problem_size)
{
    if (!starts_with_nocase(location, "file:"))
        FAIL("the resource location '%.300s' is not a file URI: an FMI 2.0 host passes the FMU's resources "
             "folder as file:///absolute/path (or file:/absolute/path)", location);
    const char *rest = location + 5;
    if (strncmp(rest, "//", 2) == 0) { /* an authority: empty or localhost */
        rest += 2;
        if (starts_with_nocase(rest, "localhost/"))
            rest += 9;
        else if (rest[0] != '/')
            FAIL("the resource location '%.300s' names another host; only local folders (file:///path) "
                 "can be loaded", location);
    }
    if (rest[0] != '/')
        FAIL("the resource location '%.300s' has no absolute path: pass file:///absolute/path", location);
    size_t n = 0;
    for (const char *p = rest; *p; ++p) {
        char c = *p;
        if (c == '?' || c == '#')
            FAIL("the resource location '%.300s' has a query or fragment ('%c'); percent-encode it in a "
                 "folder name (%%%02X)", location, c, (unsigned char)c);
        if (c == '%') {
            int high = hex_value(p[1]), low = high < 0 ? -1 : hex_value(p[2]);
            if (low < 0)
                FAIL("the resource location '%.300s' has a malformed percent-encoding at '%.3s'; "
                     "'%%' must be followed by two hex digits", location, p);
            c = (char)(high * 16 + low);
            if (c == '\0')
                FAIL("the resource location '%.300s' encodes a NUL byte (%%00)", location);
            p += 2;
        }
        if (n + 1 >= folder_size)
            FAIL("the resource location '%.300s' is longer than a path can be here (%zu bytes)", location,
                 folder_size - 1);
        folder[n++] = c;
    }
    while (n > 1 && folder[n - 1] == '/') /* file:///x/resources/ */
        --n;
    folder[n] = '\0';
    return 0;
}

int uri_resource_folder(const char *location, char *folder, size_t folder_size, char *problem,
                        size_t problem_size)
{
    if (uri_decode_location(location, folder, folder_size, problem, problem_size) != 0)
        return -1;
    size_t n = strlen(folder);
    /* /C:/path is the drive path C:/path */
    if (n >= 3 && isalpha((unsigned char)folder[1]) && folder[2] == ':')
        memmove(folder, folder + 1, n);
    if (!uri_is_utf8(folder))
        FAIL("the resources folder '%.300s' (from '%.300s') is not valid UTF-8; extract the FMU into a folder "
             "with a UTF-8 name", folder, location);
    return 0;
}
