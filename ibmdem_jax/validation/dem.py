"""DEM validation cases against the analytic references of ``shared/VALIDATION.md``.

Every case builds a tiny system through the public API (shapes → DemStatic → params → state →
``make_dem_step``), runs it in a jitted ``lax.scan`` and compares with a closed-form result. Sweeps
over restitution run as one ``vmap`` (one compile per geometry).

Over 500 lines on purpose: one small, self-contained function per registered case (a reader
checks a case against its reference in one place); splitting them would scatter the registry.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.experimental
import jax.numpy as jnp
import numpy as np

from ..dem import quaternion as quat
from ..dem.contact import damping_ratio
from ..dem.model import FLOAT, DemStatic, collision_time, energies, init_state, make_dem_step, make_params
from ..dem.shapes import make_shape
from ..dem.walls import box_walls
from .registry import Metric, bound, case

SPHERE = make_shape("sphere", 0.010)
CYL21 = make_shape("cylinder", 0.010, 0.010, "21-sphere")
LONG3 = make_shape("cylinder", 0.010, 0.030, "3-sphere")
BOX = (0.2, 0.2, 0.2)
STEPS_PER_COLLISION = 64  # validation resolution (second-order scheme: e error ≤ 0.4 % at e = 0.1)


def clipped_restitution(e: float) -> float:
    """Restitution of the linear spring–dashpot when the normal force is clipped at zero (no
    tension): the contact ends when k δ + η δ' = 0 (computed from the closed-form solution)."""
    g = float(damping_ratio(e))
    wd = math.sqrt(1 - g * g)
    # δ(τ) = e^{-gτ} sin(wd τ)/wd, δ'(τ) = e^{-gτ}(cos(wd τ) - g sin(wd τ)/wd); force ∝ δ + 2g δ'
    tau = (math.pi - math.atan2(2 * g * wd, 1 - 2 * g * g)) / wd
    return -math.exp(-g * tau) * (math.cos(wd * tau) - g * math.sin(wd * tau) / wd)


@functools.lru_cache(maxsize=None)
def _runner(static: DemStatic, n_steps: int, record: str):
    """Jitted scan of ``n_steps`` returning the final state and a per-step record."""
    step = make_dem_step(static)
    r = float(max(static.shape.radii))

    def rec(s):
        if record == "pair_gap":  # body 0 vs 1 centre distance minus contact distance (1-sphere)
            return jnp.linalg.norm(s.position[1] - s.position[0]) - 2 * r
        if record == "wall_gap":  # lowest sphere surface above z = 0
            off = jnp.asarray(np.asarray(static.shape.offsets), FLOAT())
            zs = s.position[0, 2] + (quat.rotate(s.orientation[0], off))[:, 2]
            return jnp.min(zs) - r
        if record == "face_gap":  # cylinder faces along z (bodies 0 below 1)
            return s.position[1, 2] - s.position[0, 2] - static.shape.length
        if record == "z0":
            return s.position[0, 2]
        if record == "x0":
            return s.position[0, 0]
        if record == "omega_body":
            R = quat.to_matrix(s.orientation[0])
            return R.T @ s.angular_velocity[0]
        return jnp.zeros(())

    @jax.jit
    def run(state, params):
        def body(s, _):
            s = step(s, params)
            return s, rec(s)

        return jax.lax.scan(body, state, None, length=n_steps)

    return run


def _contact_duration(gap: np.ndarray, dt: float) -> float:
    """Time between the first downward and the next upward zero crossing of ``gap`` (linear
    interpolation between steps)."""
    inside = np.nonzero(gap < 0)[0]
    if len(inside) == 0:
        return float("nan")
    a, b = inside[0], inside[-1]
    t_in = (a - 1) + gap[a - 1] / (gap[a - 1] - gap[a])
    t_out = b + gap[b] / (gap[b] - gap[b + 1])
    return (t_out - t_in) * dt


def _impact_batch(static, restitutions, kind: str, v0: float = 1.0, k_n: float = 810.0, clip: bool = False):
    """vmapped normal impacts; returns (measured e, measured t_c, analytic t_c) per restitution."""
    es = np.asarray(restitutions, np.float32)
    base = make_params(dt=1e-5, k_n=k_n, restitution=float(es[0]), gravity=(0, 0, 0))
    n_par = 7 if kind == "face" else 1
    tcs = np.array(
        [collision_time(base._replace(restitution=FLOAT()(e)), static, n_par, wall=(kind == "wall")) for e in es]
    )
    dts = tcs / STEPS_PER_COLLISION
    n_steps = int(3 * STEPS_PER_COLLISION)
    gap0 = 0.25 * v0 * tcs.max()  # start a quarter collision time before contact
    if kind == "wall":
        pos = [[0.1, 0.1, SPHERE.radii[0] + gap0]]
        vel = [[0, 0, -v0]]
    elif kind == "pair":
        pos = [[0.1 - 0.005 - gap0 / 2, 0.1, 0.1], [0.1 + 0.005 + gap0 / 2, 0.1, 0.1]]
        vel = [[v0 / 2, 0, 0], [-v0 / 2, 0, 0]]
    else:  # cylinders face to face along z
        pos = [[0.1, 0.1, 0.1 - 0.005 - gap0 / 2], [0.1, 0.1, 0.1 + 0.005 + gap0 / 2]]
        vel = [[0, 0, v0 / 2], [0, 0, -v0 / 2]]
    state = init_state(static, base, pos, velocity=vel)
    params = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (len(es),) + a.shape), base)
    params = params._replace(restitution=jnp.asarray(es), dt=jnp.asarray(dts, FLOAT()))
    record = {"wall": "wall_gap", "pair": "pair_gap", "face": "face_gap"}[kind]
    final, gaps = jax.vmap(_runner(static, n_steps, record), in_axes=(None, 0))(state, params)
    v = np.asarray(final.velocity)
    if kind == "wall":
        e_meas = v[:, 0, 2] / v0
    elif kind == "pair":
        e_meas = (v[:, 1, 0] - v[:, 0, 0]) / v0
    else:
        e_meas = (v[:, 1, 2] - v[:, 0, 2]) / v0
    t_meas = np.array([_contact_duration(np.asarray(g, float), float(dt)) for g, dt in zip(gaps, dts)])
    return e_meas, t_meas, tcs


def _static(shape, n, walls=(), **kw):
    return DemStatic(shape=shape, n_bodies=n, domain=BOX, walls=walls, pair_mode="all", **kw)


E_SWEEP = (0.1, 0.59, 0.9)


@case(
    "dem-normal-impact",
    "dem",
    "sphere–sphere and sphere–wall normal impact: restitution = e (0.5 %), duration = t_c (2 %)",
)
def normal_impact():
    out = {}
    for kind, static in (("pair", _static(SPHERE, 2)), ("wall", _static(SPHERE, 1, box_walls(BOX, faces=("z-",))))):
        out.update(_impact_metrics(static, kind))
    return out


def _impact_metrics(static, kind: str) -> dict:
    """Restitution (0.5 %) and contact duration (2 %) metrics of an e-sweep of normal impacts."""
    e_m, t_m, t_ref = _impact_batch(static, E_SWEEP, kind)
    out = {}
    for e, em, tm, tr in zip(E_SWEEP, e_m, t_m, t_ref):
        out[f"{kind}_e{e}_restitution"] = Metric(float(em), e, 0.005)
        out[f"{kind}_e{e}_contact_time_s"] = Metric(float(tm), float(tr), 0.02)
    return out


@case(
    "dem-cylinder-face-impact",
    "dem",
    "two 21-sphere cylinders face to face (7 sphere pairs in parallel): e (0.5 %), t_c (2 %)",
)
def cylinder_face_impact():
    return _impact_metrics(_static(CYL21, 2), "face")


@case(
    "dem-clipped-tension",
    "dem",
    "normal force clipped at zero: restitution rises to the closed-form value (VALIDATION table)",
)
def clipped_tension():
    static = _static(SPHERE, 1, box_walls(BOX, faces=("z-",)), clip_tension=True)
    es = (0.1, 0.5, 0.9)
    e_m, _, _ = _impact_batch(static, es, "wall")
    table = {0.1: 0.2527, 0.5: 0.5503, 0.9: 0.9020}
    out = {}
    for e, em in zip(es, e_m):
        out[f"e{e}_clipped_restitution"] = Metric(float(em), table[e], 0.005)
        out[f"e{e}_closed_form_vs_table"] = Metric(clipped_restitution(e), table[e], 0.001)
    return out


@case(
    "dem-oblique-impact",
    "dem",
    "oblique sphere–wall impact, gross sliding: e_t = 1 − μ(1+e)/tanθ and ω' = 2.5 μ(1+e)V_n/R (2 %)",
)
def oblique_impact():
    static_free = _static(SPHERE, 1, box_walls(BOX, faces=("z-",)))
    static_clip = _static(SPHERE, 1, box_walls(BOX, faces=("z-",)), clip_tension=True)
    mu, theta = 0.3, math.radians(70.0)
    vn, vt = math.cos(theta), math.sin(theta)
    out = {}
    for label, static, e, e_eff in (("e0.9", static_free, 0.9, 0.9), ("e0.5_clipped", static_clip, 0.5, 0.5503)):
        assert math.tan(theta) > 3.5 * mu * (1 + e_eff)
        p = make_params(dt=1e-5, restitution=e, friction_pw=mu, gravity=(0, 0, 0))
        tc = collision_time(p, static, 1, wall=True)
        p = p._replace(dt=FLOAT()(tc / STEPS_PER_COLLISION))
        r = SPHERE.radii[0]
        s0 = init_state(static, p, [[0.1, 0.1, r + 0.25 * vn * tc]], velocity=[[vt, 0, -vn]])
        s1, _ = _runner(static, 3 * STEPS_PER_COLLISION, "none")(s0, p)
        v, w = np.asarray(s1.velocity[0]), np.asarray(s1.angular_velocity[0])
        et_ref = 1 - mu * (1 + e_eff) / math.tan(theta)
        out[f"{label}_tangential_restitution"] = Metric(float(v[0] / vt), et_ref, 0.02)
        out[f"{label}_rebound_spin_rad_s"] = Metric(float(abs(w[1])), 2.5 * mu * (1 + e_eff) * vn / r, 0.02)
        out[f"{label}_normal_restitution"] = Metric(float(v[2] / vn), e_eff, 0.01)
    return out


def free_top(n_steps: int = 4000, dt: float = 2e-4, omega=(3.0, 0.0, 40.0)):
    """A 21-sphere cylinder spinning freely (no contacts): returns state, records, inertia."""
    static = _static(CYL21, 1)
    p = make_params(dt=dt, gravity=(0, 0, 0))
    q0 = quat.from_axis_angle(jnp.array([1.0, 0, 0]), 0.3)[None]
    R0 = np.asarray(quat.to_matrix(q0[0]))
    s0 = init_state(static, p, [[0.1, 0.1, 0.1]], orientation=q0, angular_velocity=[R0 @ np.asarray(omega)])
    s1, wb = _runner(static, n_steps, "omega_body")(s0, p)
    return static, p, s0, s1, np.asarray(wb, float)


@case(
    "dem-torque-free-cylinder",
    "dem",
    "torque-free symmetric top: energy and angular momentum conserved, body-frame precession "
    "Ω = (I_a − I_t)/I_t ω_axial within 1 %",
)
def torque_free():
    static, p, s0, s1, wb = free_top()
    e0 = energies(static, p, s0)["kinetic_rotational"]
    e1 = energies(static, p, s1)["kinetic_rotational"]
    I = static.shape.inertia_per_mass() * float(p.density) * static.shape.volume

    def L_lab(s):
        R = np.asarray(quat.to_matrix(s.orientation[0]))
        return R @ (I * (R.T @ np.asarray(s.angular_velocity[0])))

    L0, L1 = L_lab(s0), L_lab(s1)
    phase = np.unwrap(np.arctan2(wb[:, 1], wb[:, 0]))
    t = np.arange(1, len(phase) + 1) * float(p.dt)
    rate = np.polyfit(t, phase, 1)[0]
    ref = (I[2] - I[0]) / I[0] * wb[0, 2]
    return {
        "energy_drift_rel": bound(abs(float(e1 / e0) - 1), 1e-4),
        "angular_momentum_drift_rel": bound(float(np.linalg.norm(L1 - L0) / np.linalg.norm(L0)), 1e-4),
        "precession_rate_rad_s": Metric(float(rate), float(ref), 0.01),
    }


def _tilted_gravity(theta: float, g: float = 9.81):
    return (g * math.sin(theta), 0.0, -g * math.cos(theta))


def _standing_cylinder(theta: float, mu: float, v_up: float, t_end: float, k_t: float = 260.0):
    """A 21-sphere cylinder standing on its end face on a floor whose gravity is tilted by θ about
    y (an incline), launched 'uphill' (−x) at ``v_up``. Returns (x(t) samples, dt)."""
    static = _static(CYL21, 1, box_walls(BOX, faces=("z-",)))
    p = make_params(dt=1e-5, friction_pw=mu, k_t=k_t, restitution=0.59, gravity=(0, 0, -9.81))
    dt = collision_time(p, static, 7, wall=True) / STEPS_PER_COLLISION
    p = p._replace(dt=FLOAT()(dt))
    # settle on the floor first (vertical gravity), then tilt
    s0 = init_state(static, p, [[0.1, 0.1, 0.005 + 1e-6]])  # just touching; settles in ~20 ms
    s1, _ = _runner(static, int(0.05 / dt), "none")(s0, p)
    p2 = p._replace(gravity=jnp.asarray(_tilted_gravity(theta), FLOAT()))
    s1 = s1._replace(velocity=s1.velocity.at[0, 0].set(-v_up))
    n = int(t_end / dt)
    s2, xs = _runner(static, n, "x0")(s1, p2)
    return np.asarray(xs, float), dt, float(s1.position[0, 0]), static, p2, s1


@case(
    "dem-static-friction",
    "dem",
    "cylinder on an incline (tilted gravity): sticks below atan μ (creep < 10 µm), slides above it "
    "with a = g(sin θ − μ cos θ) (2 %)",
)
def static_friction():
    mu = 0.34
    crit = math.degrees(math.atan(mu))
    out = {}
    xs, dt, x0, *_ = _standing_cylinder(math.radians(crit - 4.0), mu, 0.0, 0.2)
    out["stick_theta_minus4deg_drift_m"] = bound(float(np.max(np.abs(xs - x0))), 1e-5)
    th = math.radians(crit + 4.0)
    xs, dt, x0, *_ = _standing_cylinder(th, mu, 0.0, 0.2)
    t = (np.arange(len(xs)) + 1) * dt
    late = t > 0.05
    acc = 2 * np.polyfit(t[late], xs[late], 2)[0]
    out["slide_theta_plus4deg_acceleration_m_s2"] = Metric(float(acc), 9.81 * (math.sin(th) - mu * math.cos(th)), 0.02)
    return out


def stopping_height(mu, theta=0.17453292519943295, v_up=0.2, t_end=0.12):  # theta: 10°
    """Height gained by a cylinder (L = 3D, 3-sphere template, lying on its side with its axis up
    the incline) launched up an incline before friction stops it (θ < atan μ), as a differentiable
    function of μ (the rigid-block answer is v²/(2g(sin θ + μ cos θ)) sin θ). The long, lying body
    slides without rocking, so the stop is a smooth function of μ."""
    static = _static(LONG3, 1, box_walls(BOX, faces=("z-",)))
    base = make_params(dt=1e-5, gravity=(0, 0, -9.81), restitution=0.3)
    dt = collision_time(base, static, 3, wall=True) / STEPS_PER_COLLISION
    p = base._replace(dt=FLOAT()(dt))
    q = quat.from_axis_angle(jnp.array([0.0, 1.0, 0.0]), math.pi / 2)[None]
    s0 = init_state(static, p, [[0.1, 0.1, LONG3.diameter / 2 + 1e-6]], orientation=q)
    settled, _ = _runner(static, int(0.05 / dt), "none")(s0, p)
    run = _runner(static, int(t_end / dt), "none")

    def height(mu):
        pm = p._replace(friction_pw=jnp.asarray(mu, FLOAT()), gravity=jnp.asarray(_tilted_gravity(theta), FLOAT()))
        s = settled._replace(velocity=settled.velocity.at[0, 0].set(-v_up))
        s1, _ = run(s, pm)
        return -(s1.position[0, 0] - settled.position[0, 0]) * math.sin(theta)

    return height(mu), height


@case(
    "dem-gradients",
    "dem",
    "jax.grad vs central finite differences: d(rebound velocity)/de and d(rest height)/dμ (2 %), "
    "gradients finite through contact start and end; rest height vs the analytic stopping height",
)
def gradients():
    out = {}
    static = _static(SPHERE, 1, box_walls(BOX, faces=("z-",)))
    p = make_params(dt=1e-5, restitution=0.59, gravity=(0, 0, 0))
    tc = collision_time(p, static, 1, wall=True)
    p = p._replace(dt=FLOAT()(tc / STEPS_PER_COLLISION))
    run = _runner(static, 3 * STEPS_PER_COLLISION, "none")

    def rebound(e, z0=SPHERE.radii[0] + 0.25 * tc):
        s0 = init_state(static, p, [[0.1, 0.1, 0.0]], velocity=[[0, 0, -1.0]])
        s0 = s0._replace(position=s0.position.at[0, 2].set(z0))
        s1, _ = run(s0, p._replace(restitution=jnp.asarray(e, FLOAT())))
        return s1.velocity[0, 2]

    # both derivatives from one reverse pass (one backward compile: the compile, not the 192 steps, costs)
    g, gz = (float(v) for v in jax.grad(rebound, argnums=(0, 1))(0.59, SPHERE.radii[0] + 0.25 * tc))
    h = 0.02
    fd = float((rebound(0.59 + h) - rebound(0.59 - h)) / (2 * h))
    out["drebound_de_grad_vs_fd"] = Metric(g, fd, 0.02)
    out["drebound_dz0_finite"] = Metric(float(np.isfinite(gz)), 1.0, 0.0)

    mu, theta, v_up = 0.6, math.radians(10.0), 0.2
    h0, height = stopping_height(mu, theta, v_up)
    gm = float(jax.grad(height)(mu))
    hm = 0.02
    fdm = float((height(mu + hm) - height(mu - hm)) / (2 * hm))
    a = 9.81 * (math.sin(theta) + mu * math.cos(theta))
    h_ref = v_up**2 / (2 * a) * math.sin(theta)
    out["rest_height_m"] = Metric(float(h0), h_ref, 0.05)
    out["drest_height_dmu_grad_vs_fd"] = Metric(gm, fdm, 0.02)
    out["drest_height_dmu_vs_analytic"] = Metric(gm, -h_ref * 9.81 * math.cos(theta) / a, 0.05)
    return out


@case(
    "dem-energy-box",
    "dem",
    "undamped (e = 1), frictionless box of 16 clumps, no gravity: total energy conserved within 1 % "
    "over many collisions",
)
def energy_box():
    from ibmdem_jax.scene.build import build

    raw = {
        "domain": {
            "size": [0.06, 0.06, 0.06],
            "walls": ["x-", "x+", "y-", "y+", "z-", "z+"],
            "gravity": [0.0, 0.0, 0.0],
        },
        "particles": {"diameter": 0.01, "density": 900.0, "count": 16, "velocity_jitter": 0.5, "seed": 3},
        "contact": {"restitution": 1.0, "friction_pp": 0.0, "friction_pw": 0.0},
        "time": {"end": 0.5},
    }
    sc = build(raw)
    from ibmdem_jax.run.dem import advance

    e_of = jax.jit(lambda s: sum(energies(sc.static, sc.params, s).values()))
    s = sc.state
    e0 = float(e_of(s))
    worst, n_chunks = 0.0, 50
    steps = int(0.5 / float(sc.params.dt)) // n_chunks
    for _ in range(n_chunks):
        s = advance(sc.static, sc.params, s, steps)
        worst = max(worst, abs(float(e_of(s)) / e0 - 1))
    return {
        "energy_error_max_rel": bound(worst, 0.01),
        "sim_time_s": Metric(float(s.time), float(steps * n_chunks * sc.params.dt), 1e-3),
    }


@case(
    "dem-resting-bed",
    "dem",
    "a poured bed of 24 cylinders, once at rest (rms body speed < 30 µm/s, reached within 1.5 s), "
    "does not creep: max body displacement over the next 0.5 s < 5 µm",
)
def resting_bed():
    # "At rest" is a criterion, not a fixed time: when the pour settles is chaotic (round-off-level
    # changes to the DEM moved this bed's last collapse from before 0.6 s to 0.55 s, leaving a body
    # still rocking at 0.6 s: rms 3 mm/s). Creep would grow with the window; measured 2026-12-17 on
    # seeds 5 / 1 / 2: at rest at 1.20 / 0.95 / 0.50 s, max displacement 2.3 / 0.44 / 0.21 µm over the
    # next 0.5 s and 3.2 / 0.48 / 0.30 µm over the next 1 s (bounded rocking, no creep).
    from ibmdem_jax.dem.diagnostics import rms_velocity
    from ibmdem_jax.scene.build import build
    from ibmdem_jax.run.dem import advance

    raw = {
        "domain": {"size": [0.06, 0.02, 0.2]},
        "particles": {"diameter": 0.01, "density": 900.0, "count": 24, "velocity_jitter": 0.2, "seed": 5},
        "time": {"end": 2.0},
    }
    sc = build(raw)
    chunk = int(round(0.05 / float(sc.params.dt)))
    s, t_rest = sc.state, None
    for k in range(1, 31):  # up to 1.5 s
        s = advance(sc.static, sc.params, s, chunk)
        if float(rms_velocity(s.velocity)) < 3e-5:
            t_rest = k * chunk * float(sc.params.dt)
            break
    if t_rest is None:
        return {"rest_time_s": bound(float("inf"), 1.5)}
    x0 = np.asarray(s.position)
    for _ in range(10):
        s = advance(sc.static, sc.params, s, chunk)
    drift = float(np.max(np.linalg.norm(np.asarray(s.position) - x0, axis=1)))
    return {"rest_time_s": bound(t_rest, 1.5), "max_drift_over_0.5s_at_rest_m": bound(drift, 5e-6)}


@case(
    "dem-extreme",
    "dem",
    "stiff (k_n × 1000, automatic Δt), e = 0.01, e = 1 and 10 m/s impacts stay accurate; a 10 m/s "
    "impact too deep for k_n is reported as an error",
)
def extreme():
    from ..errors import SimulationError
    from ibmdem_jax.run.dem import advance

    out = {}
    wall = box_walls(BOX, faces=("z-",))
    static = _static(SPHERE, 1, wall)
    for label, e, k, v0 in (
        ("stiff_kn_x1000", 0.59, 810e3, 1.0),
        ("e0.01", 0.01, 810.0, 1.0),
        ("e1", 1.0, 810.0, 1.0),
        ("v10_stiff", 0.59, 810e3, 10.0),
    ):
        e_m, _, _ = _impact_batch(static, (e,), "wall", v0=v0, k_n=k)
        tol, rel = (0.002, False) if e < 0.05 else (0.005, True)
        out[f"{label}_restitution"] = Metric(float(e_m[0]), e, tol, relative=rel)
    p = make_params(dt=1e-5, gravity=(0, 0, 0))
    p = p._replace(dt=FLOAT()(collision_time(p, static, 1, wall=True) / STEPS_PER_COLLISION))
    s0 = init_state(static, p, [[0.1, 0.1, 0.0052]], velocity=[[0, 0, -10.0]])
    try:
        advance(static, p, s0, 3 * STEPS_PER_COLLISION)
        flagged = 0.0
    except SimulationError as exc:
        flagged = float("overlap" in str(exc))
    out["v10_soft_overlap_error_raised"] = Metric(flagged, 1.0, 0.0)
    return out


@case(
    "dem-integrator-order",
    "dem",
    "second-order convergence (fitted slope 2 ± 0.2): free asymmetric rigid body orientation and a "
    "damped sphere oscillating on a wall",
)
def integrator_order():
    out = {}
    # torque-free asymmetric body: orientation error at T vs a fine reference
    shape = make_shape("cylinder", 0.01, 0.03, "3-sphere")  # I_x = I_y ≠ I_z; make it asymmetric via ω
    static = _static(shape, 1)
    T = 0.2
    q0 = quat.from_axis_angle(jnp.array([0.0, 1.0, 0.0]), 0.4)[None]

    def final_q(n):
        p = make_params(dt=T / n, gravity=(0, 0, 0))
        s0 = init_state(static, p, [[0.1, 0.1, 0.1]], orientation=q0, angular_velocity=[[20.0, 5.0, 60.0]])
        s1, _ = _runner(static, n, "none")(s0, p)
        return np.asarray(s1.orientation[0], float)

    with jax.enable_x64(True):
        ref = final_q(8192)
        ns = np.array([64, 128, 256])
        errs = [min(np.linalg.norm(final_q(n) - ref), np.linalg.norm(final_q(n) + ref)) for n in ns]
    slope = -np.polyfit(np.log(ns), np.log(errs), 1)[0]
    out["free_body_orientation_slope"] = Metric(float(slope), 2.0, 0.2, relative=False)

    # sphere resting on a wall, released from a compressed state: stays in contact, damped oscillator
    wstatic = _static(SPHERE, 1, box_walls(BOX, faces=("z-",)))
    k, e = 810.0, 0.7
    m = 900.0 * SPHERE.volume
    g = float(damping_ratio(e))
    w0 = math.sqrt(k / m)
    T2 = 2 * math.pi / w0 * 1.5
    A = 0.2 * m * 9.81 / k

    def final_z(n):
        p = make_params(dt=T2 / n, k_n=k, restitution=e)
        z_eq = SPHERE.radii[0] - m * 9.81 / k
        s0 = init_state(wstatic, p, [[0.1, 0.1, z_eq - A]])
        s1, _ = _runner(wstatic, n, "none")(s0, p)
        return float(s1.position[0, 2]) - z_eq

    wd = w0 * math.sqrt(1 - g * g)
    exact = -A * math.exp(-g * w0 * T2) * (math.cos(wd * T2) + g * w0 / wd * math.sin(wd * T2))
    with jax.enable_x64(True):
        ns = np.array([60, 120, 240])
        errs = [abs(final_z(n) - exact) for n in ns]
    slope = -np.polyfit(np.log(ns), np.log(errs), 1)[0]
    out["damped_oscillator_slope"] = Metric(float(slope), 2.0, 0.2, relative=False)
    return out
