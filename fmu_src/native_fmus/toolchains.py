"""Compile a native FMU's binaries: its C core, the FMI 2.0 layer and a glue file, per platform.

One :class:`Toolchain` per FMI platform folder (``TOOLCHAINS``): gcc for ``linux64``,
MinGW-w64's gcc for ``win64`` (a DLL that needs nothing but the Windows C runtime:
libgcc linked in statically). Every binary is built with ``CFLAGS``: no FMA contraction
and no fast-math, so that the cores compute what the Python cores compute, operation by
operation (the same bits on the same C library).

This module runs at build time only (standard library and the compilers).
"""
from dataclasses import dataclass
import re
import shutil
import subprocess
from pathlib import Path

__all__ = ["CFLAGS", "TOOLCHAINS", "PLATFORMS", "installed_platforms", "Toolchain", "NativeToolchainError", "LAYER_SOURCES",
           "model_sources", "c_files", "source_files", "glue_source", "compile_binary"]

NATIVE_FMUS = Path(__file__).resolve().parent
COMMON = NATIVE_FMUS / "common"
# The FMI 2.0 ABI and the state machine shared with the pythonfmu FMUs' layer.
SHARED = NATIVE_FMUS.parent / "native"

#: What every native binary is compiled with.
CFLAGS = ["-O2", "-std=c11", "-ffp-contract=off", "-fno-fast-math", "-Wall"]

#: The FMI layer's C files, linked into every native FMU's binary; a shared C file of common/ is linked
#: when a file of the binary includes its header (``pymath.h``: ``pymath.c``), see :func:`c_files`.
LAYER_SOURCES = [COMMON / "fmi2_native.c", SHARED / "fmi2_lifecycle.c"]
_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"', re.MULTILINE)


class NativeToolchainError(Exception):
    """A compiler a native FMU needs is missing or failed; the message names the fix."""


@dataclass(frozen=True)
class Toolchain:
    """How to compile one FMI platform's binary.

    Attributes
    ----------
    platform : str
        FMI 2.0 platform folder, ``binaries/<platform>/``.
    compiler : str
        The C compiler's command.
    extension : str
        The binary's file extension (``.so``, ``.dll``).
    flags : tuple of str
        Options beyond ``CFLAGS``.
    libraries : tuple of str
        Link options after the sources.
    package : str
        The Debian/Ubuntu package that provides ``compiler``.
    """

    platform: str
    compiler: str
    extension: str
    flags: tuple
    libraries: tuple
    package: str

    def command(self):
        """The compiler's path; :class:`NativeToolchainError` naming the package when it is missing."""
        path = shutil.which(self.compiler)
        if path is None:
            raise NativeToolchainError(
                f"{self.compiler} is not installed, so no {self.platform} binary can be built; install it "
                f"(Debian/Ubuntu: `apt-get install {self.package}`), or build for the other platforms only "
                f"(`servo-cosim build --native --platform linux64`)")
        return path


TOOLCHAINS = {
    "linux64": Toolchain("linux64", "gcc", ".so", ("-shared", "-fPIC", "-fvisibility=hidden"), ("-lm",), "gcc"),
    # MinGW's own printf (C99 formats such as %zu in messages); libgcc inside the DLL
    "win64": Toolchain("win64", "x86_64-w64-mingw32-gcc", ".dll",
                       ("-shared", "-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc"), (), "gcc-mingw-w64-x86-64"),
}
#: The platforms a native FMU is built for unless the user names fewer.
PLATFORMS = tuple(TOOLCHAINS)


def installed_platforms():
    """The platforms of :data:`PLATFORMS` whose compiler is installed here, and those left out.

    Returns
    -------
    tuple
        ``(installed, missing)``, two lists of platform names.
    """
    installed = [p for p in PLATFORMS if shutil.which(TOOLCHAINS[p].compiler)]
    return installed, [p for p in PLATFORMS if p not in installed]


def model_sources(name):
    """The C files of model ``name``'s core (``fmu_src/native_fmus/<name>/*.c``); [] when it has none yet."""
    return sorted((NATIVE_FMUS / name).glob("*.c"))


def c_files(core):
    """The C files and headers of a binary whose core is the folder ``core``: ``(sources, headers)``.

    The core's C files and the layer's, then every shared C file of ``common/`` whose header one
    of them includes, transitively. Each core links what it uses and nothing else, so two
    cores may keep helpers of the same name apart. The generated headers are not listed.
    """
    folders = [Path(core), COMMON, SHARED]
    sources = [*sorted(Path(core).glob("*.c")), *LAYER_SOURCES]
    headers = []
    queue = list(sources) + sorted(Path(core).glob("*.h"))
    while queue:
        for included in _INCLUDE.findall(queue.pop().read_text(encoding="utf-8")):
            header = next((folder / included for folder in folders if (folder / included).is_file()), None)
            if header is None or header in headers:
                continue  # a generated header, or seen
            headers.append(header)
            queue.append(header)
            source = header.with_suffix(".c")
            if source.parent == COMMON and source.is_file() and source not in sources:
                sources.append(source)
                queue.append(source)
    return sources, sorted(headers, key=lambda h: (h.parent != Path(core), str(h)))


def source_files(name):
    """Every C file and header model ``name``'s binary is compiled from (its staleness sources)."""
    return [*sorted(COMMON.glob("*.[ch]")), *sorted((NATIVE_FMUS / name).glob("*.[ch]")), *LAYER_SOURCES,
            SHARED / "fmi2_abi.h", SHARED / "fmi2_lifecycle.h", Path(__file__).resolve()]


def glue_source(name, guid):
    """The C file that makes the layer export model ``name`` and check the build's GUID."""
    return (f"/* {name}'s native FMU: the model the FMI layer exports and its build's GUID (generated). */\n"
            f'#include "fmi2_native.h"\n\n'
            f"extern const NativeModel {name}_MODEL;\n"
            f"const NativeModel *const NATIVE_MODEL = &{name}_MODEL;\n"
            f'const char NATIVE_GUID[] = "{guid}";\n')


def compile_binary(platform, name, generated, output, core=None):
    """Compile model ``name``'s binary for ``platform`` into ``output``.

    Parameters
    ----------
    platform : str
        A key of ``TOOLCHAINS``.
    name : str
        Model identifier; its core is ``fmu_src/native_fmus/<name>/*.c``.
    generated : pathlib.Path
        Folder with the generated ``<name>_variables.h`` and ``<name>_glue.c``.
    output : pathlib.Path
        The binary to write.
    core : pathlib.Path, optional
        The folder of the core's C files (default ``fmu_src/native_fmus/<name>``; a test model's elsewhere).

    Raises
    ------
    NativeToolchainError
        The compiler is missing, or it failed (its first error lines in the message).
    """
    toolchain = TOOLCHAINS[platform]
    core = Path(core) if core is not None else NATIVE_FMUS / name
    includes = ["-I", str(generated), "-I", str(core), "-I", str(COMMON), "-I", str(SHARED)]
    sources = [*c_files(core)[0], Path(generated) / f"{name}_glue.c"]
    command = [toolchain.command(), *CFLAGS, *toolchain.flags, *includes, "-o", str(output),
               *map(str, sources), *toolchain.libraries]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        errors = [line for line in done.stderr.splitlines() if "error" in line][:3] or done.stderr.splitlines()[-3:]
        raise NativeToolchainError(f"{toolchain.compiler} could not compile {name}'s {platform} binary: "
                                   + " | ".join(errors))
