"""Make the recording the bundled ``replay`` scenario plays: a simulated run, not a measurement.

The recording is the first 4 s of run ``fuzzy_observer`` of the bundled paper scenario at
1 ms, with measurement noise on the encoder (``plant.position_noise_std`` = 5e-5 rad,
``noise_seed`` = 7): per communication point the torque the controller applied
(``controller.tau``: the torque held over the step that ends there) and the encoder reading
(``plant.q_measured``, the noisy position). Written at full precision to
``scenarios/bundled/replay_recording.csv`` with comment lines that say so.

Run ``python benchmarks/replay_recording.py`` to write it again, ``--check`` to compare
the committed file with what this gives (exit 1 when they differ), ``--figure PNG`` to run
the replay scenario and draw its fit (``docs/figures/replay_fit.png``) and print its metric.
"""
import argparse
from pathlib import Path
import sys

import servo_cosim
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


def draw_fit(path):
    """Run the bundled replay scenario, draw the recorded and simulated positions and the fit error to ``path``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    result = servo_cosim.run("replay")
    figure, (positions, nominal, others) = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    first = result["as_recorded"]
    time = first["time"]
    positions.plot(time, first["recording.q"], ".", color="0.6", markersize=2, label="recorded q (encoder, noisy)")
    print(f"{'run':<14}{'RMS fit error [rad]':>21}{'max [rad]':>12}")
    for name, style in (("as_recorded", "k-"), ("friction_low", "C0--"), ("inertia_high", "C1-.")):
        run = result[name]
        error = run["recording.q"] - run["plant.q"]
        rms = run.metrics["rms_error"]
        print(f"{name:<14}{rms:>21.3e}{run.metrics['max_error']:>12.3e}")
        positions.plot(time, run["plant.q"], style, linewidth=1, label=f"simulated, {name}")
        (nominal if name == "as_recorded" else others).plot(
            time, 1e3 * error, style, linewidth=0.7, label=f"{name}: RMS {1e3 * rms:.3g} mrad")
    noise = 5e-5
    nominal.axhspan(-1e3 * noise, 1e3 * noise, color="0.85", label="+- the recording's noise (5e-5 rad)")
    positions.set(ylabel="position [rad]", title="(a) recorded and simulated position (the recording is simulated)")
    nominal.set(ylabel="fit error [mrad]", title="(b) recorded - simulated, the plant as recorded")
    others.set(ylabel="fit error [mrad]", xlabel="time t [s]", title="(c) recorded - simulated, other plants")
    for axes in (positions, nominal, others):
        axes.grid(alpha=0.3)
        axes.legend(fontsize=8, loc="best")
    figure.suptitle("replay: a recorded torque into the plant, open loop (servo-cosim run replay)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    print(f"wrote {path}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with the committed file instead of writing it")
    parser.add_argument("--out", type=Path, default=RECORDING, help=f"where to write it (default {RECORDING})")
    parser.add_argument("--figure", type=Path, metavar="PNG", help="run the replay scenario and draw its fit there")
    args = parser.parse_args(argv)
    if args.figure:
        draw_fit(args.figure)
        return 0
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
