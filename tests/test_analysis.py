"""Post-run analysis against closed forms and the numbers quoted in shared/VALIDATION.md."""

import numpy as np
import pytest

from ibmdem_jax.report import analysis


def test_wen_yu_and_bed_weight_match_validation_numbers():
    umf = analysis.wen_yu_umf(11.447e-3, 900.0, 1.205, 1.81e-5)
    assert abs(umf - 1.81) < 0.01  # VALIDATION.md: ≈ 1.81 m/s
    v = np.pi * 0.005**2 * 0.010
    w = analysis.bed_weight_per_area(110, v, 900.0, 1.205, 0.150 * 0.020)
    assert 242 <= w <= 265  # ≈ 242–265 Pa for H0 = 50 mm


def test_ergun_limits():
    # viscous limit: linear in u; inertial limit: quadratic
    g1 = analysis.ergun_gradient(1e-4, 0.4, 0.01, 1.0, 0.0, 1.0)
    g2 = analysis.ergun_gradient(2e-4, 0.4, 0.01, 1.0, 0.0, 1.0)
    np.testing.assert_allclose(g2 / g1, 2.0, rtol=1e-12)
    np.testing.assert_allclose(g1, 150 * 0.36 * 1e-4 / (0.064 * 1e-4), rtol=1e-12)
    i1 = analysis.ergun_gradient(1.0, 0.4, 0.01, 1.0, 1.0, 0.0)
    np.testing.assert_allclose(analysis.ergun_gradient(3.0, 0.4, 0.01, 1.0, 1.0, 0.0) / i1, 9.0)


def test_spectrum_finds_a_known_frequency_on_an_uneven_clock():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.8e-3, 1.2e-3, 8000))
    x = 3.0 * np.sin(2 * np.pi * 2.3 * t) + rng.normal(0, 1.0, t.size)
    f, p, f_dom = analysis.spectrum(t, x, segment_s=4.0)
    assert abs(f_dom - 2.3) < 0.3


def test_sinusoid_frequency_resolves_a_short_window():
    # 1.5 s at 500 Hz of an oscillation in noise (power SNR 4.5) on a drift: Welch halves have
    # 1.33 Hz bins; the least-squares sinusoid must land within 0.05 Hz; pure noise explains little
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0.0, 1.5, 750))
    for f0 in (1.7, 2.3, 3.1):
        x = 3.0 * np.sin(2 * np.pi * f0 * t + 0.4) + 40.0 * t + rng.normal(0, 1.0, t.size)
        f, r2 = analysis.sinusoid_frequency(t, x)
        assert abs(f - f0) < 0.05, (f0, f)
        assert r2 > 0.7
    f_w = analysis.spectrum(t, 3.0 * np.sin(2 * np.pi * 2.3 * t), segment_s=0.75)[2]
    assert abs(f_w - 2.3) > 0.2  # the Welch bin cannot place it
    _, r2 = analysis.sinusoid_frequency(t, rng.normal(0, 1.0, t.size))
    assert r2 < 0.1


def test_profiles_and_nearest():
    pos = np.zeros((2, 3, 3))
    pos[:, :, 0] = [0.01, 0.05, 0.09]
    pos[:, :, 2] = 0.02
    vel = np.zeros_like(pos)
    vel[:, :, 2] = [1.0, 2.0, 3.0]
    prof = analysis.velocity_profiles(pos, vel, np.array([0.0, 0.03, 0.06, 0.1]), [0.02, 0.2], 0.01)
    np.testing.assert_allclose(prof["vz"][0], [1.0, 2.0, 3.0])
    assert np.all(np.isnan(prof["vz"][1]))
    assert analysis.nearest_particles(pos[0], [(0.05, 0, 0.02), (0.1, 0, 0)]) == [1, 2]


def test_cell_centre_velocity_and_gas_profiles():
    # a linear field u_z = z on faces z_f = (k + 1) Δ: the centre value is (k + 1/2) Δ, and the low
    # boundary face (z = 0) carries 0
    nx, ny, nz, h = 4, 3, 5, 0.1
    u = np.zeros((3, nx, ny, nz))
    u[2] = (np.arange(nz) + 1.0) * h
    c = analysis.cell_centre_velocity(u)
    assert np.allclose(c[2], (np.arange(nz) + 0.5) * h)
    c = analysis.cell_centre_velocity(u, (0.0, 0.0, 1.0))
    assert np.isclose(c[2, 0, 0, 0], 0.5 * (1.0 + h))
    # fluid-weighted profile: a half-solid cell with zero gas velocity does not pull the mean down
    vel = np.zeros((2, 3, nx, ny, nz))
    vel[:, 2] = 2.0
    alpha = np.zeros((2, nx, ny, nz))
    alpha[:, 0, 0, :] = 1.0
    vel[:, 2, 0, 0, :] = 0.0
    zc = (np.arange(nz) + 0.5) * h
    prof = analysis.gas_profiles(vel, alpha, zc, [0.05, 0.25])
    assert prof.shape == (2, nx) and np.allclose(prof, 2.0)


def test_block_standard_error_of_white_noise():
    rng = np.random.default_rng(0)
    t = np.arange(20000) * 1e-3
    x = rng.normal(0.0, 1.0, t.size)
    se = analysis.block_standard_error(t, x, 1.0)  # 20 blocks of 1000 samples
    assert 0.6 / np.sqrt(t.size) < se < 1.6 / np.sqrt(t.size)
    assert np.isnan(analysis.block_standard_error(t[:500], x[:500], 1.0))


def test_interior_gradient_of_a_linear_profile_with_loose_ends():
    from ibmdem_jax.studies import packed_bed as pb

    z = np.linspace(0.001, 0.079, 40)
    eps = np.where((z > 0.01) & (z < 0.04), 0.4, 0.9)  # loose bottom and top layers
    p = 100.0 - 2000.0 * z - pb.RHO * 9.81 * z  # 2000 Pa/m of friction + the gas head
    p[z > 0.045] = 0.0  # an exit region the fit must not see
    grad, ergun, e = pb.interior_gradient(z, p, eps, 0.05, 1.0)
    np.testing.assert_allclose(grad, 2000.0, rtol=1e-9)
    np.testing.assert_allclose(e, 0.4)
    np.testing.assert_allclose(ergun, analysis.ergun_gradient(1.0, 0.4, pb.D_V, pb.PHI, pb.RHO, pb.MU))


def test_fluid_torque_power_sign():
    w = np.zeros((2, 3, 3))
    w[:, :, 2] = 10.0  # every particle spins about z
    damping = -1e-6 * w  # a torque against the spin
    np.testing.assert_allclose(analysis.fluid_torque_power(damping, w), [-1e-4, -1e-4])
    np.testing.assert_allclose(analysis.fluid_torque_power(-damping, w), [1e-4, 1e-4])


def test_beetstra_limits():
    # Stokes limit: Carman–Kozeny 180 μ u φ²/(ε³ d²) (+ the ε²(1 + 1.5√φ) term, 1 % at ε = 0.4)
    u, mu = 1e-5, 1.0
    ck = 180 * mu * u * 0.6**2 / (0.4**3)
    assert abs(analysis.beetstra_gradient(u, 0.4, 1.0, 1.0, mu) / ck - 1) < 0.015
    # at Re = 666, φ = 0.56 the lattice-Boltzmann correlation sits ≈ 27 % under Ergun (Beetstra et al.)
    r = analysis.beetstra_gradient(1.0, 0.44, 1.0, 1.0, 1 / 666) / analysis.ergun_gradient(
        1.0, 0.44, 1.0, 1.0, 1.0, 1 / 666
    )
    assert 0.65 < r < 0.8


def test_random_sphere_packing_has_no_overlaps():
    from ibmdem_jax.studies.sphere_packing import UPSTREAM, random_packing

    for depth, L, n in ((None, 4.0, 86), (2.0, 8.0, 79)):
        x = random_packing(n, L, 5.0, seed=1, depth=depth)
        r = x[:, None] - x[None]
        per = 2 if depth is None else 1
        r[..., :per] -= L * np.round(r[..., :per] / L)
        d = np.linalg.norm(r, axis=-1) + 10 * np.eye(n)
        assert d.min() > 1.0 and x[:, 2].min() >= UPSTREAM + 0.5 and x[:, 2].max() <= UPSTREAM + 4.5
        if depth is not None:
            assert x[:, 1].min() >= 0.5 and x[:, 1].max() <= depth - 0.5


def test_report_withholds_a_frequency_from_a_window_of_under_three_periods():
    """A 2.7 Hz slug signal: a 0.7 s window (1.9 periods, 1 s run) gives no frequency and says why; a 2 s window
    (5.4 periods) gives it, from Welch bins of 0.5 Hz, and the summary prints it with its window."""
    from ibmdem_jax.report.bed import _window_numbers, default_t0, summary_lines

    rng = np.random.default_rng(0)
    for t_end, expect in ((1.0, False), (2.5, True)):
        t0 = default_t0(t_end)
        t = np.arange(0.0, t_end + 1e-9, 0.002)
        dp = 254.0 + 40.0 * np.sin(2 * np.pi * 2.7 * t) + rng.normal(0, 5, t.size)
        H = 0.1 + 0.01 * np.sin(2 * np.pi * 2.7 * t)
        res, _ = _window_numbers(t, dp, H, 254.0, 0.0, t >= t0)
        res.update(t0_s=t0, t_end_s=t_end, bed_weight_pa=254.0)
        text = "\n".join(summary_lines(res))
        if expect:
            assert t0 == 0.5 and res["frequency_resolution_hz"] == pytest.approx(0.5, rel=0.01)
            assert abs(res["dominant_frequency_hz"] - 2.7) <= 0.5 and abs(res["sinusoid_frequency_hz"] - 2.7) < 0.05
            assert "dominant Δp frequency" in text and "2.00 s after" in text
        else:
            assert t0 == pytest.approx(0.3) and "dominant_frequency_hz" not in res
            assert "3 needed" in res["frequency_withheld"] and "no frequency" in text
        assert res["dp_over_weight"] == pytest.approx(1.0, abs=0.05)


def test_ergun_umf_is_where_ergun_carries_the_buoyant_weight():
    """At Ergun's U_mf the gradient equals (1 − ε)(ρ_p − ρ_f) g (to round-off), and a looser packing
    needs more gas."""
    args = (11.447e-3, 0.874, 900.0, 1.2, 1.81e-5)
    for eps in (0.358, 0.43):
        u = analysis.ergun_umf(eps, *args)
        w = (1 - eps) * (900.0 - 1.2) * 9.81
        assert analysis.ergun_gradient(u, eps, 11.447e-3, 0.874, 1.2, 1.81e-5) == pytest.approx(w, rel=1e-12)
    assert analysis.ergun_umf(0.43, *args) > analysis.ergun_umf(0.358, *args)
