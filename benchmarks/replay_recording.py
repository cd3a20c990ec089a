"""Make the recording the bundled ``replay`` scenario plays: a simulated run, not a measurement.

The recording is the first 4 s of run ``fuzzy_observer`` of the bundled paper scenario at
1 ms, with measurement noise on the encoder (``plant.position_noise_std`` = 5e-5 rad,
``noise_seed`` = 7): per communication point the torque the controller applied
(``controller.tau``: the torque held over the step that ends there) and the encoder reading
(``plant.q_measured``, the noisy position). Written at full precision to
``scenarios/bundled/replay_recording.csv`` with comment lines that say so.

Run ``python benchmarks/replay_recording.py`` to write it again, ``--check`` to compare
the committed file with what this gives (exit 1 when they differ).
"""
import argparse
from pathlib import Path
import sys

from servo_cosim.scenarios import BUNDLED_DIR
from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.engine.master import simulate
from servo_cosim.scenarios.language.scenario import VariableRef, load
from servo_cosim.scenarios.language.settings import apply_settings
from servo_cosim.signals import format_table

RECORDING = BUNDLED_DIR / "replay_recording.csv"
STOP = 4.0  # [s]
RUN = "fuzzy_observer"
NOISE = ("plant.position_noise_std=5e-05", "plant.noise_seed=7")
#: Recorded variable -> (column, unit).
COLUMNS = {"controller.tau": ("tau", "N.m"), "plant.q_measured": ("q", "rad")}


def recording_text():
    """The text of the recording (see the module docstring)."""
    scenario = load("paper", stop=STOP)
    apply_settings(scenario, list(NOISE))
    scenario.record = [VariableRef(*name.split(".")) for name in COLUMNS]
    scenario.decimation = 1
    result = simulate(load_system(scenario), RUN)
    if result.status != "ok":
        raise SystemExit(f"the recording run failed: {result.message}")
    columns = [result.columns.index(name) for name in ["time", *COLUMNS]]
    rows = result.data[:, columns].tolist()
    comments = [
        "SIMULATED RECORDING, not a measurement: made by servo-cosim (benchmarks/replay_recording.py)",
        f"from run {RUN} of the bundled paper scenario, 0 .. {STOP:g} s at 1 ms, with {', '.join(NOISE)}.",
        "tau: controller.tau, the torque applied over the step that ends at the row's time;",
        "q: plant.q_measured, the encoder reading, the position plus Gaussian noise of 5e-5 rad.",
    ]
    return format_table(list(COLUMNS.values()), rows, comments)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with the committed file instead of writing it")
    parser.add_argument("--out", type=Path, default=RECORDING, help=f"where to write it (default {RECORDING})")
    args = parser.parse_args(argv)
    text = recording_text()
    if args.check:
        same = RECORDING.read_text(encoding="utf-8") == text
        print(f"{RECORDING}: {'as made by this script' if same else 'DIFFERS from what this script makes'}")
        return 0 if same else 1
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out} ({text.count(chr(10))} lines)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
