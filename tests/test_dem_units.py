"""Unit tests of the DEM building blocks: geometry, mass properties, pair bookkeeping, sweeps."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ibmdem_jax.dem import quaternion as quat
from ibmdem_jax.dem.model import DemStatic, collision_time, critical_time_step, init_state, make_params
from ibmdem_jax.dem import neighbours as NB
from ibmdem_jax.dem.neighbours import build_lists, first_true, prefix_sum, remap_history, wall_candidates
from ibmdem_jax.dem.shapes import make_shape
from ibmdem_jax.dem.vec3 import V3
from ibmdem_jax.dem.walls import box_walls
from ibmdem_jax.validation.dem import BOX, SPHERE, _impact_batch, _runner, _static


def test_seed_cylinder_mass_and_inertia():
    s = make_shape("cylinder", 0.010, 0.010, "21-sphere")
    m = 900.0 * s.volume
    assert m == pytest.approx(7.069e-4, rel=1e-3)  # DESIGN derived number
    assert s.volume == pytest.approx(7.854e-7, rel=1e-3)
    i = s.inertia_per_mass() * m
    assert i[2] == pytest.approx(m * 0.01**2 / 8, rel=1e-12)
    assert i[0] == pytest.approx(m * (3 * 0.01**2 / 4 + 0.01**2) / 12, rel=1e-12)
    assert i[0] / i[2] == pytest.approx(1.1667, rel=1e-4)  # VALIDATION.md symmetric top


def test_21_sphere_clump_touches_cylinder_surface():
    s = make_shape("cylinder", 0.010, 0.010, "21-sphere")
    off, r = np.asarray(s.offsets), np.asarray(s.radii)
    assert s.n_spheres == 21 and np.allclose(r, 0.010 / 6)
    radial = np.hypot(off[:, 0], off[:, 1]) + r
    assert radial.max() == pytest.approx(0.005, abs=1e-12)  # outer radius
    assert (off[:, 2] + r).max() == pytest.approx(0.005, abs=1e-12)  # end faces
    assert (off[:, 2] - r).min() == pytest.approx(-0.005, abs=1e-12)
    assert np.all(radial <= 0.005 + 1e-12)  # nothing sticks out
    assert s.n_parallel == 7  # a flat face: 7 spheres at once
    np.testing.assert_allclose(off.mean(0), 0.0, atol=1e-15)  # centre of mass at the origin


@pytest.mark.parametrize("template,n", [("2-sphere", 2), ("3-sphere", 3)])
def test_long_cylinder_templates(template, n):
    s = make_shape("cylinder", 0.010, 0.030, template)
    off = np.asarray(s.offsets)
    assert s.n_spheres == n and np.allclose(s.radii, 0.005)
    assert (off[:, 2] + 0.005).max() == pytest.approx(0.015)
    assert s.n_parallel == n


def test_template_errors():
    with pytest.raises(ValueError, match="length == diameter"):
        make_shape("cylinder", 0.01, 0.02, "21-sphere")
    with pytest.raises(ValueError, match="template must be one of"):
        make_shape("cylinder", 0.01, 0.01, "7-sphere")


def test_quaternion_rotation_matches_axis_angle():
    q = quat.from_axis_angle(jnp.array([0.0, 0.0, 1.0]), math.pi / 2)
    np.testing.assert_allclose(quat.rotate(q, jnp.array([1.0, 0, 0])), [0, 1, 0], atol=1e-6)
    a, b = quat.about_axis(0, 0.3), quat.about_axis(1, -0.7)
    np.testing.assert_allclose(quat.to_matrix(quat.multiply(a, b)), quat.to_matrix(a) @ quat.to_matrix(b), atol=1e-6)


def test_isotropic_rotation_is_the_exact_flow_and_smooth_at_rest():
    """A body with equal principal moments (a sphere) turns exactly about its constant ω
    (``isotropic_turn``, lab frame): the DLM splitting converges to it as its step shrinks (second
    order), and the gradient through ω = 0 is finite (the sin φ / φ form)."""
    from ibmdem_jax.dem import rigid_body

    rng = np.random.default_rng(2)
    q0 = jnp.asarray(quat.normalize(jnp.asarray(rng.normal(size=(5, 4)))))
    L = jnp.asarray(rng.normal(size=(5, 3)))  # body frame
    inertia = jnp.full((5, 3), 0.7)
    h = 0.3
    omega_lab = quat.mat_vec(quat.to_matrix(q0), L / inertia)
    exact = rigid_body.isotropic_turn(q0, omega_lab, h)
    errs = []
    for n in (8, 16):
        q, Lb = q0, L
        for _ in range(n):
            q, Lb = rigid_body.free_rotation(q, Lb, inertia, h / n)
        errs.append(float(jnp.max(jnp.abs(q - exact))))
    assert errs[1] < 1e-3 and 3.0 < errs[0] / errs[1] < 5.0
    g = jax.grad(lambda s: jnp.sum(rigid_body.isotropic_turn(q0, s * omega_lab, h) ** 2 * q0))(0.0)
    assert np.isfinite(float(g))


def test_collision_time_matches_design_numbers():
    st_pair = DemStatic(shape=make_shape("cylinder", 0.01, 0.01), n_bodies=2, domain=BOX, walls=())
    p = make_params(dt=1e-5)
    assert collision_time(p, st_pair, 1) == pytest.approx(2.10e-3, rel=0.01)
    assert collision_time(p, st_pair, 1, wall=True) == pytest.approx(2.98e-3, rel=0.01)
    dt, tc = critical_time_step(p, st_pair, 20)
    assert tc == pytest.approx(2.10e-3 / math.sqrt(7), rel=0.01)  # flat face: 7 springs
    assert dt == pytest.approx(min(collision_time(p, st_pair, 1) / 20, tc / 8))


def test_remap_history_keeps_values_of_surviving_pairs():
    n = 50
    old = jnp.array([[1, 3, 7, n, n], [2, 9, 8, n, n]])
    vals = V3(jnp.array([1.0, 2.0, 3.0, 0, 0]), jnp.array([4.0, 5, 6, 0, 0]), jnp.zeros(5))
    new = jnp.array([[7, 1, 4, n, n, n, n], [8, 2, 5, n, n, n, n]])  # reordered, one new, larger
    out = remap_history(old, vals, new, n)
    np.testing.assert_array_equal(out.x, [3.0, 1.0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(out.y, [6.0, 4.0, 0, 0, 0, 0, 0])


def test_wall_candidates_compaction():
    gap = jnp.array([[-1.0, 2.0, -0.5, 3.0], [1.0, -2.0, 0.5, -3.0]])  # (W=2, NS=4)
    idx, over = wall_candidates(gap, 6)
    pairs = {(int(s), int(w)) for s, w in idx.T if s < 4}
    assert pairs == {(0, 0), (2, 0), (1, 1), (3, 1)} and not bool(over)
    _, over = wall_candidates(gap, 3)
    assert bool(over)


@pytest.mark.parametrize("n", [1, 63, 64, 65, 4095, 4097, 300_001])
def test_prefix_sum_is_exact_cumsum(n):
    """The blocked matmul prefix sum (recursive over block totals) equals numpy's cumsum exactly,
    across one block, one level and two levels of recursion."""
    x = np.random.default_rng(n).integers(0, 3, (2, n)).astype(np.int32)
    np.testing.assert_array_equal(np.asarray(prefix_sum(jnp.asarray(x))), np.cumsum(x, axis=1))


def test_first_true_lists_the_true_entries_in_order():
    flags = np.random.default_rng(1).random((70_000, 1)) < 0.01  # stage 1's shape: (pairs, 1)
    row, _, valid, count = first_true(jnp.asarray(flags), 800)
    want = np.nonzero(flags[:, 0])[0]
    assert int(count) == len(want) and len(want) <= 800
    np.testing.assert_array_equal(np.asarray(row)[np.asarray(valid)], want)


def test_build_lists_equals_brute_force_at_400_bodies():
    """The two-stage Verlet list of 400 cylinders (80 k body pairs: the blocked prefix sum recurses)
    holds exactly the inter-body sphere pairs within r_a + r_b + skin, and the sphere–wall slots
    exactly the spheres within r + skin of a wall."""
    shape = make_shape("cylinder", 0.01, 0.01)
    off, r = np.asarray(shape.offsets), np.asarray(shape.radii)
    S, N, skin = len(r), 400, 0.002
    rng = np.random.default_rng(3)
    ix = np.arange(N)
    pos = np.stack([0.007 + 0.0115 * (ix % 20), np.full(N, 0.01), 0.007 + 0.0115 * (ix // 20)], 1)
    pos = pos + rng.normal(0.0, 0.0006, pos.shape)
    xs = (pos[:, None, :] + off[None]).reshape(-1, 3)
    walls = box_walls((0.245, 0.02, 0.245))
    b = build_lists(
        jnp.asarray(pos),
        V3(*(jnp.asarray(xs[:, c]) for c in range(3))),
        shape.radii,
        shape.bounding_radius,
        skin,
        walls,
        (4 * N, 4 * N * S, N * S),
    )
    NS = N * S
    got = {tuple(p) for p in np.asarray(b.pair_idx).T if p[0] < NS}
    d = np.linalg.norm(xs[:, None] - xs[None], axis=-1)
    rs = np.tile(r, N)
    body = np.arange(NS) // S
    ok = (d < rs[:, None] + rs[None] + skin) & (body[:, None] < body[None])
    want = {tuple(p) for p in np.argwhere(ok)}
    assert len(want) > 1000 and got == want and int(b.needed[1]) == len(want)
    gap = np.stack([sum((xs[:, k] - w.point[k]) * w.normal[k] for k in range(3) if w.normal[k]) for w in walls], 1)
    want_w = {tuple(p) for p in np.argwhere(gap - rs[:, None] - skin < 0)}
    got_w = {tuple(p) for p in np.asarray(b.wall_idx).T if p[0] < NS}
    assert got_w == want_w


@pytest.mark.parametrize("period", [(0.0, 0.0, 0.0), (0.0, 0.008, 0.0)])
def test_cell_list_stage_1_equals_the_dense_pass(period):
    """The O(N) broad phase (cells over the body centres) lists exactly the dense pass's body pairs,
    in its order, and so the same sphere pairs and counts: 1,500 spheres of 2 mm in a 60 x 8 x 60
    mm box, some centres outside it (clamped into the edge cells), with and without a periodic axis
    (3 cells across it: its neighbours wrap)."""
    shape = make_shape("sphere", 0.002, 0.002, "1-sphere")
    N, skin = 1500, 0.0005
    rng = np.random.default_rng(7)
    box = (0.06, 0.008, 0.06)
    pos = rng.uniform(-0.003, 1.0, (N, 3)) * np.asarray(box)
    if period[1]:
        pos[:, 1] = rng.uniform(-0.03, 0.05, N)  # any image: the cell index wraps
    xs = V3(*(jnp.asarray(pos[:, c]) for c in range(3)))
    reach = 2 * shape.bounding_radius + skin
    grid = NB.cell_grid(box, period, reach, N, shape.volume)
    assert grid.n[1] == 3 and grid.capacity >= 10
    args = (jnp.asarray(pos), xs, shape.radii, shape.bounding_radius, skin, (), (4 * N, 4 * N, 1), period)
    dense, cells = build_lists(*args), build_lists(*args, grid=grid)
    assert int(dense.needed[0]) > 300 and not bool(cells.cell_overflow)
    for a, b in zip(dense[:-1], cells[:-1]):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    piled = build_lists(
        jnp.zeros((N, 3)) + 0.01, xs, shape.radii, shape.bounding_radius, skin, (), (8, 8, 1), grid=grid
    )
    assert bool(piled.cell_overflow)  # every centre in one cell: flagged, not silently truncated


def test_wide_pair_keys_carry_history_like_one_key():
    """Above 65,535 spheres a pair key is two uint32 words (body, then sphere pair) compared
    lexicographically: the spring history lands where a single 64-bit key would put it."""
    rng = np.random.default_rng(5)
    k_old = np.unique(rng.integers(0, 2**40, 3000, dtype=np.int64))
    k_new = np.sort(np.concatenate([rng.choice(k_old, 1500), rng.integers(0, 2**40, 500, dtype=np.int64)]))
    split = lambda k: (jnp.asarray((k >> 32).astype(np.uint32)), jnp.asarray((k & 0xFFFFFFFF).astype(np.uint32)))
    vals = rng.standard_normal(k_old.size).astype(np.float32)
    got = NB.remap_sorted(split(k_old), jnp.asarray(vals), split(k_new))
    pos = np.clip(np.searchsorted(k_old, k_new), 0, k_old.size - 1)
    want = np.where(k_old[pos] == k_new, vals[pos], 0.0)
    np.testing.assert_array_equal(np.asarray(got), want)
    assert NB.wide_keys(3200, 21) and not NB.wide_keys(3000, 21)
    hi, lo = NB.pair_keys(jnp.asarray([[5 * 21 + 2, 3200 * 21], [9 * 21 + 20, 0]]), 3200, 21)
    assert (int(hi[0]), int(lo[0])) == (5, (9 * 21 + 2) * 21 + 20) and int(hi[1]) == 0xFFFFFFFF


@pytest.fixture(scope="module")
def wall_static():
    return _static(SPHERE, 1, box_walls(BOX, faces=("z-",)))


def test_vmap_over_restitution_and_friction_equals_loop(wall_static):
    """A sweep over (e, μ) as one vmap gives the loop's answers and compiles once."""
    traces = []
    run = _runner(wall_static, 200, "none")
    base = make_params(dt=5e-5, gravity=(0, 0, 0))

    def final_v(e, mu):
        traces.append(1)
        p = base._replace(restitution=e, friction_pw=mu)
        s0 = init_state(wall_static, base, [[0.1, 0.1, 0.0055]], velocity=[[0.6, 0, -1.0]])
        return run(s0, p)[0].velocity[0]

    es = jnp.array([0.2, 0.5, 0.8, 0.9])
    mus = jnp.array([0.1, 0.3, 0.5, 0.7])
    batched = jax.jit(jax.vmap(final_v))(es, mus)
    n_traces = len(traces)
    jax.jit(jax.vmap(final_v))(es * 0.99, mus)  # same shapes: no new trace of the sweep
    looped = np.stack([np.asarray(final_v(e, m)) for e, m in zip(es, mus)])
    np.testing.assert_allclose(np.asarray(batched), looped, rtol=1e-5, atol=1e-7)
    assert n_traces == 1


def test_restitution_converges_second_order(wall_static):
    """Error of e against Δt: refining the step 2x cuts the error ~4x."""
    from ibmdem_jax.validation import dem as V

    errs = []
    for spc in (16, 32):
        old = V.STEPS_PER_COLLISION
        V.STEPS_PER_COLLISION = spc
        try:
            e_m, _, _ = _impact_batch(wall_static, (0.59,), "wall")
        finally:
            V.STEPS_PER_COLLISION = old
        errs.append(abs(e_m[0] / 0.59 - 1))
    assert 3.0 < errs[0] / errs[1] < 5.5
