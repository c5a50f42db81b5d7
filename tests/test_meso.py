"""The unresolved (point-source) model: scene choice, kernel, drag exchange, packed bed, settling,
and the fluidized bed (``ibmdem validate meso-*`` cases, run here)."""

import numpy as np
import pytest

from ibmdem_jax.scene import schema
from ibmdem_jax.scene import build as scenes
from ibmdem_jax.errors import SceneError
from ibmdem_jax.meso import drag
from ibmdem_jax.validation import assert_passed, meso


def test_unresolved_scene_compiles_no_ibm():
    raw = meso._lattice_bed(nz=2, end=0.01)
    sc = scenes.build(raw)
    st = sc.coupled.static
    assert type(st).__name__ == "MesoStatic" and not hasattr(st, "ibm")
    assert sc.coupled.info["model"] == "unresolved" and sc.coupled.info["plenum"] == 0.0
    assert schema.validate(raw)["fluid"]["closure"] == "gidaspow"
    raw["particles"]["fixed"] = True
    with pytest.raises(SceneError, match="particles.fixed = true is not supported by fluid.model = 'unresolved'"):
        scenes.build(raw)


def test_gidaspow_is_ergun_below_0p8_and_closures_meet_the_stokes_limit():
    """The closures against their definitions: Gidaspow's packed-bed gradient is Ergun's (to
    round-off); at ε → 1 and Re → 0 every closure tends to Stokes drag 3π μ d (Di Felice's C_D =
    (0.63 + 4.8/√Re)² is 23/Re there: within 5 %)."""
    from ibmdem_jax.report import analysis

    V = np.pi / 6 * 0.01**3
    for eps in (0.4, 0.476, 0.7):
        for u in (0.1, 1.0, 2.0):
            g = float(drag.pressure_gradient("gidaspow", u, eps, 0.01, 1.0, 1.205, 1.81e-5, V))
            assert g == pytest.approx(float(analysis.ergun_gradient(u, eps, 0.01, 1.0, 1.205, 1.81e-5)), rel=1e-5)
    stokes = 3 * np.pi * 1.0 * 0.01
    for c in drag.CLOSURES:
        K = float(drag.coefficient(c, 1.0 - 1e-6, 1e-7, 0.01, 1.0, 1000.0, 1.0, V))
        assert K == pytest.approx(stokes, rel=0.05), c


def test_meso_volume_is_conserved():
    assert_passed(meso._volume())


def test_meso_drag_exchange_conserves_momentum():
    assert_passed(meso._momentum())


def test_meso_packed_bed_interior_gradient_is_ergun():
    """The meso-ergun case: 0.1, 0.5, 1.0, 1.5 m/s as one batch of 0.6 s (measured 2026-12-17:
    −0.99 / +0.02 / −0.01 / −0.03 %; the whole bed's Δp, surface and distributor included, −8.5 to
    −10 %); ≈ 1 min."""
    assert_passed(meso._ergun())


def test_meso_settling_reaches_the_closure_slip():
    assert_passed(meso._settling())


@pytest.mark.slow
@pytest.mark.long
def test_meso_fluidized_bed_carries_its_weight():
    assert_passed(meso._bed_weight())


@pytest.mark.slow
@pytest.mark.long
def test_meso_deep_bed_umf_is_ergun_at_its_voidage():
    """The 190 mm bed: U_mf within 10 % of Ergun's at the packing's voidage (docs/meso.md)."""
    assert_passed(meso._umf_deep())


def test_rotational_drag_spins_a_sphere_down_at_stokes_rate():
    assert_passed(meso._rotational_drag())


def test_rotational_drag_formula_and_the_gas_rotation():
    """Stokes' torque −π μ d³ Ω exactly below Re_r = 32, Dennis et al.'s correction continuous there
    (0.2 %) and rising above; no torque on a sphere co-rotating with the gas (ω = ½ ∇×u); the
    vorticity of a solid-body rotation is 2Ω exactly on the grid."""
    import jax.numpy as jnp
    from ibmdem_jax.meso import rotation

    mu, rho, d = 1e-3, 1000.0, 0.002
    w = jnp.array([[0.0, 0.0, 1.0]])
    t = rotation.torque(w, jnp.zeros((1, 3)), mu, rho, d)
    assert float(t[0, 2]) == pytest.approx(-np.pi * mu * d**3, rel=1e-6)
    assert float(rotation.correction(jnp.asarray(32.0 * (1 + 1e-6)))) == pytest.approx(1.0, abs=2e-3)
    assert float(rotation.correction(jnp.asarray(500.0))) > 1.5
    assert float(jnp.abs(rotation.torque(w, 2 * w, mu, rho, d)).max()) == 0.0
    n, h = 8, 0.01
    x = (np.arange(n) + 0.5) * h
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    om = np.array([0.3, -0.2, 0.5])
    r = np.stack([X, Y, Z]) - 0.04
    u_c = np.stack([om[1] * r[2] - om[2] * r[1], om[2] * r[0] - om[0] * r[2], om[0] * r[1] - om[1] * r[0]])
    vort = rotation.centre_vorticity(jnp.asarray(u_c), (h, h, h), (False, False, False))
    np.testing.assert_allclose(np.asarray(vort), 2 * om[:, None, None, None] * np.ones((3, n, n, n)), atol=1e-5)
