/*
 * Checks the layer makes before it hands anything to pythonfmu, whose binary
 * trusts its input (an unusable resource location makes it call a NULL class:
 * a segmentation fault in the host). Each returns 0 when the input is usable,
 * else -1 with the problem and its fix written into `problem`.
 */
#ifndef SERVO_COSIM_FMI2_CHECKS_H
#define SERVO_COSIM_FMI2_CHECKS_H

#include <stddef.h>

/*
 * Decode an FMI 2.0 resource location (a file URI: file:///p, file:/p,
 * file://localhost/p, percent-encoded; resource_uri.h) into the absolute folder path `folder`,
 * and check that the folder holds slavemodule.txt and the slave module it
 * names, in a form pythonfmu reads as it is.
 */
int resource_folder(const char *location, char *folder, size_t folder_size, char *problem,
                    size_t problem_size);

/* The module named on the first line of folder/slavemodule.txt, as pythonfmu reads it; 0 or -1. */
int slave_module_name(const char *folder, char *module, size_t size);

/*
 * Is the ELF shared library at `path` complete: is every byte its program and
 * section headers point to inside the file? A truncated library maps pages
 * beyond the end of the file, and the first touch of one is a SIGBUS.
 */
int library_is_complete(const char *path, char *problem, size_t problem_size);

#endif
