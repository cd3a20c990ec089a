"""Mutation testing of the cores: how many deliberate bugs do the tests catch, file by file?

    pip install -e ".[mutation]"
    python benchmarks/mutation.py                      # every core file, one at a time
    python benchmarks/mutation.py plant/friction.py    # one file
                                                       # -> benchmarks/results/mutation.json

For each core file it runs ``mutmut run`` on that file's mutants only. The core files and
the fast unit tests that judge them are ``[tool.mutmut]`` in pyproject.toml. mutmut changes
one operator, number, name or string at a time; each mutant runs only the tests that call
the mutated function, fastest first, stopping at the first failure. A mutant no test fails
"survived".

mutmut names a mutated module after its file's path and puts its copy of the source first
on sys.path, so the project must look to mutmut as the tests see it: a folder
``servo_cosim/`` holding the package. The repository root is the package itself, so the
script lays that out in a staging folder, ``mutation/`` (ignored by git), and runs mutmut
there::

    mutation/pyproject.toml    [tool.mutmut] with the core files under servo_cosim/
    mutation/servo_cosim/      a copy of the package's files (taken again at every run)
    mutation/tests/            a copy of tests/
    mutation/mutants/          mutmut's mutated copy and its results

A mutant is then named after its module, e.g. ``servo_cosim.plant.integrator.x_f__mutmut_3``
(``cd mutation && mutmut show NAME`` shows its diff).

Some mutants cannot change any result (they are equivalent to the original). They are
listed in EQUIVALENT below, each with its reason and the mutated line, and left out of
the score; an entry whose mutated line no longer matches is reported as stale and
counted as an ordinary mutant. The score of a file is
``killed / (mutants - equivalent)``, a timeout counting as killed.

``--report-only`` prints the results kept in ``mutation/mutants/`` again without running.
Each run tests every mutant of the files named (mutmut re-runs the mutants it is asked for
by name). The script lowers its own priority (nice 10). Exit status 1 when a file scores
below ``--fail-under``.
"""
import argparse
import filecmp
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = "servo_cosim"
STAGE = ROOT / "mutation"
MUTANTS = STAGE / "mutants"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())

#: The core files, as paths in the repository (the one list: [tool.mutmut] only_mutate).
CORE_FILES = tuple(PYPROJECT["tool"]["mutmut"]["only_mutate"])

#: Mutants that cannot change a result: name -> (mutated line as mutmut shows it, reason).
#: "round-off only" marks those that can change the last bits of a float and nothing more.
EQUIVALENT = {
    # plant/friction.py
    "servo_cosim.plant.friction.x_stribeck_level_and_slope_on_side__mutmut_1": (
        "if side >= 0:",
        "side is +1 or -1 (the sliding direction), never 0: the static law slides only with a direction"),
    "servo_cosim.plant.friction.x_stribeck_level_and_slope_on_side__mutmut_29": (
        "return fc + e, (slope if v >= 0.0 else -slope)",
        "v = 0 returned earlier (x == 0), so v >= 0 and v > 0 pick the same branch"),
    "servo_cosim.plant.friction.x_breakaway_holds__mutmut_5": (
        "return abs(tau_app) <= (p.Fs_pos if tau_app > 0.0 else p.Fs_neg)",
        "at tau_app = 0 both sides hold (0 <= Fs_pos and 0 <= Fs_neg, both > 0 by validation)"),
    "servo_cosim.plant.friction.x_ts_memberships__mutmut_4": (
        "if v < velocities[0]:",
        "at v = v_1 the interpolation branch gives w = 0, i.e. mu_1 = 1 and mu_2 = 0: the same list"),
    "servo_cosim.plant.friction.x_ts_memberships__mutmut_18": (
        "while v > velocities[i]:",
        "at a rule velocity v = v_i it stops one interval lower with w = 1 exactly: the same memberships"),
    "servo_cosim.plant.friction.x_gms_element_rates__mutmut_24": (
        "rates, d_dv, d_dF = [1.0] * n, [0.0] * n, [0.0] * n",
        "the loop that follows sets every rates[i]: the initial value is never read"),
    "servo_cosim.plant.friction.x_gms_element_rates__mutmut_26": (
        "rates, d_dv, d_dF = [0.0] * n, [1.0] * n, [0.0] * n",
        "the loop that follows sets every d_dv[i] (both modes): the initial value is never read"),
    "servo_cosim.plant.friction.x_gms_slip_margin__mutmut_14": (
        "sgn = 1.0 if v >= 0.0 else -1.0",
        "v = 0 returned earlier, so v >= 0 and v > 0 pick the same branch"),
    # plant/integrator.py
    "servo_cosim.plant.integrator.x_next_step_factor__mutmut_9": (
        "if fac >= FAC_MAX:",
        "at fac == FAC_MAX the clamp sets fac = FAC_MAX: no change"),
    "servo_cosim.plant.integrator.x_next_step_factor__mutmut_11": (
        "elif fac <= FAC_MIN:",
        "at fac == FAC_MIN the clamp sets fac = FAC_MIN: no change"),
    "servo_cosim.plant.integrator.x_next_step_factor__mutmut_14": (
        "if rejected_before and fac >= 1.0:",
        "at fac == 1.0 the cap sets fac = 1.0: no change"),
    "servo_cosim.plant.integrator.x_shrink_factor__mutmut_8": (
        "return fac if fac >= FAC_MIN else FAC_MIN",
        "at fac == FAC_MIN both branches return FAC_MIN"),
    "servo_cosim.plant.integrator.x__arrow_ros4__mutmut_141": (
        "q + hs * (v + p1 * u1v + p2 * u2v - p3 * u3v + p4 * u4v),",
        "round-off only: P_3 is 0 by the order conditions and -2.8e-17 as a float, so the term moves the q "
        "increment by 6e-17 |hs u3v|, below the rounding of the other terms of the same sum"),
    "servo_cosim.plant.integrator.x__hybrid_advance__mutmut_8": (
        "rejected = None",
        "`rejected` is read only as a truth value (next_step_factor's `rejected_before and ...`): None and "
        "False are both false"),
    "servo_cosim.plant.integrator.x__hybrid_advance__mutmut_94": (
        "h_sub = min(hs * shrink_factor(err if (math.isfinite(err)) or True else 1e10), H_MAX)",
        "shrink_factor(inf) = 0.9 inf^-0.25 = 0 and shrink_factor(nan) (nan > FAC_MIN is false) both return "
        "FAC_MIN, as shrink_factor(1e10) does (0.9 1e10^-0.25 = 0.003 < FAC_MIN)"),
    "servo_cosim.plant.integrator.x__hybrid_advance__mutmut_96": (
        "h_sub = min(hs * shrink_factor(err if math.isfinite(err) else 10000000001.0), H_MAX)",
        "shrink_factor is FAC_MIN for every error beyond (0.9 / FAC_MIN)^4 = 410: 1e10 and 1e10 + 1 alike"),
    "servo_cosim.plant.integrator.x__hybrid_advance__mutmut_179": (
        "rejected = None",
        "`rejected` is read only as a truth value (next_step_factor's `rejected_before and ...`): None and "
        "False are both false"),
    "servo_cosim.plant.integrator.x_bristle_advance__mutmut_25": (
        "rejected = None",
        "`rejected` is read only as a truth value (next_step_factor's `rejected_before and ...`): None and "
        "False are both false"),
    "servo_cosim.plant.integrator.x_bristle_advance__mutmut_218": (
        "if not err < 1e+300:",
        "1e+300 is the literal 1e300 written another way: the same float"),
    "servo_cosim.plant.integrator.x_bristle_advance__mutmut_223": (
        "theta = 2.0",
        "theta is only compared with KINK_AIM_LIMIT (0.98) after min() with crossing estimates, which are in "
        "(0, 1) (a sign change of v - vk): without a crossing 1.0 and 2.0 both skip the retake, with one the "
        "min is the estimate either way"),
    "servo_cosim.plant.integrator.x_bristle_advance__mutmut_266": (
        "q += hs * (v + p1 * u1v + p2 * u2v - p3 * u3v + p4 * u4v)",
        "round-off only: P_3 is 0 by the order conditions and -2.8e-17 as a float, so the term moves the q "
        "increment by 6e-17 |hs u3v|, below the rounding of the other terms of the same sum"),
    "servo_cosim.plant.integrator.x_static_advance__mutmut_14": (
        "stuck, v = True, 1.0",
        "this branch runs only when `holds`, so the `if stuck: if holds:` right after returns at once with "
        "v = 0.0: the value assigned to v is never read"),
    "servo_cosim.plant.integrator.x_static_advance__mutmut_20": (
        "stuck, v = True, 0.0",
        "after break-away the local `stuck` is never read again (the returns give True or False literally)"),
    "servo_cosim.plant.integrator.x_static_advance__mutmut_26": (
        "direction = 1 if tau_app >= 0.0 else -1  # break away toward the applied torque",
        "the break-away branch runs only when the torque does not hold, and tau_app = 0 always holds "
        "(|0| <= Fs_pos, Fs_pos >= Fc_pos >= 0 by validation): the two conditions differ only there"),
    "servo_cosim.plant.integrator.x_static_advance__mutmut_34": (
        "tolerances = scaled_tolerances(p)[:3] + (2.0,)  # no internal state",
        "the fourth tolerance is that of the internal states x_i, and the static law has none (m = 0): "
        "_hybrid_advance never reads it"),
    "servo_cosim.plant.integrator.x_static_advance__mutmut_39": (
        "while h + covered > 0.0:",
        "the loop leaves by `break` after a segment without an event; the only extra passes are with "
        "h - covered <= 0, where _hybrid_advance returns its inputs unchanged with no event, so the same "
        "break follows with nothing changed"),
    "servo_cosim.plant.integrator.x_static_advance__mutmut_40": (
        "while h - covered >= 0.0:",
        "the extra pass at h - covered == 0 calls _hybrid_advance with nothing to cover, which returns its "
        "inputs unchanged with no event: the break follows with nothing changed"),
    "servo_cosim.plant.integrator.x_static_advance__mutmut_96": (
        "n_events = 1",
        "a held torque reverses the static joint at most once per step: after a reversal v has the sign of "
        "the torque, which exceeds that side's break-away level Fs >= g(v), so s v' > 0 near v = 0 and v "
        "never returns to 0; n_events is 0 or 1 under the original and the mutant alike"),
    "servo_cosim.plant.integrator.x_gms_advance__mutmut_14": (
        "while h + covered > 0.0:",
        "the loop leaves by `break` after a segment without an event; the only extra passes are with "
        "h - covered <= 0, where _hybrid_advance returns its inputs unchanged with no event (forces and modes "
        "stay as they are), so the same break follows with nothing changed"),
    "servo_cosim.plant.integrator.x_gms_advance__mutmut_15": (
        "while h - covered >= 0.0:",
        "the extra pass at h - covered == 0 calls _hybrid_advance with nothing to cover, which returns its "
        "inputs unchanged with no event: the break follows with nothing changed"),
    "servo_cosim.plant.integrator.x_static_advance__mutmut_81": (
        "covered = dt",
        "covered is 0 before the first segment, so `covered = dt` and `covered += dt` differ only from the "
        "third segment on, and a step has at most two: a held torque reverses the static joint at most once "
        "(see x_static_advance__mutmut_96) and a stick event returns; after the last segment covered is not read"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_6": (
        "square = None",
        "round-off only: with `square` false every stage forms x = (|v| / vs)^delta as (a * inv_vs) ** delta, "
        "which for delta = 2 differs from a * a * inv_vs2 by an ulp or two (4e-16 relative); other exponents "
        "take that form anyway"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_44": (
        "elif a <= v_cut:",
        "round-off only: at |v| = v_cut exactly the Stribeck term is below half an ulp of Fc (stribeck_cut), "
        "so g = Fc + e = Fc and the rate s0 |v| / g differs from |v| (s0 / Fc) in the last bits only"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_46": (
        "x = a * a * inv_vs2 if (square) and False else (a * inv_vs) ** delta",
        "round-off only: for delta = 2 the state's x is (a * inv_vs) ** 2.0 instead of a * a * inv_vs2, "
        "4e-16 relative at most; other exponents take that form anyway"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_95": (
        "az = z if z > 0.0 else -z",
        "differs only at z = 0, where az is -0.0 instead of 0.0: az is only compared (`az > a`) and added to "
        "atol_z, where both zeros give the same result"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_109": (
        "rejected = None",
        "`rejected` is read only as a truth value (`if rejected and fac > 1.0`): None and False are both false"),
    "servo_cosim.plant.integrator.x_stribeck_cut__mutmut_7": (
        "for _ in range(31):",
        "the iteration contracts by about 1/x < 1/10 per round from x = 1 and reaches its fixed point, to the "
        "bit, well within 30 rounds (checked for Fs - Fc from 1e-12 to 1e4 times Fc and exponents 0.1..10): "
        "a 31st round returns the same float"),
    "servo_cosim.plant.integrator.x_stribeck_cut__mutmut_22": (
        "x = math.log(dfs / fc) + 56.0 * math.log(2.0) + math.log(max(2.0, delta * x))",
        "round-off only: identical while delta x >= 2 (every exponent >= 0.2 when Fs - Fc >= 1e-12 Fc); "
        "otherwise max(2, delta x) > max(1, delta x) moves the cut outward, never inward, and between the two "
        "cuts the Stribeck terms are below 2^-56 Fc, so the kernel only forms the same rate with a division "
        "instead of a product"),
    "servo_cosim.plant.integrator.x_stribeck_cut__mutmut_32": (
        "return vs * x ** (1.0 / delta) * (1.0 - 1e-9)",
        "round-off only: the cut moves inward by 2e-9 of itself, i.e. x by about 1e-7, well inside the margin of "
        "1 in x added for rounding, so beyond either cut the Stribeck terms are below 2^-56 Fc; between the two the "
        "kernel forms the same rate with a division or a product"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_158": (
        "if v2 > 0.0:",
        "differs only at a stage velocity of exactly 0 (either sign), where both branches give the stage's "
        "z rate as 0 plus 0 times finite factors: a zero either way, and zeros of either sign compare and "
        "add alike"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_160": (
        "if v2 <= v_cut:",
        "round-off only: at a stage speed of exactly v_cut the Stribeck term is below half an ulp of Fc "
        "(stribeck_cut), so Fc + (Fs - Fc) exp(-x) = Fc and s0 v / Fc differs from (s0 / Fc) v in the last "
        "bits only"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_170": (
        "zd2 = v2 - s0 * v2 / (fc_p + dfs_p * exp(-(v2 * v2 * inv_vs2 if (square) and False else (v2 * inv_vs) ** delta))) * z2",
        "round-off only: for delta = 2 the stage forms x as (|v| inv_vs) ** 2.0 instead of v * v * inv_vs2, "
        "4e-16 relative at most; other exponents take that form anyway"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_180": (
        "elif v2 >= -v_cut:",
        "round-off only: at a stage speed of exactly v_cut the Stribeck term is below half an ulp of Fc "
        "(stribeck_cut), so Fc + (Fs - Fc) exp(-x) = Fc and s0 v / Fc differs from (s0 / Fc) v in the last "
        "bits only"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_191": (
        "zd2 = v2 + s0 * v2 / (fc_n + dfs_n * exp(-(v2 * v2 * inv_vs2 if (square) and False else (-v2 * inv_vs) ** delta))) * z2",
        "round-off only: for delta = 2 the stage forms x as (|v| inv_vs) ** 2.0 instead of v * v * inv_vs2, "
        "4e-16 relative at most; other exponents take that form anyway"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_234": (
        "if v3 > 0.0:",
        "differs only at a stage velocity of exactly 0 (either sign), where both branches give the stage's "
        "z rate as 0 plus 0 times finite factors: a zero either way, and zeros of either sign compare and "
        "add alike"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_236": (
        "if v3 <= v_cut:",
        "round-off only: at a stage speed of exactly v_cut the Stribeck term is below half an ulp of Fc "
        "(stribeck_cut), so Fc + (Fs - Fc) exp(-x) = Fc and s0 v / Fc differs from (s0 / Fc) v in the last "
        "bits only"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_246": (
        "zd3 = v3 - s0 * v3 / (fc_p + dfs_p * exp(-(v3 * v3 * inv_vs2 if (square) and False else (v3 * inv_vs) ** delta))) * z3",
        "round-off only: for delta = 2 the stage forms x as (|v| inv_vs) ** 2.0 instead of v * v * inv_vs2, "
        "4e-16 relative at most; other exponents take that form anyway"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_256": (
        "elif v3 >= -v_cut:",
        "round-off only: at a stage speed of exactly v_cut the Stribeck term is below half an ulp of Fc "
        "(stribeck_cut), so Fc + (Fs - Fc) exp(-x) = Fc and s0 v / Fc differs from (s0 / Fc) v in the last "
        "bits only"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_267": (
        "zd3 = v3 + s0 * v3 / (fc_n + dfs_n * exp(-(v3 * v3 * inv_vs2 if (square) and False else (-v3 * inv_vs) ** delta))) * z3",
        "round-off only: for delta = 2 the stage forms x as (|v| inv_vs) ** 2.0 instead of v * v * inv_vs2, "
        "4e-16 relative at most; other exponents take that form anyway"),
    "servo_cosim.plant.integrator.x_stribeck_cut__mutmut_5": (
        "x = 2.0",
        "the iteration reaches the same fixed point, to the bit, from x = 2 as from x = 1 within its 30 rounds "
        "(checked for Fs - Fc from 1e-12 to 1e4 times Fc and exponents 0.1..10)"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_358": (
        "if err <= 0.0:",
        "differs only at err = 0, where err becomes -0.0 instead of 0.0: it is then only compared (`a > err`, "
        "`err <= err_floor`), where both zeros give the same result"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_365": (
        "a = vn if vn > 0.0 else -vn",
        "differs only at vn = 0, where |vn| is taken as -0.0 instead of 0.0: it is only compared with |v| "
        "(`av > a`), where both zeros give the same result"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_379": (
        "a = (b if b > 0.0 else -b) / (atol_v + rtol * (av if av > a else a))",
        "differs only at b = 0, where |b| is taken as -0.0 instead of 0.0: the quotient is a zero either way "
        "and is only compared with err (`a > err`), where both zeros give the same result"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_386": (
        "a = (b if b >= 0.0 else -b) / (atol_v + rtol * (av if av >= a else a))",
        "at equality both branches pick the same value: the max of two floats either way"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_387": (
        "if a >= err:",
        "at a == err the assignment err = a changes nothing"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_392": (
        "a = zn if zn > 0.0 else -zn",
        "differs only at zn = 0, where |zn| is taken as -0.0 instead of 0.0: it is only compared with |z| "
        "(`az > a`), where both zeros give the same result"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_406": (
        "a = (b if b > 0.0 else -b) / (atol_z + rtol * (az if az > a else a))",
        "differs only at b = 0, where |b| is taken as -0.0 instead of 0.0: the quotient is a zero either way "
        "and is only compared with err (`a > err`), where both zeros give the same result"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_413": (
        "a = (b if b >= 0.0 else -b) / (atol_z + rtol * (az if az >= a else a))",
        "at equality both branches pick the same value: the max of two floats either way"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_414": (
        "if a >= err:",
        "at a == err the assignment err = a changes nothing"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_431": (
        "if h_sub <= KINK_MIN_STEP:",
        "at h_sub == KINK_MIN_STEP the branch sets h_sub = KINK_MIN_STEP: no change"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_440": (
        "if not err < 1e+300:  # NaN or inf: shrinking the step would loop for ever",
        "1e+300 is the literal 1e300 written another way: the same float"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_483": (
        "if fac >= fac_max:",
        "at fac == fac_max the clamp sets fac = fac_max: no change (and the clamp is unreachable, see _484)"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_484": (
        "fac = None",
        "unreachable: here err is in (ERR_FLOOR, 1] (an accepted error above the floor) and err_memory in "
        "[ERR_FLOOR^0.1, 1] (the memory of an earlier accepted error, or 1), so fac = 0.9 err^-0.175 "
        "err_memory lies in [0.36, 4.52), inside [FAC_MIN, FAC_MAX]: the clamp never runs"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_485": (
        "elif fac <= fac_min:",
        "at fac == fac_min the clamp sets fac = fac_min: no change (and the clamp is unreachable, see _484)"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_486": (
        "fac = None",
        "unreachable: here err is in (ERR_FLOOR, 1] (an accepted error above the floor) and err_memory in "
        "[ERR_FLOOR^0.1, 1] (the memory of an earlier accepted error, or 1), so fac = 0.9 err^-0.175 "
        "err_memory lies in [0.36, 4.52), inside [FAC_MIN, FAC_MAX]: the clamp never runs"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_488": (
        "if rejected and fac >= 1.0:",
        "at fac == 1.0 the cap sets fac = 1.0: no change"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_499": (
        "if hs < h_sub and left <= 0.0 and h_sub >= hn:",
        "at h_sub == hn the branch sets hn = h_sub: no change"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_501": (
        "if h_resume >= hn:",
        "at h_resume == hn the branch sets hn = h_resume: no change"),
    "servo_cosim.plant.integrator.x_lugre_advance__mutmut_508": (
        "h_sub = hn if hn <= H_MAX else H_MAX",
        "at hn == H_MAX both branches give H_MAX"),
    # controller/laws.py
    "servo_cosim.controller.laws.x_ramp_weight__mutmut_3": (
        "if -1e-3 <= x < 1e-3:",
        "round-off only: at x = -1e-3 exactly the series and the expm1 formula agree to 1e-13, so the "
        "switch point may go to either side"),
    "servo_cosim.controller.laws.x_ramp_weight__mutmut_4": (
        "if -1e-3 < x <= 1e-3:",
        "round-off only: at x = 1e-3 exactly the series and the expm1 formula agree to 1e-13"),
    # controller/stability.py
    "servo_cosim.controller.stability.x_cubic_roots__mutmut_3": (
        "bound = 2.0 + max(abs(a2), abs(a1), abs(a0))",
        "round-off only: any bracket wider than the Cauchy bound 1 + max |a_i| holds every real root; "
        "bisection then ends on the same root, up to the last bits that polishing settles"),
    "servo_cosim.controller.stability.x_cubic_roots__mutmut_16": (
        "for _ in range(2001):",
        "round-off only: the bisection ends at its break (adjacent floats) within log2(bound) + 1076 halvings, "
        "under 2000 unless a coefficient exceeds 2^924 (1.4e278); there one more halving moves a bracket narrower "
        "than 2^-975, and Newton polishing settles the root"),
    "servo_cosim.controller.stability.x_cubic_roots__mutmut_68": (
        "big = -0.5 * (b1 + (disc if b1 > 0 else -disc))",
        "round-off only: differs only at b1 = 0, where either sign starts the pair +-sqrt(-b0) from the "
        "complex conjugates of the same two points; polishing keeps conjugate symmetry, so the same roots come "
        "out up to the last bits (a complex pair then possibly in the other order)"),
    "servo_cosim.controller.stability.x_cubic_roots__mutmut_82": (
        "roots = [complex(real_root, )]",
        "complex(x) is complex(x, 0.0): the same number"),
    # controller/trajectory.py
    "servo_cosim.controller.trajectory.x_triangle_wave__mutmut_5": (
        "if phase <= 0.25:",
        "at phase = 0.25 both branches give the peak exactly: 4 A 0.25 = A (2 - 4 0.25) = A"),
    "servo_cosim.controller.trajectory.x_triangle_wave__mutmut_10": (
        "if phase <= 0.75:",
        "at phase = 0.75 both branches give -A exactly: A (2 - 4 0.75) = A (4 0.75 - 4) = -A"),
    "servo_cosim.controller.trajectory.xǁReferenceTrajectoryǁ__init____mutmut_11": (
        "self._configured = None",
        "_configured is read only as `not self._configured`: None and False are both false"),
    "servo_cosim.controller.trajectory.xǁReferenceTrajectoryǁevaluate__mutmut_37": (
        "if k >= self._n_segments:",
        "at k == n_segments the branch sets k = n_segments: no change"),
    "servo_cosim.controller.trajectory.xǁTrajectoryParametersǁvalidate__mutmut_70": (
        "allowed = None if (isinstance(value, list)) and False else range_problem(f, value)",
        "range_problem is None for a field without min and max, and the one list field (segment_velocity) "
        "declares no range"),
}

KILLED = {"killed", "timeout", "caught by type check", "segfault"}


def status_of(exit_code):
    from mutmut.stats import status_by_exit_code
    return status_by_exit_code[exit_code]


def module_of(path):
    """The module of core file ``path`` (in the repository) as the tests import it."""
    return f"{PACKAGE}.{path[:-3].replace('/', '.')}"


def package_entries():
    """The repository's files that make up the package: the root's modules and the
    top-level folder of each subpackage ([tool.setuptools] packages), data files included."""
    subpackages = PYPROJECT["tool"]["setuptools"]["packages"]
    folders = sorted({name.split(".")[1] for name in subpackages if "." in name})
    return sorted(ROOT.glob("*.py")) + [ROOT / folder for folder in folders]


def toml_table(name, table):
    """TOML text of a table of strings, numbers, booleans and lists of them, which JSON
    writes as TOML does."""
    return f"[{name}]\n" + "".join(f"{key} = {json.dumps(value)}\n" for key, value in table.items())


def staged_mutmut_config():
    """[tool.mutmut] of the staging folder: the repository's, with paths under servo_cosim/."""
    config = dict(PYPROJECT["tool"]["mutmut"])
    # the whole package, so that every import of servo_cosim finds mutmut's copy first
    config["source_paths"] = [f"{PACKAGE}/"]
    config["only_mutate"] = [f"{PACKAGE}/{path}" for path in CORE_FILES]
    # git would answer for the repository, not for the staging folder: mutmut hashes files instead
    config["use_git_change_detection"] = False
    return config


def stage():
    """Lay out the staging folder afresh from the repository (see the module docstring).

    The copies keep the files' modification times: mutmut makes a core file's mutants
    again only when the file is newer than them.
    """
    ignored = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in (PACKAGE, "tests"):
        shutil.rmtree(STAGE / name, ignore_errors=True)
    (STAGE / PACKAGE).mkdir(parents=True)
    for entry in package_entries():
        if entry.is_dir():
            shutil.copytree(entry, STAGE / PACKAGE / entry.name, ignore=ignored)
        else:
            shutil.copy2(entry, STAGE / PACKAGE / entry.name)
    shutil.copytree(ROOT / "tests", STAGE / "tests", ignore=ignored)
    (STAGE / "pyproject.toml").write_text(
        "# Written by benchmarks/mutation.py from the repository's pyproject.toml: edit that one.\n"
        + toml_table("tool.mutmut", staged_mutmut_config()) + "\n"
        + toml_table("tool.pytest.ini_options", PYPROJECT["tool"]["pytest"]["ini_options"]))
    forget_stale_copies()


def forget_stale_copies():
    """Delete mutmut's copies of the package's files that differ from the staged ones.

    mutmut copies a file it does not mutate (plant/parameters.py, say) into mutants/ only
    when the copy is missing, so after a change the tests would run the old code: the stale
    copy goes, and mutmut copies the file again. Core files it handles itself (by
    modification time).
    """
    core = {pathlib.Path(path) for path in CORE_FILES}
    for staged in sorted((STAGE / PACKAGE).rglob("*")):
        relative = staged.relative_to(STAGE / PACKAGE)
        copy = MUTANTS / PACKAGE / relative
        if relative in core or not (staged.is_file() and copy.is_file()):
            continue
        if not filecmp.cmp(staged, copy, shallow=False):
            copy.unlink()


def mutated_line(name):
    """The added line(s) of mutant ``name``'s diff, stripped, joined by ' | '."""
    out = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=STAGE,
                         capture_output=True, text=True).stdout
    added = [line[1:].strip() for line in out.splitlines() if line.startswith("+") and not line.startswith("+++")]
    return " | ".join(added)


def stored_results(path):
    """mutmut's exit code of each mutant of core file ``path``: {mutant name: code}."""
    meta = MUTANTS / PACKAGE / (path + ".meta")
    if not meta.is_file():
        raise SystemExit(f"no mutation results for {path} in {meta.parent.relative_to(ROOT)}/: "
                         f"run python benchmarks/mutation.py {path} first")
    return json.loads(meta.read_text())["exit_code_by_key"]


def run_file(path, max_children):
    module = module_of(path)
    command = [sys.executable, "-m", "mutmut", "run", f"{module}.*"]
    if max_children:
        command[4:4] = ["--max-children", str(max_children)]
    start = time.monotonic()
    log = MUTANTS / f"{module}.log"
    log.parent.mkdir(exist_ok=True)
    with open(log, "w") as out:
        code = subprocess.run(command, cwd=STAGE, stdout=out, stderr=subprocess.STDOUT).returncode
    seconds = time.monotonic() - start
    if code != 0:
        raise SystemExit(f"mutmut failed on {path} (exit status {code}); its output is in {log}")
    return stored_results(path), seconds


def misnamed_equivalents():
    """EQUIVALENT's names whose module is not that of a core file (a mutant's name begins
    with its module, servo_cosim.plant.friction, ...): such an entry would never match."""
    modules = {module_of(path) for path in CORE_FILES}
    return sorted(name for name in EQUIVALENT if name.rsplit(".", 1)[0] not in modules)


def report(path, exit_codes, seconds):
    statuses = {name: status_of(code) for name, code in exit_codes.items()}
    equivalent, stale = {}, []
    for name, (line, reason) in EQUIVALENT.items():
        if name not in statuses:
            continue
        if mutated_line(name) == line:
            equivalent[name] = reason
        else:
            stale.append(name)
    counted = {name: s for name, s in statuses.items() if name not in equivalent}
    killed = sum(1 for s in counted.values() if s in KILLED)
    survivors = sorted((name for name, s in counted.items() if s not in KILLED),
                       key=lambda n: (n.rsplit("_", 1)[0], int(n.rsplit("_", 1)[1])))
    score = 100.0 * killed / len(counted) if counted else 100.0
    print(f"{path}: {score:.1f} % ({killed} killed of {len(counted)}; {len(statuses)} mutants, "
          f"{len(equivalent)} equivalent left out) in {seconds:.0f} s")
    for name in survivors:
        print(f"    {statuses[name]:>11}: {name}: {mutated_line(name)}")
    for name in stale:
        print(f"    stale EQUIVALENT entry (mutated line changed, counted above): {name}")
    return score, equivalent


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="*", default=list(CORE_FILES), help="core files (default: all)")
    parser.add_argument("--max-children", type=int, default=2, help="mutants run in parallel (default 2)")
    parser.add_argument("--fail-under", type=float, default=None, metavar="PERCENT",
                        help="exit with status 1 when a file scores below PERCENT")
    parser.add_argument("--report-only", action="store_true",
                        help="report the results kept in mutation/mutants/ without running mutmut")
    parser.add_argument("--list-equivalent", action="store_true", help="print the equivalent mutants with reasons")
    args = parser.parse_args(argv)
    unknown = [f for f in args.files if f not in CORE_FILES]
    if unknown:
        parser.error(f"not a core file: {', '.join(unknown)}; choose from {', '.join(CORE_FILES)}")
    try:
        import mutmut  # noqa: F401
    except ImportError:
        parser.error('mutmut is not installed: pip install -e ".[mutation]"')
    misnamed = misnamed_equivalents()
    if misnamed:
        raise SystemExit(f"EQUIVALENT names mutants of no core file: {', '.join(misnamed)}; a mutant's name "
                         f"begins with its module as the tests import it, e.g. {module_of(CORE_FILES[0])}.")
    os.nice(10)
    if not args.report_only:
        stage()
    scores, equivalents = {}, {}
    for path in args.files:
        if args.report_only:
            exit_codes, seconds = stored_results(path), 0.0
        else:
            exit_codes, seconds = run_file(path, args.max_children)
        scores[path], equivalent = report(path, exit_codes, seconds)
        equivalents.update(equivalent)
    print()
    print(f"{'file':<26} {'score':>7}")
    for path, score in scores.items():
        print(f"{path:<26} {score:6.1f} %")
    out = ROOT / "benchmarks" / "results" / "mutation.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"scores_percent": scores, "equivalent": sorted(equivalents),
                               "load_average": os.getloadavg()}, indent=1))
    if args.list_equivalent:
        print()
        for name, reason in sorted(equivalents.items()):
            print(f"{name}: {EQUIVALENT[name][0]}\n    {reason}")
    if args.fail_under is not None and any(s < args.fail_under for s in scores.values()):
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
