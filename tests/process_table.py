"""The processes of this machine as Linux's /proc lists them: who is in a process group, whose child is who.

For the tests and benchmarks that stop a command with a signal and look for what it left running.
"""
from pathlib import Path


def _stats():
    """(pid, its /proc folder, the fields after the command name: state, ppid, pgrp, ...) of each process."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended meanwhile
            continue
        yield int(stat.parent.name), stat.parent, fields


def group_members(group):
    """Live (not zombie) processes of a process group."""
    return [pid for pid, _, fields in _stats() if int(fields[2]) == group and fields[0] != "Z"]


def children(pid, marker):
    """Children of ``pid`` whose command line holds the bytes ``marker``."""
    found = []
    for child, folder, fields in _stats():
        if int(fields[1]) != pid:
            continue
        try:
            command = (folder / "cmdline").read_bytes()
        except OSError:
            continue
        if marker in command:
            found.append(child)
    return found
