"""Build the servo-cosim FMUs into a folder (``servo-cosim build``, :func:`servo_cosim.scenarios.api.build`)."""
from pathlib import Path

from servo_cosim import build_fmus
from servo_cosim.fmu_src import FMUS, TABLE_FMUS, default_fmu_dir
from servo_cosim.scenarios.engine import stepping
from servo_cosim.scenarios.language.errors import ScenarioError, closest

__all__ = ["build_into", "build_native_into"]


def build_into(dest=None, names=None, params=None):
    """Build the named FMUs (default all) into ``dest``, and the master's C stepping loop when it is stale.

    Parameters
    ----------
    dest : str or pathlib.Path, optional
        The folder, created when missing (default ``dist/``, where runs look).
    names : list of str, optional
        Model identifiers (``"FrictionJoint"`` ...); default every FMU.
    params : str or pathlib.Path, optional
        A parameter file (from ``identify`` or ``design``) baked into the
        controller FMU as its start values.

    Returns
    -------
    list of pathlib.Path
        The FMUs written.

    Raises
    ------
    servo_cosim.scenarios.language.errors.ScenarioError
        An unknown FMU name (the closest suggested), a parameter file that
        is unreadable or refused.
    build_fmus.NativeLayerError
        The native layer could not be built (e.g. no C compiler; the message names the fix).
    """
    dest = Path(dest) if dest is not None else default_fmu_dir()
    per_table = [name for name in names or () if name in TABLE_FMUS]
    if per_table:
        raise ScenarioError(None, None, f"{per_table[0]} is built per table: name it in a scenario with "
                                        f"fmu = \"{per_table[0]}\" and table = \"FILE.csv\", and `servo-cosim run` "
                                        f"builds it (docs/scenarios.md#table-sources)")
    unknown = [name for name in names or () if name not in FMUS]
    if unknown:
        raise ScenarioError(None, None, f"unknown FMU '{unknown[0]}'{closest(unknown[0], FMUS)}; "
                                        f"choose from {', '.join(FMUS)}")
    try:
        built = build_fmus.build(list(names) if names else None, dest, params)
    except ValueError as error:  # a parameter file that is unreadable or refused: names the file and value
        raise ScenarioError(None, None, str(error)) from None
    stepping.ensure_built()  # the master's C stepping loop (a per-user cache; without it runs step in Python)
    return built


def build_native_into(dest=None, names=None, params=None, platforms=None):
    """Build the native FMUs (default every one with a C core) into ``dest`` (default ``dist/native``).

    Parameters as for :func:`build_into`; ``platforms``: FMI platforms (default linux64 and win64).

    Raises
    ------
    servo_cosim.scenarios.language.errors.ScenarioError
        An unknown FMU name, an FMU without a C core, a refused parameter file.
    build_fmus.NativeToolchainError
        A compiler is missing (the message names the package) or failed; nothing is written.
    """
    unknown = [name for name in names or () if name not in FMUS]
    if unknown:
        raise ScenarioError(None, None, f"unknown FMU '{unknown[0]}'{closest(unknown[0], FMUS)}; "
                                        f"choose from {', '.join(FMUS)}")
    try:
        return build_fmus.build_native(list(names) if names else None, dest, params, platforms)
    except ValueError as error:
        raise ScenarioError(None, None, str(error)) from None
