/*
 * Which Python code an FMU brings, and one code per package name in a process (code_identity.c).
 *
 * pythonfmu imports the module named in resources/slavemodule.txt, and a
 * process imports a name once: a second FMU that names the same module runs
 * the first one's code. Builds name their code after their GUID
 * (fmu_src/namespace.py), but a copy of an FMU whose Python files were edited
 * in the archive keeps the GUID and the names. The layer therefore computes a
 * digest of the Python sources an instance would import, and the first
 * instance of a module name in the process claims that name for its code; an
 * instance whose code differs from the claimed one is refused.
 */
#ifndef SERVO_COSIM_CODE_IDENTITY_H
#define SERVO_COSIM_CODE_IDENTITY_H

#include <stddef.h>

#define CODE_DIGEST_HEX 16 /* hex digits of a digest (64-bit FNV-1a) */

/*
 * The digest of every *.py file under the folder `resources` (symlinked
 * folders and folders deeper than 16 levels are not looked into; its path
 * relative to the folder, '/'-separated, in byte order; for each: the path,
 * a NUL byte, the size as 8 little-endian bytes, the contents). The build
 * computes the same digest (code_digest in fmu_src/native_layer.py).
 * Returns 0, or -1 with the reason in problem.
 */
int code_digest(const char *resources, char digest[CODE_DIGEST_HEX + 1], char *problem, size_t size);

/*
 * Claim the module name `module` for the code `digest` from `folder`, for the
 * whole process (every servo-cosim FMU shares the claims). Returns 0 when the
 * name is unclaimed (now it is) or claimed for the same code; -1 when it is
 * claimed for other code, with the claimant's folder and digest in
 * other_folder and other_digest.
 */
int code_claim(const char *module, const char *digest, const char *folder, char *other_folder, size_t size,
               char other_digest[CODE_DIGEST_HEX + 1]);

#endif
