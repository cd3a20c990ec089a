"""Run FMI call scripts through the plain C host ``tests/c_host/script_host.c``.

:func:`compile_host` builds the host with gcc; :func:`run_script` feeds it
script lines and parses what it prints into one :class:`Call` per command,
with the messages logged during the call. The host process has no Python in
it, so the FMU's layer loads libpython itself, as in any C tool.
"""
import os
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

SOURCE = Path(__file__).resolve().parent / "c_host" / "script_host.c"
STATUSES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


@dataclass
class Call:
    """One script command: its name, the status it printed, the messages logged and the rest of its line."""

    command: str
    status: str
    messages: list = field(default_factory=list)  # (status, text)
    rest: str = ""

    @property
    def texts(self):
        return [text for _, text in self.messages]


@dataclass
class Run:
    returncode: int
    calls: list
    stdout: str
    stderr: str = ""

    def by_command(self, command):
        return [call for call in self.calls if call.command == command]


def compile_host(folder, platform="linux64"):
    """Compile the script host into ``folder`` for ``platform`` (linux64, or win64 with MinGW-w64); warnings fail."""
    if platform == "win64":
        exe = Path(folder) / "script_host.exe"
        command = ["x86_64-w64-mingw32-gcc", "-O2", "-Wall", "-Wextra", "-D__USE_MINGW_ANSI_STDIO=1",
                   "-static-libgcc", "-static", "-pthread", "-o", str(exe), str(SOURCE)]
    else:
        exe = Path(folder) / "script_host"
        command = ["gcc", "-O2", "-Wall", "-Wextra", "-pthread", "-o", str(exe), str(SOURCE), "-ldl"]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0 or result.stderr:
        raise RuntimeError(f"the script host does not compile cleanly:\n{result.stderr}")
    return exe


def host_environment():
    """The environment of a host without Python: no preloads, no Python paths."""
    return {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}


def parse(stdout):
    """The calls of a script host's output."""
    calls, pending = [], []
    for line in stdout.split("\n"):  # only \n ends a line: a message may hold \r, \v, \x1c ...
        if not line:
            continue
        if line.startswith("log "):
            _, status, *text = line.split(" ", 2)
            pending.append((status, text[0] if text else ""))
            continue
        command, _, rest = line.partition(" ")
        status, _, rest = rest.partition(" ")
        calls.append(Call(command, status, pending, rest))
        pending = []
    return calls


def run_script(host, lines, timeout=600, wine=None):
    """Run ``lines`` (str commands) through ``host``; returns a :class:`Run`.

    A negative return code is the signal that ended the host. ``wine``: the environment to run a
    win64 host in under Wine (``WINEPREFIX``...), None for a host of this platform.
    """
    command = ["wine", str(host)] if wine is not None else [str(host)]
    result = subprocess.run(command, input="\n".join(lines) + "\n", capture_output=True,
                            text=True, env=wine if wine is not None else host_environment(), timeout=timeout,
                            errors="replace")
    return Run(result.returncode, parse(result.stdout), result.stdout, result.stderr)


def run_threads(host, scripts, folder, timeout=600, before=None):
    """Run each script (a list of str commands) on a thread of its own in one host process.

    The threads start together; the script ``before``, when given, runs on the
    main thread first. Returns the host's return code (negative: the signal
    that ended it) and one :class:`Run` per script (its return code and
    stderr are the host's), in the order of ``scripts``, with the run of ``before`` last when
    given. The script files and their outputs are written to ``folder``.
    """
    def write(name, lines):
        path = Path(folder) / name
        path.write_text("\n".join(lines) + "\n")
        return path

    paths = [write(f"thread{k}.script", lines) for k, lines in enumerate(scripts)]
    first = ["--before", str(write("before.script", before))] if before is not None else []
    result = subprocess.run([str(host), *first, *map(str, paths)], capture_output=True, text=True,
                            env=host_environment(), timeout=timeout, errors="replace")
    runs = []
    for path in paths + ([Path(first[1])] if first else []):
        out = Path(f"{path}.out")
        stdout = out.read_text(errors="replace") if out.exists() else ""
        runs.append(Run(result.returncode, parse(stdout), stdout, result.stderr))
    return result.returncode, runs


def guid_of(folder):
    """The GUID in an extracted FMU's modelDescription.xml."""
    from xml.etree import ElementTree
    return ElementTree.parse(Path(folder) / "modelDescription.xml").getroot().get("guid")
