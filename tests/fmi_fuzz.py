"""Fuzz the servo-cosim FMUs through a plain C host: random call sequences, locations and states.

Usage::

    python tests/fmi_fuzz.py [--cases 50000] [--seed 1] [--batch 2000]
    python tests/fmi_fuzz.py --threads 3 [--processes 200] [--cases 10] [--seed 1]

Every case instantiates one of the three FMUs (from ``dist/``, rebuilt when
stale, or the folder ``--dist`` names: ``--dist dist/native`` fuzzes the native FMUs) with a resource location and GUID that are mostly right and sometimes
not, makes up to 20 random FMI calls (set-up, steps at right and wrong
communication points and step sizes, values of every kind incl. NaN and
infinity, unknown value references, terminate, reset, FMU states: taken,
restored, freed, serialized, and deserialized from bytes damaged in many
ways; the instance freed while calls go on), then frees the instance. Cases run in batches through
``tests/c_host/script_host.c``, one process per batch. The FMUs pass when

* no host process ends by a signal,
* no call returns fmi2Fatal and nothing is logged with status Fatal,
* every fmi2Error (and every NULL from fmi2Instantiate) comes with a message.

With ``--threads N`` every host process is a cold start with N threads
started together: thread k loads FMU k mod 3 (so different FMUs start their
Python at the same moment) and runs ``--cases`` cases of its own; each of
``--processes`` processes draws from its own seed (``--seed`` + its number).
The same three conditions hold for every thread.

It prints the counts and exits 1 on any violation. The test suite runs a
few hundred cases (``tests/test_fmi_fuzz.py``).
"""
import argparse
import json
import math
import random
import struct
import sys
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from urllib.parse import quote

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(Path(__file__).resolve().parent)]

from script_host import compile_host, run_script, run_threads  # noqa: E402

H = 1e-3
REALS = [0.0, 0.01, -0.01, 1.0, 1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf]
INTEGERS = [0, 1, 2, 3, 5, -1, 2**31 - 1, -2**31]
NATIVE_STATE_MAGIC = b"SCNATIVE"  # a native FMU's serialized state (fmu_src/native_fmus/common/fmi2_native.c)
JSON_VALUES = [10**30, 2**40, 2**31, -2**31 - 1, math.nan, math.inf, -1, 0, 1.5, "x", None, [], {}, True, False,
               [1.0] * 3, "NaN"]


@dataclass
class Target:
    """One FMU of the fuzz: its index in the host, folder, GUID, variable counts and sample states."""

    index: int
    name: str
    folder: Path
    guid: str
    n_variables: int
    states: list = field(default_factory=list)  # serialized states (bytes) taken from real runs


def locations(folder, rng):
    """A resource location: mostly a good form, sometimes a bad one."""
    path = str(Path(folder, "resources"))
    good = [Path(path).as_uri(), "file:" + quote(path), "file://localhost" + quote(path), Path(path).as_uri() + "/"]
    bad = ["", path, "http://x/y", "file://host" + quote(path), "file:///nowhere/resources", "file:" + path + "%",
           "file:" + quote(path) + "%zz", "file:" + quote(path) + "%00", "file:///tmp/%ff", "file:" + quote(path) + "?a",
           Path(path, "slavemodule.txt").as_uri(), "file:" + quote(path) + "/..%2F..%2F", "file:relative",
           "file://" + "%41" * 3000]
    return rng.choice(good) if rng.random() < 0.9 else rng.choice(bad)


def _cut(data, rng):
    """``data`` cut short at a random place."""
    return data[:rng.randrange(len(data))]


def _flipped(data, rng):
    """``data`` with 1 to 8 random bytes overwritten."""
    array = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        array[rng.randrange(len(array))] = rng.randrange(256)
    return bytes(array)


def _native_damaged(data, rng, others):
    """A native FMU's serialized state (a binary layout) with one random kind of damage.

    A field overwritten gets its checksum recomputed, so the damage reaches the checks behind it.
    """
    kind = rng.randrange(5)
    if kind == 0:  # cut
        return _cut(data, rng)
    if kind == 1:  # bytes flipped
        return _flipped(data, rng)
    if kind == 2:  # a state of another FMU
        return rng.choice(others) if others else data
    if kind == 3:  # one 8-byte field (header, variable or core state) replaced, the checksum made right
        array = bytearray(data[:-8])
        offset = 8 * rng.randrange(len(array) // 8)
        value = rng.choice(REALS + [float(i) for i in INTEGERS])
        array[offset:offset + 8] = struct.pack("<d", value) if rng.random() < 0.7 else rng.randbytes(8)
        checksum = 0xcbf29ce484222325
        for byte in array:
            checksum = ((checksum ^ byte) * 0x100000001b3) % 2**64
        return bytes(array) + struct.pack("<Q", checksum)
    return data  # intact


def damaged(data, rng, others):
    """Serialized state bytes with one random kind of damage."""
    if data.startswith(NATIVE_STATE_MAGIC):
        return _native_damaged(data, rng, others)
    header, _, body = data.partition(b"\n")
    kind = rng.randrange(9)
    if kind == 0:  # a JSON value replaced, at the top or one level down
        state = json.loads(body)
        key = rng.choice(sorted(state))
        if isinstance(state[key], dict) and state[key] and rng.random() < 0.7:
            state[key][rng.choice(sorted(state[key]))] = rng.choice(JSON_VALUES)
        elif isinstance(state[key], list) and state[key] and rng.random() < 0.7:
            state[key][rng.randrange(len(state[key]))] = rng.choice(JSON_VALUES)
        else:
            state[key] = rng.choice(JSON_VALUES)
        return header + b"\n" + json.dumps(state).encode()
    if kind == 1:  # inconsistent flags
        state = json.loads(body)
        state.update(initialized=rng.random() < 0.5, terminated=rng.random() < 0.5)
        return header + b"\n" + json.dumps(state).encode()
    if kind == 2:  # cut
        return _cut(data, rng)
    if kind == 3:  # bytes flipped
        return _flipped(data, rng)
    if kind == 4:  # another header
        return rng.choice([b"servo-cosim layer state 1 7 0x0p+0", b"servo-cosim layer state 1 2 nan",
                           b"servo-cosim layer state 1 2 inf", b"servo-cosim layer state 1 0 0x1p+0 x",
                           b"servo-cosim layer state 2 2 0x0p+0", b""]) + b"\n" + body
    if kind == 5:  # a state of another FMU
        return rng.choice(others) if others else data
    if kind == 6:  # deep nesting or garbage
        return header + b"\n" + rng.choice([b"[" * 50000, b"\xff\xfe", b"{}", b"null", b"1e999"])
    if kind == 7:  # a core state of the wrong length or with the wrong names
        state = json.loads(body)
        core = state.get("core")
        if isinstance(core, list):
            state["core"] = core[:rng.randrange(len(core) + 1)] + [0.0] * rng.randrange(3)
        elif isinstance(core, dict):  # named entries: some dropped, a foreign one added
            names = sorted(core)
            state["core"] = {name: core[name] for name in names[:rng.randrange(len(names) + 1)]}
            if rng.random() < 0.5:
                state["core"]["foreign"] = 0.0
        return header + b"\n" + json.dumps(state).encode()
    return data  # intact


def case_lines(target, rng, all_states):
    """The script of one case (after its "use" line)."""
    guid = target.guid if rng.random() < 0.95 else rng.choice(["wrong", "", target.guid.upper(), target.guid[:-1]])
    lines = [f"new f{target.index} {guid} {locations(target.folder, rng)}"]
    time = 0.0
    if rng.random() < 0.6:  # most cases start as a host would, so the calls after reach deeper states
        lines += ["setup 0.0 -", "enter", "exit"]
    for _ in range(rng.randint(1, 20)):
        kind = rng.random()
        if kind < 0.10:
            start = rng.choice([0.0, 0.0, 0.5, -1.0, math.nan, math.inf, 1e300])
            stop = rng.choice(["-", "-", repr(start + 1.0), "nan", repr(start - 1.0), "inf"])
            lines.append(f"setup {start!r} {stop}")
            time = start if math.isfinite(start) else time
        elif kind < 0.20:
            lines.append(rng.choice(["enter", "exit", "enter", "exit", "terminate", "reset"]))
            time = 0.0 if lines[-1] == "reset" else time
        elif kind < 0.45:
            t = time if rng.random() < 0.75 else rng.choice([math.nan, math.inf, -math.inf, -H, time + 123.0,
                                                               time - H, 0.0, time + 1e-12])
            h = H if rng.random() < 0.8 else rng.choice([0.0, -H, math.nan, math.inf, 5.0, 1e-9, 1e300])
            lines.append(f"step {t!r} {h!r}")
            time = t + h
        elif kind < 0.60:
            vr = rng.randrange(target.n_variables) if rng.random() < 0.9 else rng.choice([target.n_variables, 10**6])
            lines.append(f"setr {vr} {rng.choice(REALS)!r}" if rng.random() < 0.7 else f"seti {vr} {rng.choice(INTEGERS)}")
        elif kind < 0.72:
            vr = rng.randrange(target.n_variables + 2)
            lines.append(f"getr {vr}" if rng.random() < 0.6 else f"geti {vr}")
        elif kind < 0.73:  # the instance freed, its handle used on (and freed again at the end)
            lines.append("drop")
        else:
            slot = rng.randrange(3)
            action = rng.choice(["get", "set", "release", "save", "restore", "restore"])
            if action == "restore":
                source = rng.choice(target.states)
                data = damaged(source, rng, [s for s in all_states if s not in target.states])
                lines.append(f"restore {slot} {data.hex()}")
            else:
                lines.append(f"{action} {slot}")
    lines.append("free")
    return lines


def sample_states(host, targets):
    """Serialized states of real runs: before and after initialization, after steps, terminated."""
    for target in targets:
        location = Path(target.folder, "resources").as_uri()
        run = run_script(host, [f"load {target.name} {target.folder}", f"new a {target.guid} {location}",
                                "get 0", "save 0", "setup 0 -", "enter", "exit", f"step 0 {H}", f"step {H} {H}",
                                "get 0", "save 0", "terminate", "get 0", "save 0"])
        saves = [call for call in run.by_command("save") if call.status == "OK"]
        target.states = [bytes.fromhex(call.rest.split(" ", 1)[1]) for call in saves]
        if len(target.states) != 3:
            raise RuntimeError(f"{target.name}: could not take sample states:\n{run.stdout[-2000:]}")


@dataclass
class Tally:
    cases: int = 0
    calls: int = 0
    statuses: dict = field(default_factory=dict)
    signals: list = field(default_factory=list)  # (batch, last case, signal)
    fatal: list = field(default_factory=list)
    silent_errors: list = field(default_factory=list)

    def ok(self):
        return not (self.signals or self.fatal or self.silent_errors)


def prepare(scratch, dist=None):
    """Compile the host into ``scratch``, extract the FMUs there; returns (host, targets, all sample states)."""
    from servo_cosim import build_fmus
    from servo_cosim.fmu_src import default_fmu_dir
    from fmpy import extract, read_model_description
    dist = Path(dist) if dist else default_fmu_dir()
    if dist == default_fmu_dir():
        stale = [name for name in build_fmus.FMUS if build_fmus.is_stale(name)]
        if stale:
            build_fmus.build(stale)
    host = compile_host(scratch)
    targets = []
    for index, name in enumerate(build_fmus.FMUS):
        folder = Path(extract(str(dist / f"{name}.fmu"), str(Path(scratch) / name)))
        md = read_model_description(str(folder))
        targets.append(Target(index, name, folder, md.guid, len(md.modelVariables)))
    sample_states(host, targets)
    return host, targets, [s for t in targets for s in t.states]


def summary(tally):
    """One line of counts."""
    return (f"{tally.cases} cases: {tally.calls} calls, {dict(sorted(tally.statuses.items()))}, "
            f"signals {len(tally.signals)}, Fatal {len(tally.fatal)}, Error without message "
            f"{len(tally.silent_errors)}")


def fuzz(cases, seed=1, batch=2000, dist=None, report=print):
    """Run ``cases`` random cases; returns a :class:`Tally`."""
    rng = random.Random(seed)
    tally = Tally()
    with tempfile.TemporaryDirectory() as scratch:
        host, targets, all_states = prepare(scratch, dist)
        done = 0
        while done < cases:
            size = min(batch, cases - done)
            lines = [f"load {t.name} {t.folder}" for t in targets]
            for number in range(done, done + size):
                target = rng.choice(targets)
                lines += [f"case {number}", f"use {target.index}", *case_lines(target, rng, all_states)]
            run = run_script(host, lines, timeout=3600)
            check(run, tally, done // batch)
            done += size
            report(summary(tally))
    return tally


def thread_scripts(targets, threads, cases, rng, all_states):
    """The scripts of one cold-start process: thread k loads FMU k mod 3 and runs ``cases`` cases."""
    scripts = []
    for k in range(threads):
        target = targets[k % len(targets)]
        lines = [f"load {target.name} {target.folder}"]
        for number in range(cases):
            lines += [f"case {k}.{number}", *case_lines(target, rng, all_states)]
        scripts.append(lines)
    return scripts


def fuzz_threads(processes, threads=3, cases=10, seed=1, dist=None, report=print):
    """Run ``processes`` cold-start host processes of ``threads`` threads; returns a :class:`Tally`.

    Process p draws its cases from seed ``seed + p``.
    """
    tally = Tally()
    with tempfile.TemporaryDirectory() as scratch:
        host, targets, all_states = prepare(scratch, dist)
        for number in range(processes):
            rng = random.Random(seed + number)
            scripts = thread_scripts(targets, threads, cases, rng, all_states)
            code, runs = run_threads(host, scripts, scratch, timeout=3600)
            for run in runs:
                check(replace(run, returncode=0), tally, number)
            if code != 0:  # one process, one signal
                tally.signals.append((number, "threads", code))
            if (number + 1) % 10 == 0 or number + 1 == processes:
                report(f"{number + 1} processes, " + summary(tally))
    return tally


def cold_start_failures(host, targets, runs, threads=3, steps=5, before=None):
    """How many of ``runs`` cold starts of ``threads`` threads fail (a signal, or an instance not made).

    Thread k loads FMU k mod 3, instantiates it as the threads start together,
    initializes it and steps it ``steps`` times; the script ``before``, when
    given, runs on the main thread first (a host that started Python itself,
    say). Returns (failures, None or (the host's return code, a report of
    the first failed run: the host's stderr and the whole output of each
    script that failed)).
    """
    failures, first = 0, None
    with tempfile.TemporaryDirectory() as scratch:
        for _ in range(runs):
            scripts = []
            for k in range(threads):
                target = targets[k % len(targets)]
                scripts.append([f"load {target.name} {target.folder}",
                                f"new t{k} {target.guid} {Path(target.folder, 'resources').as_uri()}",
                                "setup 0.0 -", "enter", "exit",
                                *(f"step {n * H!r} {H!r}" for n in range(steps)), "free"])
            code, thread_runs = run_threads(host, scripts, scratch, timeout=600, before=before)
            failed = {f"thread {k}": run for k, run in enumerate(thread_runs[:threads])
                      if not (any(call.command == "new" and call.status == "ok" for call in run.calls)
                              and all(call.status == "OK" for call in run.by_command("step"))
                              and len(run.by_command("step")) == steps)}
            failed.update({"before": run for run in thread_runs[threads:]
                           if any(call.status != "ok" for call in run.calls
                                  if call.command in ("libpython", "pystart", "new"))})
            if code != 0 or failed:
                failures += 1
                first = first or (code, "\n".join([f"host stderr: {thread_runs[0].stderr[-3000:]}",
                                                    *(f"--- {name}:\n{run.stdout[-6000:]}"
                                                      for name, run in failed.items())]))
    return failures, first


def check(run, tally, batch):
    case = None
    for call in run.calls:
        if call.command == "case":
            case = call.status
            tally.cases += 1
            continue
        if call.command in ("load", "use"):
            continue
        tally.calls += 1
        tally.statuses[call.status] = tally.statuses.get(call.status, 0) + 1
        if call.status == "Fatal" or any(status == "Fatal" for status, _ in call.messages):
            tally.fatal.append((case, call))
        if call.status in ("Error", "null") and not call.messages:
            tally.silent_errors.append((case, call))
        if call.command == "new" and call.status == "null" and len(call.messages) != 1:
            tally.silent_errors.append((case, call))
    if run.returncode != 0:
        tally.signals.append((batch, case, run.returncode))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=None,
                        help="number of cases (default 50000; with --threads: per thread, default 10)")
    parser.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    parser.add_argument("--batch", type=int, default=2000, help="cases per host process (default 2000)")
    parser.add_argument("--threads", type=int, default=0,
                        help="threads per host process, each starting an FMU cold (default 0: one thread)")
    parser.add_argument("--processes", type=int, default=200, help="host processes with --threads (default 200)")
    parser.add_argument("--dist", help="folder of the FMUs (default dist/, rebuilt when stale)")
    args = parser.parse_args(argv)
    if args.threads:
        tally = fuzz_threads(args.processes, args.threads, args.cases or 10, args.seed, args.dist)
    else:
        tally = fuzz(args.cases or 50000, args.seed, args.batch, args.dist)
    print(f"cases {tally.cases}, calls {tally.calls}, signals {len(tally.signals)}, Fatal {len(tally.fatal)}, "
          f"Error without a message {len(tally.silent_errors)}")
    for label, found in (("signal", tally.signals), ("Fatal", tally.fatal), ("silent", tally.silent_errors)):
        for item in found[:5]:
            print(f"  {label}: {item}")
    return 0 if tally.ok() else 1


if __name__ == "__main__":
    sys.exit(main())
