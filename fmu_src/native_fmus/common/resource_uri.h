/*
 * The checks of fmi2Instantiate's text arguments in a native FMU, portable C (linux64 and
 * win64): the resource location as a file URI in every form FMI 2.0 hosts pass, the
 * instance name as UTF-8. The pythonfmu FMUs' layer (fmu_src/native/fmi2_checks.c) uses the
 * same decoding and UTF-8 check, and also inspects the Python files a native FMU has not.
 */
#ifndef SERVO_COSIM_RESOURCE_URI_H
#define SERVO_COSIM_RESOURCE_URI_H

#include <stddef.h>

/* 1 when text is valid UTF-8 (no overlong forms, no UTF-16 surrogates), else 0. */
int uri_is_utf8(const char *text);

/*
 * The path of a file URI, percent-decoded: file:///path, file:/path, file://localhost/path,
 * trailing slashes dropped. Returns 0, or -1 with the reason in problem. The pythonfmu FMUs'
 * layer (fmu_src/native/fmi2_checks.c) decodes with it too.
 */
int uri_decode_location(const char *location, char *folder, size_t folder_size, char *problem,
                        size_t problem_size);

/*
 * The local folder of a resource location: file:///path, file:/path, file://localhost/path,
 * percent-encoded, a Windows drive as file:///C:/path (-> C:/path). Returns 0, or -1 with
 * the reason in problem. The folder need not exist: a native FMU reads nothing from it.
 */
int uri_resource_folder(const char *location, char *folder, size_t folder_size, char *problem,
                        size_t problem_size);

#endif
