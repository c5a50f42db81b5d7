"""Drag closures of the unresolved model, all written as the model-B coefficient K (N s/m) of one
particle: its drag is F_i = K_i (u_i − v_i), u_i the interstitial gas velocity at the particle.

Conventions (Zhou, Kuang, Chu & Yu 2010, J. Fluid Mech. 661, "model B": the gas pressure gradient
acts on the gas only, and the particle sees the drag plus the buoyancy ρ_f V g). In a packed bed
the gas momentum balance is −∇p = n K (u − v) with n the particles per volume, so a closure given
as a pressure gradient or as a model-A momentum-exchange coefficient β_A (Gidaspow's; −ε∇p = β_A
(u − v)) maps to K = β_A V_p / (ε (1 − ε)); a per-particle model-A drag f_d (Di Felice's) maps to
K |u − v| = f_d / ε.

Shape (the seed's 10 mm × 10 mm cylinders): the equal-volume diameter d_v and the sphericity ψ
(Wadell: the surface of the equal-volume sphere over the true surface; 0.874 for L = D). Ergun's
terms use ψ d_v (Ergun 1952's shape factor, as in Kunii & Levenspiel 1991, eq. 3.2); the
single-particle terms (Wen–Yu, Di Felice, Beetstra) use d_v. The gas fraction is floored at
``EPS_MIN`` (a cell cannot hold more solid than a dense packing; the kernel's smoothing can
momentarily put more in one cell, which would make Ergun's terms blow up).

* ``gidaspow``: Ergun for ε < 0.8, Wen & Yu (1966) above (Gidaspow 1994):
  β_A = 150 (1 − ε)² μ / (ε (ψ d_v)²) + 1.75 (1 − ε) ρ |u − v| / (ψ d_v), or
  β_A = ¾ C_D ρ ε (1 − ε) |u − v| / d_v · ε^−2.65, C_D = 24/Re (1 + 0.15 Re^0.687) (Re < 1000),
  0.44 above, Re = ε ρ |u − v| d_v / μ.
* ``di_felice``: f_d = ½ C_D ρ π d_v²/4 ε² |u − v| (u − v) ε^−χ, C_D = (0.63 + 4.8 / √Re)²,
  χ = 3.7 − 0.65 exp(−(1.5 − log₁₀ Re)² / 2) (Di Felice 1994).
* ``beetstra``: Beetstra, van der Hoef & Kuipers (2007, AIChE J. 53, 489), eq. 14: the force
  normalised by the Stokes drag of the superficial slip, F = F_d / (3π μ d_v ε |u − v|), with
  φ = 1 − ε and Re = ρ d_v ε |u − v| / μ, F = 10 φ / ε² + ε² (1 + 1.5 √φ) + 0.413 Re / (24 ε²) ·
  (1/ε + 3 φ ε + 8.4 Re^−0.343) / (1 + 10^(3φ) Re^−(1 + 4φ)/2); in their convention
  (van der Hoef et al. 2005) F_d is the total fluid force on the particle less the mean-pressure-
  gradient part carried by its volume, so −∇p = n F_d / ε: K = F_d / (ε |u − v|).
"""

from __future__ import annotations

import jax.numpy as jnp

EPS_MIN = 0.3
CLOSURES = ("gidaspow", "di_felice", "beetstra")


def _re(eps, slip, d, rho, mu):
    return jnp.maximum(eps * rho * slip * d / mu, 1e-12)


def ergun_coefficients(eps, d_e, rho, mu):
    """(A, B) of Ergun's −dp/dz = A u + B u² (Pa/m, superficial u) for voidage ε and the effective
    diameter d_e = ψ d_v (works on numpy and JAX arrays; the one copy of Ergun's 150 and 1.75)."""
    return 150.0 * mu * (1 - eps) ** 2 / (eps**3 * d_e * d_e), 1.75 * rho * (1 - eps) / (eps**3 * d_e)


def beetstra_f(eps, re):
    """Beetstra, van der Hoef & Kuipers (2007)'s F(ε, Re): the drag per Stokes drag 3πμ d u without
    the mean-pressure-gradient part (Re = ρ u d/μ on the superficial u; numpy or JAX arrays)."""
    phi = 1.0 - eps
    return (
        10.0 * phi / eps**2
        + eps**2 * (1.0 + 1.5 * phi**0.5)
        + 0.413
        * re
        / (24.0 * eps**2)
        * (1.0 / eps + 3.0 * phi * eps + 8.4 * re**-0.343)
        / (1.0 + 10.0 ** (3.0 * phi) * re ** (-(1.0 + 4.0 * phi) / 2.0))
    )


def gidaspow(eps, slip, d_v, psi, rho, mu, volume):
    a, b = ergun_coefficients(eps, psi * d_v, rho, mu)
    # Ergun at the superficial slip ε|u−v|: 150 (1−ε)² μ/(ε d_e²) + 1.75 (1−ε) ρ |u−v| / d_e
    beta_ergun = eps**2 * (a + b * eps * slip)
    re = _re(eps, slip, d_v, rho, mu)
    cd = jnp.where(re < 1000.0, 24.0 / re * (1.0 + 0.15 * re**0.687), 0.44)
    beta_wy = 0.75 * cd * rho * eps * (1 - eps) * slip / d_v * eps**-2.65
    beta = jnp.where(eps < 0.8, beta_ergun, beta_wy)
    return beta * volume / (eps * (1 - eps))


def di_felice(eps, slip, d_v, psi, rho, mu, volume):
    re = _re(eps, slip, d_v, rho, mu)
    cd = (0.63 + 4.8 / jnp.sqrt(re)) ** 2
    chi = 3.7 - 0.65 * jnp.exp(-0.5 * (1.5 - jnp.log10(re)) ** 2)
    f_over_slip = 0.5 * cd * rho * jnp.pi * d_v**2 / 4 * eps**2 * slip * eps**-chi
    return f_over_slip / eps


def beetstra(eps, slip, d_v, psi, rho, mu, volume):
    F = beetstra_f(eps, _re(eps, slip, d_v, rho, mu))
    return 3.0 * jnp.pi * mu * d_v * eps * F / eps


def coefficient(closure: str, eps, slip, d_v, psi, rho, mu, volume):
    """K (N s/m) per particle, model B (module doc); ``eps`` floored at ``EPS_MIN``."""
    eps = jnp.clip(eps, EPS_MIN, 1.0 - 1e-6)
    slip = jnp.maximum(slip, 0.0)
    fn = {"gidaspow": gidaspow, "di_felice": di_felice, "beetstra": beetstra}[closure]
    return fn(eps, slip, d_v, psi, rho, mu, volume)


def pressure_gradient(closure: str, u_s, eps, d_v, psi, rho, mu, volume):
    """−dp/dz of a fixed bed at superficial velocity u_s and gas fraction ε under the closure,
    n K u with u = u_s/ε and n = (1 − ε)/V (the packed-bed check, and the U_mf balance)."""
    u = u_s / eps
    return (1.0 - eps) / volume * coefficient(closure, eps, u, d_v, psi, rho, mu, volume) * u
