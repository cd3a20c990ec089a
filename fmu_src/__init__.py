"""pythonfmu slaves, one per FMU, built by ``build_fmus.py``; the FMUs servo-cosim builds.

The names here are shared by the build and by the commands that find the FMUs, so that
finding an FMU never imports the build.
"""
import os
from pathlib import Path


def _umask():
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: What a plain ``open()`` gives a new file; the build's and the commands' whole-file writes
#: (a temporary file renamed into place) give theirs the same (``tempfile.mkstemp`` makes them private).
PLAIN_FILE_MODE = 0o666 & ~_umask()

#: Model identifier -> (slave script in this folder, core package bundled with it); every FMU also
#: bundles the package the cores share (`namespace.SHARED_PACKAGES`).
FMUS = {
    "FrictionJoint": ("friction_joint_slave.py", "plant"),
    "FuzzyFrictionController": ("fuzzy_friction_controller_slave.py", "controller"),
    "ReferenceTrajectory": ("reference_trajectory_slave.py", "controller"),
}
#: The FMUs built once per table they carry (``build_fmus.build_table``), not by ``servo-cosim build``:
#: model identifier -> (slave script, core package), as in :data:`FMUS`.
TABLE_FMUS = {
    "TableSource": ("table_source_slave.py", "signals"),
}


def default_fmu_dir():
    """Where the FMUs are built and found by default: ``dist/`` in the current directory.

    Never inside the installation, which may be read-only and is shared by every
    project of the environment.
    """
    return Path.cwd() / "dist"
