"""``ibmdem calibrate``: config validation, the transforms, the Gauss-Newton optax step, and a tiny
end-to-end twin calibration through the CLI."""

import json

import jax.numpy as jnp
import numpy as np
import optax
import pytest

from ibmdem_jax.inverse import calibration as C
from ibmdem_jax import cli
from ibmdem_jax.errors import SceneError

SCENE = (
    "[domain]\nsize = [0.06, 0.02, 0.12]\n[particles]\ndiameter = 0.01\ndensity = 900.0\ncount = 12\n"
    "velocity_jitter = 0.3\nseed = 2\n[time]\nend = 0.05\n"
)
CONFIG = """
[calibration]
parameters = ["contact.friction_pw"]
start = {"contact.friction_pw" = 0.6}
bounds = {"contact.friction_pw" = [0.05, 1.5]}
seeds = 2
horizon = 0.05
estimator = "ESTIMATOR"
window = 100
gradient_seeds = 1
iterations = 2
baselines = false

[[targets]]
scene = "pour.toml"
observable = "bed_height"
weight = 1.0

[twin]
truth = {"contact.friction_pw" = 0.34}
seeds = 2
"""


def _write(tmp_path, text=CONFIG, estimator="windowed"):
    (tmp_path / "pour.toml").write_text(SCENE)
    p = tmp_path / "cal.toml"
    p.write_text(text.replace("ESTIMATOR", estimator))
    return p


@pytest.mark.parametrize(
    "edit,msg",
    [
        (("seeds = 2", "seeds = 0"), r"calibration.seeds: 0 is outside the allowed range"),
        (
            ("parameters = [\"contact.friction_pw\"]", "parameters = [\"fluid.cells_per_diameter\"]"),
            "cannot be calibrated",
        ),
        (("window = 100", "windows = 100"), "unknown key calibration.windows"),
        (
            ("observable = \"bed_height\"", "observable = \"height\""),
            r"targets\[0\].observable: 'height' is not allowed",
        ),
        (("scene = \"pour.toml\"", "scene = \"nope.toml\""), r"targets\[0\].scene: file not found"),
        (("start = {\"contact.friction_pw\" = 0.6}", "start = {\"contact.friction_pw\" = 2.5}"), "outside its bounds"),
        (
            ("bounds = {\"contact.friction_pw\" = [0.05, 1.5]}", "bounds = {\"contact.friction_pw\" = [1.5, 0.05]}"),
            "lo < hi",
        ),
        (("[twin]", "[twins]"), r"unknown section \[twins\]"),
        (("estimator = \"ESTIMATOR\"", "estimator = \"spsa\""), "calibration.estimator: 'spsa' is not allowed"),
    ],
)
def test_bad_configs_name_the_key(tmp_path, edit, msg):
    p = _write(tmp_path, CONFIG.replace(*edit))
    with pytest.raises(SceneError, match=msg):
        C.load_config(p)


def test_a_target_without_value_or_twin_is_refused_and_target_flags(tmp_path):
    text = CONFIG.split("[twin]")[0]
    with pytest.raises(SceneError, match="have no value"):
        C.load_config(_write(tmp_path, text))
    cfg = C.load_config(_write(tmp_path, text), ["bed_height_mm=48.6"])
    assert cfg.targets[0]["value"] == pytest.approx(0.0486)
    with pytest.raises(SceneError, match="no target of that name"):
        C.load_config(_write(tmp_path, text), ["height=1"])


def test_transform_round_trip_and_derivative(tmp_path):
    cfg = C.load_config(_write(tmp_path))
    p = {"contact.friction_pw": 0.34}
    u = C.to_u(p, cfg)
    assert C.from_u(u, cfg)["contact.friction_pw"] == pytest.approx(0.34)
    h = 1e-6
    fd = (C.from_u(u + h, cfg)["contact.friction_pw"] - C.from_u(u - h, cfg)["contact.friction_pw"]) / (2 * h)
    assert C.dp_du(u, cfg)[0] == pytest.approx(fd, rel=1e-6)


def test_gauss_newton_step_solves_a_linear_least_squares_problem():
    """r(u) = J u - b: one undamped Gauss-Newton step from anywhere lands on the least-squares
    solution (the optax transformation gets Jᵀr and JᵀJ)."""
    J = jnp.asarray([[2.0, 1.0], [0.5, 3.0], [1.0, -1.0]])
    b = jnp.asarray([1.0, 2.0, 0.5])
    opt = C.optimiser({"optimizer": "gauss-newton", "damping": 0.0, "max_step": 100.0, "learning_rate": 1.0})
    u = jnp.asarray([5.0, -3.0])
    st = opt.init(u)
    r = J @ u - b
    upd, st = opt.update(J.T @ r, st, u, gauss_newton_matrix=J.T @ J)
    u = optax.apply_updates(u, upd)
    np.testing.assert_allclose(u, np.linalg.lstsq(np.asarray(J), np.asarray(b), rcond=None)[0], rtol=1e-5)


def test_noise_floor_is_the_loss_expected_at_the_truth():
    """Σ w (σ_target² + σ_eval²)/y²: with 16 replicas of the twin pour (1.0 % and 0.58 % standard
    errors on both sides) 2.7e-4 (docs/calibration.md); a measured target contributes only σ_eval.
    Checked against sampled losses at the truth: residuals drawn with those errors average to it."""
    from types import SimpleNamespace
    from ibmdem_jax.inverse.calibration import noise_floor

    targets = [
        {"name": "a", "value": 46.904e-3, "weight": 1.0, "twin_stderr": 0.469e-3},
        {"name": "b", "value": 38.014e-3, "weight": 2.0},
    ]
    row = {"stderr": {"a": 0.469e-3, "b": 0.221e-3}}
    floor = noise_floor(SimpleNamespace(targets=targets), row)
    rng = np.random.default_rng(0)
    ra = (rng.normal(0, 0.469e-3, 200000) - rng.normal(0, 0.469e-3, 200000)) / 46.904e-3
    rb = np.sqrt(2.0) * rng.normal(0, 0.221e-3, 200000) / 38.014e-3
    assert floor == pytest.approx(np.mean(ra**2 + rb**2), rel=0.01)


def test_tiny_twin_calibration_end_to_end(tmp_path, capsys):
    """Two windowed-gradient iterations of a 12-body pour: the trajectory file, the plot and the
    JSON line; the first step moves mu_pw from 0.6 towards the truth 0.34."""
    p = _write(tmp_path)
    out = tmp_path / "cal.h5"
    assert cli.main(["calibrate", str(p), "--out", str(out), "--quiet"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(res) >= {"recovered", "loss", "simulations", "baseline_simulations", "wall_s", "noise_floor_loss"}
    assert 0.05 < res["recovered"]["contact.friction_pw"] < 1.5 and res["simulations"] > 0
    assert res["uncertainty"]["contact.friction_pw"] > 0  # the sampling 1σ from the last Jacobian
    assert out.is_file() and out.with_suffix(".png").is_file()
    import h5py

    with h5py.File(out) as f:
        mu = f["parameters/contact.friction_pw"][:]
        assert len(mu) >= 2 and mu[0] == pytest.approx(0.6)
        assert abs(mu[1] - 0.34) < abs(mu[0] - 0.34)


BED = (
    "[domain]\nsize = [0.05, 0.02, 0.08]\n[particles]\ndiameter = 0.01\ndensity = 900.0\ncount = 10\nseed = 1\n"
    "[time]\nend = 0.0012\n[fluid]\ncells_per_diameter = 5\n[boundary]\ninlet_velocity = 2.8\n"
    "[output]\ninterval = 0.0003\npressure_tap_height = 0.05\nfields_every = 0\n"
)
BED_CONFIG = """
[calibration]
parameters = ["contact.restitution"]
start = {"contact.restitution" = 0.8}
seeds = 2
estimator = "windowed"
iterations = 1
fd_step = 0.1
tolerance = 0.0

[[targets]]
scene = "bed.toml"
observable = "OBS"
horizon = 0.0012
average_from = 0.0006

[twin]
truth = {"contact.restitution" = 0.59}
seeds = 2
"""


@pytest.mark.parametrize(
    "edit,msg",
    [
        (("OBS", "surface_height"), "targets[0].observable: 'surface_height' is not defined for a fluidized-bed"),
        (("average_from = 0.0006", "average_from = 0.002"), "targets[0].average_from: 0.002 s must be below"),
    ],
)
def test_bad_bed_targets_name_the_key(tmp_path, edit, msg):
    (tmp_path / "bed.toml").write_text(BED)
    p = tmp_path / "cal.toml"
    p.write_text(
        BED_CONFIG.replace("OBS", "bed_height").replace(*edit) if edit[0] != "OBS" else BED_CONFIG.replace(*edit)
    )
    with pytest.raises(SceneError) as e:
        C.load_config(p)
    assert msg in str(e.value)


def test_pour_target_refuses_average_from(tmp_path):
    p = _write(tmp_path, CONFIG.replace('observable = "bed_height"', 'observable = "bed_height"\naverage_from = 0.01'))
    with pytest.raises(SceneError, match=r"targets\[0\].average_from: only for fluidized-bed"):
        C.load_config(p)


def test_bed_target_equals_the_sweep_ensemble_and_calibrates(tmp_path, capsys):
    """A fluidized-bed target: its replicas' time means equal those of `ibmdem run --seeds` (the same
    replica recipe and window, to float round-off), and one finite-difference iteration runs end to end."""
    from ibmdem_jax.report import sweep as sweep_report

    (tmp_path / "bed.toml").write_text(BED)
    cfg_path = tmp_path / "cal.toml"
    cfg_path.write_text(BED_CONFIG.replace("OBS", "bed_height"))
    cfg = C.load_config(cfg_path)
    ev = C.make_evaluator(cfg, cfg.targets[0], 2)
    obs = ev.observations({"contact.restitution": 0.59}, ["bed_height", "pressure_drop_std", "mean_abs_omega"])
    run_file = tmp_path / "ens.h5"
    assert (
        cli.main(
            [
                "run",
                str(tmp_path / "bed.toml"),
                "--seeds",
                "2",
                "--set",
                "contact.restitution=0.59",
                "--out",
                str(run_file),
                "--quiet",
            ]
        )
        == 0
    )
    ref = sweep_report.member_observables(run_file, 0.0006)
    assert np.allclose(obs["bed_height"], ref["bed_height_mean"], rtol=1e-6, atol=0)
    assert np.allclose(obs["pressure_drop_std"], ref["dp_std"], rtol=1e-5, atol=1e-6)
    assert np.allclose(obs["mean_abs_omega"], ref["mean_abs_omega"], rtol=1e-5, atol=1e-7)
    assert np.all(obs["mean_abs_omega"] > 0)
    assert obs["bed_height"][0] != obs["bed_height"][1]  # replica 1 is jittered
    capsys.readouterr()
    # two finite-difference iterations straight through the CLI
    cfg_path.write_text(BED_CONFIG.replace("OBS", "bed_height").replace("iterations = 1", "iterations = 2"))
    out = tmp_path / "cal.h5"
    assert cli.main(["calibrate", str(cfg_path), "--out", str(out), "--quiet"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert 0.05 < res["recovered"]["contact.restitution"] < 0.99 and res["iterations"] == 2
    # per iteration: its ensemble (2) + the two finite-difference ensembles (4); the last one's 2
    assert res["simulations"] == 14
    # a run stopped after iteration 0 (its file as written then) and resumed equals the straight run
    import h5py

    cut = tmp_path / "cut.h5"
    cut.write_bytes(out.read_bytes())
    with h5py.File(cut, "r+") as f:
        f.attrs["trajectory"] = json.dumps(json.loads(f.attrs["trajectory"])[:1])
        f.attrs["evaluations"] = json.dumps([e for e in json.loads(f.attrs["evaluations"]) if e["iteration"] < 1])
    assert cli.main(["calibrate", str(cfg_path), "--out", str(cut), "--resume", "--quiet"]) == 0
    res2 = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res2["simulations"] == res["simulations"]
    with h5py.File(out) as a, h5py.File(cut) as b:
        assert np.allclose(a["parameters/contact.restitution"][:], b["parameters/contact.restitution"][:], rtol=1e-6)
        assert np.allclose(a["loss"][:], b["loss"][:], rtol=1e-5)
    # a run stopped inside iteration 1, after its centre and one finite-difference ensemble: those two
    # are read back from the file, the other two ensembles are simulated, and the result is the same
    mid = tmp_path / "mid.h5"
    mid.write_bytes(out.read_bytes())
    with h5py.File(mid, "r+") as f:
        f.attrs["trajectory"] = json.dumps(json.loads(f.attrs["trajectory"])[:1])
        ev = json.loads(f.attrs["evaluations"])
        assert [e["iteration"] for e in ev] == [-1, 0, 0, 0, 1, 1, 1, 2]  # -1: the twin targets' wall time
        f.attrs["evaluations"] = json.dumps(ev[:6])
    assert cli.main(["calibrate", str(cfg_path), "--out", str(mid), "--resume", "--quiet"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert sum("from the interrupted run's file" in x for x in lines) == 2
    res3 = json.loads(lines[-1])
    assert res3["simulations"] == res["simulations"]
    assert abs(res3["wall_s_total"] - res["wall_s_total"]) < 0.5 * res["wall_s_total"]
    with h5py.File(out) as a, h5py.File(mid) as b:
        assert np.allclose(a["parameters/contact.restitution"][:], b["parameters/contact.restitution"][:], rtol=1e-6)
        assert np.allclose(a["loss"][:], b["loss"][:], rtol=1e-5)
        assert len(json.loads(b.attrs["evaluations"])) == 8


def test_restitution_from_a_pour_with_the_windowed_estimator_warns(tmp_path):
    """The windowed estimator's e-slope of a pour was measured with the wrong sign (docs/calibration.md):
    calibrating e from a pour with it warns; with finite differences it does not."""
    text = CONFIG.replace('parameters = ["contact.friction_pw"]', 'parameters = ["contact.restitution"]')
    text = text.replace('start = {"contact.friction_pw" = 0.6}', 'start = {"contact.restitution" = 0.8}')
    text = text.replace('bounds = {"contact.friction_pw" = [0.05, 1.5]}', "")
    with pytest.warns(UserWarning, match="wrong sign"):
        C.load_config(_write(tmp_path, text, "windowed"))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        C.load_config(_write(tmp_path, text, "fd"))


def test_parameter_uncertainty_is_the_spread_of_redrawn_least_squares_solutions():
    """A linear twin: means m(p) = y0 + A (p - p0), targets drawn at p0 with their twin errors,
    evaluations with theirs. Redrawing both and solving r(p) = 0 scatters p with the covariance
    parameter_uncertainty predicts (1σ to 3 %, the correlation to 0.02), from a Jacobian stored in
    u as run() stores it. A non-symmetric, ill-conditioned A (the bed twin's shape) so that a
    transposed or inverted formula fails."""
    from types import SimpleNamespace

    names = ["contact.restitution", "contact.friction_pp"]
    cfg = SimpleNamespace(
        names=names,
        bounds={names[0]: (0.1, 0.95), names[1]: (0.05, 1.5)},
        targets=[
            {"name": "w", "value": 10.7, "weight": 1.0, "twin_stderr": 0.21},
            {"name": "h", "value": 47.1e-3, "weight": 2.0, "twin_stderr": 0.53e-3},
        ],
    )
    p0 = {names[0]: 0.59, names[1]: 0.64}
    A = np.asarray([[6.75, -11.0], [-10.0e-3, 10.8e-3]])  # d mean / d p (rad/s, m per unit)
    se = {"w": 0.3, "h": 0.37e-3}
    scale = np.asarray([np.sqrt(t["weight"]) / t["value"] for t in cfg.targets])
    u0 = C.to_u(p0, cfg)
    jac_u = (A * scale[:, None]) * C.dp_du(u0, cfg)[None, :]
    row = {"params": p0, "stderr": se, "iteration": 3, "jacobian_u": jac_u.tolist()}
    unc = C.parameter_uncertainty(cfg, row, row)
    rng = np.random.default_rng(1)
    n = 100000
    y = np.asarray([10.7, 47.1e-3])[:, None]
    targets = y + np.asarray([0.21, 0.53e-3])[:, None] * rng.normal(size=(2, n))
    evals = y + np.asarray([0.3, 0.37e-3])[:, None] * rng.normal(size=(2, n))
    dp = np.linalg.solve(A, targets - evals)  # where r = 0 for each redraw
    np.testing.assert_allclose([unc["sigma"][k] for k in names], dp.std(axis=1), rtol=0.03)
    assert unc["correlation"][0][1] == pytest.approx(np.corrcoef(dp)[0, 1], abs=0.02)
    assert unc["relative"][names[0]] == pytest.approx(unc["sigma"][names[0]] / 0.59)


def test_a_config_from_python_equals_the_file():
    """``config_from_dict`` (calibration from Python objects) validates exactly as the file does."""
    import pathlib
    import tomllib

    path = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "calibrate_twin_pour.toml"
    raw = tomllib.loads(path.read_text())
    assert C.config_from_dict(raw, path.parent) == C.load_config(path)
    raw["calibration"]["seeds"] = 0
    with pytest.raises(SceneError, match="calibration.seeds"):
        C.config_from_dict(raw, path.parent)
