"""Local stability of the default gain schedule (docs/method.md#stability), with numpy."""
import numpy as np
import pytest
from scipy.linalg import expm

from servo_cosim.controller import ControllerParameters, error_dynamics_matrix, error_poles, schedule_report

P = ControllerParameters()
N = P.n_rules
VEL = np.array(P.rule_velocity[:N])
ALPHA = np.array(P.rule_alpha[:N])
GAIN = np.array(P.rule_gain[:N])


def A(alpha, L, p=P):
    return np.array([[alpha, -p.lambda_ * L, -L], [0.0, 0.0, 1.0],
                     [p.sigma0 / p.J, -p.K * p.lambda_ / p.J, -p.K / p.J]])


def velocity_grid(points_per_interval=2000):
    return np.unique(np.concatenate([np.linspace(VEL[i], VEL[i + 1], points_per_interval) for i in range(N - 1)]))


def damping_and_rate(matrix):
    ev = np.linalg.eigvals(matrix)
    return np.min(-ev.real / np.abs(ev)), np.min(-ev.real)


def test_matrix_is_the_method_md_matrix():
    assert np.array_equal(np.array(error_dynamics_matrix(-3.0, 0.01, P.J, P.K, P.lambda_, P.sigma0)), A(-3.0, 0.01))


def test_default_schedule_is_stable_and_damped_on_every_rule():
    for alpha, L in zip(ALPHA, GAIN):
        damping, rate = damping_and_rate(A(alpha, L))
        assert rate > 18.0
        assert damping > 0.6


def test_default_schedule_is_stable_and_damped_between_rules():
    # Frozen-velocity error matrix A(alpha(v), L(v)) on a fine velocity grid.
    worst_damping, slowest_rate = np.inf, np.inf
    for v in velocity_grid():
        damping, rate = damping_and_rate(A(np.interp(v, VEL, ALPHA), np.interp(v, VEL, GAIN)))
        worst_damping, slowest_rate = min(worst_damping, damping), min(slowest_rate, rate)
    assert slowest_rate == pytest.approx(18.77, abs=0.01)  # at v = 0
    assert 0.6 < worst_damping < 0.63
    report = schedule_report(P, points_per_interval=2000)
    assert report["stable"]
    assert report["min_damping"] == pytest.approx(worst_damping, abs=1e-6)
    assert report["slowest_rate"] == pytest.approx(slowest_rate, abs=1e-6)


def test_paper_eq12_pairings_are_stable_too():
    # A(alpha_i, L(v)) and A(alpha_{i+1}, L(v)): stable for any L >= 0 (Routh), less damped.
    for i in range(N - 1):
        for v in np.linspace(VEL[i], VEL[i + 1], 300):
            L = np.interp(v, VEL, GAIN)
            for alpha in (ALPHA[i], ALPHA[i + 1]):
                assert np.max(np.linalg.eigvals(A(alpha, L)).real) < 0.0
    assert schedule_report(P, points_per_interval=300, paper_eq12=True)["stable"]


def test_method_md_design_numbers_at_alpha_zero():
    for L, slowest, damping in ((0.001, 9.29, 0.883), (0.003, 18.77, 0.649)):
        d, rate = damping_and_rate(A(0.0, L))
        assert rate == pytest.approx(slowest, abs=0.01)
        assert d == pytest.approx(damping, abs=0.001)
    ev = np.linalg.eigvals(A(0.0, 0.1))
    pair = ev[np.abs(ev.imag) > 1.0]
    assert pair.real == pytest.approx([-38.0, -38.0], abs=1.0)
    assert np.abs(pair.imag) == pytest.approx([312.0, 312.0], abs=2.0)
    assert np.min(-ev.real / np.abs(ev)) == pytest.approx(0.12, abs=0.005)
    # L = 0 leaves the alpha = 0 rule marginal: a pole at s = 0.
    assert np.max(np.linalg.eigvals(A(0.0, 0.0)).real) == pytest.approx(0.0, abs=1e-9)


def test_paper_gain_column_in_paper_sign_destabilizes_the_zero_velocity_rule():
    # The paper writes "- l r" in the observer, i.e. L = -l; its l = 0.01 at v = 0.
    assert np.max(np.linalg.eigvals(A(0.0, -0.01)).real) > 0.0


def test_pure_python_poles_match_numpy():
    rng = np.random.default_rng(7)
    # (Multiple roots, e.g. (s + 50)^2 at L = 0, are ill-conditioned for any method: left out.)
    cases = [(0.0, 1e-5), (0.0, 0.003), (-24.5, 0.003), (-13066.7, 1.0), (-65333.3, 1e-5), (-80.0, 1e-5)]
    cases += [(-10 ** rng.uniform(-3, 5), 10 ** rng.uniform(-6, 1)) for _ in range(300)]
    for alpha, L in cases:
        ours = np.array(error_poles(alpha, L, P.J, P.K, P.lambda_, P.sigma0))
        ref = np.linalg.eigvals(A(alpha, L))
        for s in ref:  # match each numpy eigenvalue to the nearest of ours
            assert np.min(np.abs(ours - s)) <= 1e-6 * max(1.0, abs(s))


def sampled_loop_matrix(alpha, L, h, p=P):
    """Sampled closed loop at frozen velocity: TS plant under zero-order hold, mode-3 controller.

    State [z, q, v, z_hat]; regulation to q_r = 0 (e = -q).
    """
    Ac = np.array([[alpha, 0.0, 1.0], [0.0, 0.0, 1.0], [-p.sigma0 / p.J, 0.0, -p.d0 / p.J]])
    B = np.array([0.0, 0.0, 1.0 / p.J])
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3] = Ac * h, B * h
    E = expm(M)
    Phi, Gamma = E[:3, :3], E[:3, 3]
    phi = np.expm1(alpha * h) / alpha if alpha != 0.0 else h
    u = np.array([0.0, -L * p.lambda_, 1.0 - L, 0.0])  # v + L r with r = -v - lambda q
    torque = np.array([0.0, -p.K * p.lambda_, -p.K + p.d0, p.sigma0])
    D = np.zeros((4, 4))
    D[:3, :3] = Phi
    D[:3, :] += np.outer(Gamma, torque)
    D[3, :] = phi * u
    D[3, 3] += np.exp(alpha * h)
    return D


def test_sampled_loop_is_stable_at_1_kHz():
    for v in velocity_grid(150):
        alpha, L = np.interp(v, VEL, ALPHA), np.interp(v, VEL, GAIN)
        moduli = np.abs(np.linalg.eigvals(sampled_loop_matrix(alpha, L, 1e-3)))
        if alpha == 0.0:
            # z - q is invariant at alpha = 0 (eigenvalue 1): not an error mode.
            moduli = np.delete(moduli, np.argmin(np.abs(moduli - 1.0)))
        assert np.max(moduli) < 1.0


def test_sampled_loop_at_2_ms_loses_the_presliding_mode():
    # Documented limit: sqrt(sigma0/J) h near 2 destabilizes the hold-lagged compensation.
    moduli = np.abs(np.linalg.eigvals(sampled_loop_matrix(0.0, 0.003, 2e-3)))
    assert np.max(moduli) > 1.2


@pytest.mark.parametrize("paper_eq12", [False, True])
def test_schedule_report_of_mode_2_has_the_marginal_pole_at_rest(paper_eq12):
    """Mode 2 (L = 0): the rule at v = 0 (alpha = 0) keeps a pole at s = 0, nothing else is slow.

    With L = 0 the error matrix is block triangular: the pole alpha and the PD poles,
    the roots of s^2 + (K/J) s + K lambda/J (a double pole at -50/s here).
    """
    report = schedule_report(P, points_per_interval=40, mode=2, paper_eq12=paper_eq12)
    assert schedule_report(ControllerParameters(mode=2), 40, paper_eq12=paper_eq12) == report  # the mode field
    assert not report["stable"]
    assert report["slowest_rate"] == pytest.approx(0.0, abs=1e-9)
    # blended: at v = 0 only; eq. 12 pairs alpha = 0 with the whole interval below it
    first = 0.0 if not paper_eq12 else P.rule_velocity[2]
    assert report["v_slowest"] == first and report["v_min_damping"] == first
    assert report["min_damping"] == pytest.approx(0.0, abs=1e-9)
    pd_rate = np.min(np.roots([1.0, P.K / P.J, P.K * P.lambda_ / P.J]).real * -1)
    assert pd_rate == pytest.approx(50.0, rel=1e-6, abs=0)
    assert len(report["per_rule"]) == N
    for (v, alpha, L, damping, rate), v_i, alpha_i in zip(report["per_rule"], VEL, ALPHA):
        assert (v, alpha, L) == (v_i, alpha_i, 0.0)
        assert rate == pytest.approx(min(-alpha_i, pd_rate), rel=1e-6, abs=1e-9)
        # every pole real: damping 1, except the pole at s = 0 (damping 0 by definition)
        assert damping == pytest.approx(0.0 if alpha_i == 0.0 else 1.0, abs=1e-6)


def test_schedule_report_of_mode_3_names_where_the_schedule_is_weakest():
    report = schedule_report(P, points_per_interval=40)
    assert P.mode == 3 and report == schedule_report(P, 40, mode=3)
    assert report["v_slowest"] == 0.0  # the rule at rest is the slowest (docs/method.md#stability)
    assert [entry[2] for entry in report["per_rule"]] == list(GAIN)
    # the least damped point of the grid: numpy on the same 40-point grid finds it too
    grid = [VEL[i] + (VEL[i + 1] - VEL[i]) * j / 39 for i in range(N - 1) for j in range(40)]
    dampings = [damping_and_rate(A(np.interp(v, VEL, ALPHA), np.interp(v, VEL, GAIN)))[0] for v in grid]
    assert report["v_min_damping"] == grid[int(np.argmin(dampings))]
    assert report["min_damping"] == pytest.approx(min(dampings), abs=1e-9)


def test_cubic_roots_are_accurate_to_round_off():
    """The bracketed, deflated and polished roots agree with numpy's to 1e-10 (relative), and
    each leaves a residual at round-off level (Newton polishing on the undeflated cubic)."""
    from servo_cosim.controller.stability import characteristic_polynomial, cubic_roots
    rng = np.random.default_rng(11)
    polynomials = [characteristic_polynomial(-10 ** rng.uniform(-3, 5), 10 ** rng.uniform(-6, 1), P.J, P.K,
                                             P.lambda_, P.sigma0) for _ in range(200)]
    # and cubics of every shape: three real roots, a complex pair left or right of the real root
    polynomials.append(tuple(np.poly([-3.0, -1.0, -0.2])[1:]))
    for r, re, im in ((-0.5, -2.0, 7.0), (4.0, -1e-3, 2.0), (-1e3, 0.5, 1e-2), (0.7, 0.7, 3.0)):
        coefficients = np.poly([r, complex(re, im), complex(re, -im)]).real
        polynomials.append(tuple(coefficients[1:]))
    polynomials.append((1.0, -4.0, -4.0))  # roots -1, 2, -2: quadratic factor with b1 < 0
    # the real root beyond 1 + max(|a1|, |a0|), beyond 1 + max(|a2|, |a0|) and beyond 1 + max(|a2|, |a1|)
    # (s^3 - 1000: root 10): the bracket needs all three
    polynomials.append(tuple(np.poly([-1000.0, complex(-0.1, 0.1), complex(-0.1, -0.1)]).real[1:]))
    polynomials.append(tuple(np.poly([10.0, complex(-0.9, 0.2), complex(-0.9, -0.2)]).real[1:]))
    polynomials.append((0.0, 0.0, -1000.0))
    for a2, a1, a0 in polynomials:
        ours = cubic_roots(a2, a1, a0)
        assert [s.real for s in ours] == sorted((s.real for s in ours), reverse=True)
        ref = np.roots([1.0, a2, a1, a0])
        for s in ref:
            assert np.min(np.abs(np.array(ours) - s)) <= 1e-10 * max(1.0, abs(s)), (a2, a1, a0)
        for s in ours:  # backward error at round-off: the polished roots are roots of a nearby cubic
            scale = abs(s) ** 3 + abs(a2) * abs(s) ** 2 + abs(a1) * abs(s) + abs(a0)
            assert abs(((s + a2) * s + a1) * s + a0) <= 1e-15 * scale, (a2, a1, a0)
    for alpha, L in ((0.0, 0.003), (-24.5, 0.01), (-9800.0, 0.1)):
        assert np.array(characteristic_polynomial(alpha, L, P.J, P.K, P.lambda_, P.sigma0)) == \
            pytest.approx(np.poly(A(alpha, L))[1:], rel=1e-12, abs=0)


@pytest.mark.parametrize("paper_eq12", [False, True])
def test_schedule_report_visits_every_interval_on_a_uniform_grid(monkeypatch, paper_eq12):
    """Every rule, then points_per_interval velocities on each interval, end points included."""
    import servo_cosim.controller.stability as stability
    visited = []
    real = stability.pole_summary

    def recording(alpha, L, *args):
        visited.append((alpha, L))
        return real(alpha, L, *args)

    monkeypatch.setattr(stability, "pole_summary", recording)
    stability.schedule_report(P, points_per_interval=5, paper_eq12=paper_eq12)
    expected = list(zip(ALPHA, GAIN))
    for i in range(N - 1):
        for j in range(5):
            v = VEL[i] + (VEL[i + 1] - VEL[i]) * j / 4
            L = np.interp(v, VEL, GAIN)
            alphas = (ALPHA[i], ALPHA[i + 1]) if paper_eq12 else (np.interp(v, VEL, ALPHA),)
            expected += [(alpha, L) for alpha in alphas]
    assert len(visited) == len(expected)
    for (alpha, L), (want_alpha, want_L) in zip(visited, expected):
        assert alpha == pytest.approx(want_alpha, rel=1e-12, abs=1e-12)
        assert L == pytest.approx(want_L, rel=1e-12, abs=1e-15)


def test_a_slow_but_stable_schedule_is_stable():
    """L = 1e-5 everywhere: the rule at rest decays at about sigma0 L / K = 0.098/s, slowly but surely."""
    p = ControllerParameters(rule_gain=[1e-5] * len(P.rule_gain))
    report = schedule_report(p, points_per_interval=50)
    assert report["stable"]
    assert report["slowest_rate"] == pytest.approx(P.sigma0 * 1e-5 / P.K, rel=0.01, abs=0)
    assert report["v_slowest"] == 0.0


def test_schedule_report_default_grid_has_400_points_per_interval(monkeypatch):
    import servo_cosim.controller.stability as stability
    calls = []
    monkeypatch.setattr(stability, "pole_summary", lambda alpha, L, *args: calls.append(alpha) or (1.0, 1.0))
    assert stability.schedule_report(P)["stable"]
    assert len(calls) == N + (N - 1) * 400


def test_damping_ratio_of_poles_on_the_unit_circle_and_at_the_origin():
    """-Re(s)/|s|: 1 for a stable real pole, cos of the angle for a pair, -1 unstable, 0 at s = 0."""
    from servo_cosim.controller.stability import damping_ratio
    assert damping_ratio(complex(-1.0, 0.0)) == 1.0
    assert damping_ratio(complex(1.0, 0.0)) == -1.0
    assert damping_ratio(complex(-0.6, 0.8)) == pytest.approx(0.6, rel=1e-15, abs=0.0)  # |s| = 1
    assert damping_ratio(complex(-3.0, -4.0)) == pytest.approx(0.6, rel=1e-15, abs=0.0)
    assert damping_ratio(0j) == 0.0


def test_polish_refuses_steps_that_do_not_lower_the_residual():
    """Newton polishing keeps a step only if |p| strictly drops; a zero slope ends it."""
    from servo_cosim.controller.stability import _polish
    # p(s) = s^3 - 6 s^2 - 5 s + 5: from s = 0 (p = 5, p' = -5) the step lands on s = 1 where
    # p = -5, no lower: refused, although steps from s = 1 would go on to the root at 0.605.
    assert _polish(0.0, -6.0, -5.0, 5.0) == 0.0
    # p(s) = s^3 - 8 at s = 0: zero slope, no step possible (and no division by zero).
    assert _polish(0.0, 0.0, 0.0, -8.0) == 0.0
    # from s = 1, the same cubic's steps do lower |p|: polishing reaches its root to round-off
    root = _polish(1.0, -6.0, -5.0, 5.0)
    assert abs(((root - 6.0) * root - 5.0) * root + 5.0) <= 4e-15 * (root ** 3 + 6 * root ** 2 + 5 * root + 5)


def test_polish_is_eight_newton_steps_at_most():
    """Polishing removes deflation round-off near a root; it is not a root finder: from far away it
    stops after 8 Newton steps. p(s) = (s - 1)^2 (s + 2), whose double root Newton approaches
    only linearly, each step lowering |p|."""
    from servo_cosim.controller.stability import _polish
    s = 3.0
    for _ in range(8):
        s -= (s - 1.0) ** 2 * (s + 2.0) / (3.0 * s * s - 3.0)
    assert 1.01 < s < 1.02
    assert _polish(3.0, 0.0, -3.0, 2.0) == pytest.approx(s, rel=1e-14, abs=0.0)


def cubic_with_roots(*roots):
    """Monic real cubic with the given roots (a conjugate pair for complex ones): (a2, a1, a0)."""
    return tuple(float(c) for c in np.poly(roots).real[1:])


# Well-conditioned roots of very different magnitudes, at scales from 1e-6 to 1e6: each root
# comes out to relative accuracy (numpy's companion-matrix roots are only accurate relative to
# the largest root). With a root 1e-17 times the others the quadratic factor's discriminant
# equals b1^2 in floating point: only the non-cancelling (Citardauq) form keeps both of its roots.
WIDE_ROOTS = [(-3, -1, -1e-12), (-1e-12, 1, 3), (-1, -1e-9, 2), (0.5, -1.5, 1e-10),
              (-2, complex(-1e-6, 1), complex(-1e-6, -1)), (-1e-10, complex(-1, 2), complex(-1, -2)),
              (1.5, -1.2, -1e-7), (-1.5, 1.2, 1e-7), (-3, -1, -1e-17), (-3, -0.5, -1e-17), (3, 1, 1e-17),
              (3, 0.5, 1e-17),
              # a pair 1e-9 times the real root: the quadratic factor's constant term from -a0 / s_real
              (-1, 1e-9, 2e-9), (1, -1e-9, -3e-9), (2, -1e-9, -3e-9), (-0.5, 1e-9, 2e-9),
              (-1.25, complex(1e-9, 1e-10), complex(1e-9, -1e-10))]


@pytest.mark.parametrize("scale", [1e-6, 1e-3, 1.0, 1e3, 1e6])
def test_cubic_roots_of_every_magnitude_to_relative_accuracy(scale):
    from servo_cosim.controller.stability import cubic_roots
    for roots in WIDE_ROOTS:
        roots = [complex(r) * scale for r in roots]
        ours = cubic_roots(*cubic_with_roots(*roots))
        for r in roots:
            assert min(abs(s - r) for s in ours) <= 1e-13 * abs(r), (roots, ours)


def test_cubic_roots_with_a_double_root_at_the_origin():
    """s^2 (s - 2): the deflated quadratic is s^2 itself (b1 = b0 = 0), so both of its roots are 0;
    a double root is only sqrt(round-off) conditioned, hence the 1e-8."""
    from servo_cosim.controller.stability import cubic_roots
    ours = cubic_roots(-2.0, 0.0, 0.0)
    assert ours[0] == 2.0
    assert abs(ours[1]) <= 1e-8 and abs(ours[2]) <= 1e-8


@pytest.mark.parametrize("others", [(0.25, 0.5), (-1.0, 3.0), (0.5, 0.75), (complex(-1.0, 2.0), complex(-1.0, -2.0))])
def test_cubic_roots_with_a_root_at_the_origin(others):
    """a0 = 0: the root 0 comes out exactly (the bisection's first midpoint is 0, kept as the lower
    end), and the quadratic factor keeps the other two (its constant term is then a1)."""
    from servo_cosim.controller.stability import cubic_roots
    ours = cubic_roots(*cubic_with_roots(0.0, *others))
    assert min(abs(s) for s in ours) == 0.0
    for r in others:
        assert min(abs(s - r) for s in ours) <= 1e-14 * abs(r), ours
    # mode 2 at rest (alpha = 0, L = 0): a pole at s = 0 and the double PD pole at -K/(2 J) = -50/s
    poles = error_poles(0.0, 0.0, P.J, P.K, P.lambda_, P.sigma0)
    assert poles[0] == 0.0
    assert poles[1] == pytest.approx(-50.0, rel=1e-7, abs=0) and poles[2] == pytest.approx(-50.0, rel=1e-7, abs=0)
