"""Give the Python code of a built FMU a package name of its own build.

pythonfmu bundles a slave's code into ``resources/`` under its plain names
(``friction_joint_slave``, ``core_slave``, ``plant``) and its binary imports
them into the host's one interpreter, where the first import of a name wins:
a second build of FrictionJoint (another J default) would run the first
build's code, a host with its own module ``plant`` could not instantiate it,
and a broken ``core_slave.py`` in one FMU would go unnoticed when another FMU
had loaded its copy first.

:func:`isolate_python_code` rewrites a built FMU so that its code is the
package ``servo_cosim_fmu_<id>_<build>`` (``<build>``: the GUID's hex digits)
with the slave script and ``core_slave`` inside it, imported relatively, and
``resources/slavemodule.txt`` names a small entry module next to the package
(:data:`ENTRY_TEMPLATE`). The core package imports its own modules relatively
already; its imports of the shared package (``from servo_cosim.common.stribeck import ...``),
bundled next to it, become relative ones (``from ..common.stribeck import ...``),
and so do the slave script's imports of the core package and ``core_slave``.

The names cover a build, not what its files hold later: a copy of an FMU
whose Python files were edited inside the archive keeps the GUID and so the
names. The native layer tells such a copy from the original by a digest of the
sources (``fmu_src/native/code_identity.h``) and refuses whichever of the two
codes comes second in a process.

This module runs at build time only (standard library).
"""
import re
import zipfile
from pathlib import Path
from xml.etree import ElementTree

RESOURCES = "resources/"
SUPPORT_MODULE = "core_slave"
#: Packages every FMU bundles next to its core package (what the plant and controller share).
SHARED_PACKAGES = ("common",)

ENTRY_TEMPLATE = '''"""Entry module of the FMU {name}, build {guid} (written by build_fmus.py).

The FMU's Python code is the package {package}, named for this build only, so
that two FMUs, two builds of one FMU and a host's own modules of the same names
never share code in one interpreter.

pythonfmu 0.7 imports this module once, then executes its text again at every
fmi2Instantiate in a fresh local namespace, to find the slave class among the
classes that text binds; every class found that way stays referenced for
good (a few kB per instance). This text therefore binds no class: it
publishes the slave class in the module namespace under the name "" as well,
which is the name pythonfmu takes from the module when it finds no class.
"""
import importlib

globals()[""] = globals()["{name}"] = importlib.import_module("{package}.{script}").{name}
importlib.import_module("{package}.{support}").hold_namespace(globals())
'''


def package_name(name, guid):
    """The package of build ``guid`` of FMU ``name``: ``servo_cosim_fmu_<name>_<hex digits of guid>``."""
    digits = re.sub(r"[^0-9A-Za-z]", "", guid)
    return f"servo_cosim_fmu_{name}_{digits}"


def relative_imports(source, modules):
    """``source`` with every ``from [servo_cosim.]<module> import`` of ``modules`` made relative.

    In the source tree a slave script imports its core as ``servo_cosim.plant``; inside
    the FMU that core sits beside the script in the build's package, as ``.plant``.

    Raises
    ------
    ValueError
        When a module of ``modules`` is imported another way (``import plant``),
        which a package cannot rename.
    """
    names = "|".join(map(re.escape, modules))
    bare = re.search(rf"^\s*import\s+(?:servo_cosim\.)?({names})\b", source, flags=re.MULTILINE)
    if bare:
        raise ValueError(f"the slave script imports {bare.group(1)} with a plain `import`; write "
                         f"`from servo_cosim.{bare.group(1)} import ...` so the build can give it a package of its own")
    return re.sub(rf"^(\s*)from\s+(?:servo_cosim\.)?({names})(\s+import\b)", r"\1from .\2\3", source,
                  flags=re.MULTILINE)


def isolate_python_code(fmu_path, name, script, package):
    """Move the FMU's Python code into a package of its build; rewrites ``fmu_path`` in place.

    Parameters
    ----------
    fmu_path : str or pathlib.Path
        An FMU pythonfmu built from ``fmu_src/<script>`` with ``core_slave.py``
        and the core package ``package`` as project files.
    name : str
        Model identifier, also the slave class name.
    script : str
        File name of the slave script, e.g. ``"friction_joint_slave.py"``.
    package : str
        The core package bundled with it (``"plant"`` or ``"controller"``); the
        :data:`SHARED_PACKAGES` are bundled next to it.

    Returns
    -------
    str
        The package name.
    """
    fmu_path = Path(fmu_path)
    with zipfile.ZipFile(fmu_path) as archive:
        infos = archive.infolist()
        members = {info.filename: archive.read(info.filename) for info in infos}
    guid = ElementTree.fromstring(members["modelDescription.xml"]).get("guid")
    isolated = package_name(name, guid)
    stem = Path(script).stem
    moved = {RESOURCES + script, RESOURCES + SUPPORT_MODULE + ".py"}
    packages = (package,) + SHARED_PACKAGES
    moved |= {member for member in members if member.startswith(tuple(f"{RESOURCES}{p}/" for p in packages))}
    missing = sorted(m for m in moved | {f"{RESOURCES}{p}/__init__.py" for p in packages} if m not in members)
    if missing or RESOURCES + "slavemodule.txt" not in members:
        raise ValueError(f"{fmu_path}: not a pythonfmu build of {script} (missing {missing or 'slavemodule.txt'})")
    date = next(info.date_time for info in infos if info.filename == RESOURCES + script)
    entry = ENTRY_TEMPLATE.format(name=name, guid=guid, package=isolated, script=stem, support=SUPPORT_MODULE)
    with zipfile.ZipFile(fmu_path, "w", zipfile.ZIP_DEFLATED) as archive:
        for info in infos:
            member, data = info.filename, members[info.filename]
            if member == RESOURCES + "slavemodule.txt":
                data = f"{isolated}_entry\n".encode()
            elif member == RESOURCES + script:
                data = relative_imports(data.decode("utf-8"), [SUPPORT_MODULE, package]).encode("utf-8")
            if member in moved:
                info = _entry(f"{RESOURCES}{isolated}/{member[len(RESOURCES):]}", info.date_time, info.external_attr)
            archive.writestr(info, data)
        archive.writestr(_entry(f"{RESOURCES}{isolated}/__init__.py", date),
                         f'"""The Python code of the FMU {name}, build {guid}."""\n')
        archive.writestr(_entry(f"{RESOURCES}{isolated}_entry.py", date), entry)
    return isolated


def _entry(name, date_time, external_attr=0o100644 << 16):
    info = zipfile.ZipInfo(name, date_time=date_time)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = external_attr
    return info
