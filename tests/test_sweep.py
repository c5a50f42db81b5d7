"""Sweeps: [sweep] validation, members against single runs, frozen failing members, resume, sharding,
the member axis of the run file and its plot."""

import copy
import json
import os
import pathlib
import subprocess
import sys

import h5py
import numpy as np
import pytest

from ibmdem_jax import cli
from ibmdem_jax.scene import runfile as io
from ibmdem_jax.scene import build as scenes
from ibmdem_jax.run import dem as simulation
from ibmdem_jax.run import sweep
from ibmdem_jax.errors import SceneError

ROOT = pathlib.Path(__file__).resolve().parents[1]

SMALL = {
    "domain": {"size": [0.06, 0.02, 0.12]},
    "particles": {"diameter": 0.01, "density": 900.0, "count": 12, "velocity_jitter": 0.3, "seed": 2},
    "time": {"end": 0.06},
    "output": {"interval": 0.02, "checkpoint_interval": 0.0},
}
MU = [0.2, 0.5, 0.9]


def _raw(sweep_table=None, **over):
    raw = copy.deepcopy(SMALL)
    for path, val in over.items():
        sec, key = path.split("__")
        raw.setdefault(sec, {})[key] = val
    if sweep_table is not None:
        raw["sweep"] = sweep_table
    return raw


def _spec(raw):
    return sweep.parse(raw["sweep"], scenes.schema.validate(raw))


@pytest.mark.parametrize(
    "table,msg",
    [
        ({"contact": {"colour": [1, 2]}}, "unknown key sweep.contact.colour"),
        (
            {"fluid": {"cells_per_diameter": [4, 5]}},
            r"sweep.fluid.cells_per_diameter cannot be swept: it sets the grid's shape",
        ),
        ({"particles": {"count": [10, 20]}}, "sweep.particles.count cannot be swept"),
        (
            {"contact": {"restitution": [0.5, 1.5]}},
            r"sweep.contact.restitution: 1.5 is outside the allowed range float in \(0, 1\]",
        ),
        (
            {"contact": {"friction_pp": {"start": 0.1, "stop": 0.9}}},
            r"sweep.contact.friction_pp.num: expected an int >= 1",
        ),
        (
            {"contact": {"friction_pp": {"start": 0.1, "stop": 0.9, "num": 3, "step": 2}}},
            r"unknown range key\(s\) \['step'\]",
        ),
        ({"mode": "lhs", "contact": {"friction_pp": {"start": 0.1, "stop": 0.9}}}, "sweep.points is required"),
        ({"mode": "zip", "contact": {"friction_pp": [0.1, 0.2], "restitution": [0.5]}}, "lists of one length"),
        ({"boundary": {"inlet_velocity": [1.0, 2.0]}}, "the scene is DEM-only"),
        ({"seeds": 0}, r"sweep.seeds: 0 is outside the allowed range int in \[1, 100000\]"),
        ({"seed_mode": "colour"}, "sweep.seed_mode: 'colour' is not allowed"),
        ({"contact": {"friction_pp": "0.2:0.9"}}, "sweep.contact.friction_pp: expected a list of values or a range"),
    ],
)
def test_bad_sweep_entries_name_the_key(table, msg):
    with pytest.raises(SceneError, match=msg):
        _spec(_raw(table))


@pytest.mark.parametrize(
    "fluid,msg",
    [
        ({"fixed_dt": 1e-5}, r"sweep.fluid.cfl: the scene's gas step is fixed \(fluid.fixed_dt = 1e-05\)"),
        ({}, r"sweep.fluid.cfl: 0.6 is outside the allowed range float in \(0, 0.5\]"),
    ],
)
def test_bad_cfl_sweeps_name_the_key(fluid, msg):
    raw = _raw({"fluid": {"cfl": [0.3, 0.6]}})
    raw["fluid"] = {"cells_per_diameter": 5, **fluid}
    with pytest.raises(SceneError, match=msg):
        _spec(raw)


def test_member_tables_grid_zip_lhs_and_flags():
    s = _spec(
        _raw({"contact": {"friction_pp": [0.2, 0.4], "restitution": {"start": 0.3, "stop": 0.9, "num": 3}}, "seeds": 2})
    )
    assert s.size == 12 and s.shape == (2, 3) and list(s.seeds[:4]) == [0, 1, 0, 1]
    assert np.allclose(s.values[::2, 1], [0.3, 0.6, 0.9, 0.3, 0.6, 0.9])
    s = _spec(_raw({"mode": "zip", "contact": {"friction_pp": [0.2, 0.4], "restitution": [0.5, 0.6]}}))
    assert s.size == 2 and np.allclose(s.values, [[0.2, 0.5], [0.4, 0.6]])
    s = _spec(_raw({"mode": "lhs", "points": 8, "contact": {"friction_pp": {"start": 0.1, "stop": 0.9}}}))
    v = np.sort(s.values[:, 0])  # one point in each eighth of the range (Latin hypercube)
    assert np.all((v >= 0.1 + 0.1 * np.arange(8)) & (v <= 0.2 + 0.1 * np.arange(8)))
    raw = sweep.from_flags(_raw(), ["contact.friction_pp=0.2:0.9:8"], 4)
    s = _spec(raw)
    assert s.size == 32 and np.allclose(np.unique(s.values), np.linspace(0.2, 0.9, 8))


@pytest.fixture(scope="module")
def mu_sweep(tmp_path_factory):
    """A 3-member sweep over μ_pp (seeds = 1: each member is the scene at its μ) through the CLI."""
    d = tmp_path_factory.mktemp("sweep")
    scene = d / "s.toml"
    scene.write_text(
        "[domain]\nsize = [0.06, 0.02, 0.12]\n[particles]\ndiameter = 0.01\ndensity = 900.0\ncount = 12\n"
        "velocity_jitter = 0.3\nseed = 2\n[time]\nend = 0.06\n[output]\ninterval = 0.02\ncheckpoint_interval = 0.02\n"
        f"[sweep]\ncontact.friction_pp = {MU}\n"
    )
    out = d / "sweep.h5"
    assert cli.main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    return scene, out


def test_sweep_members_equal_single_runs(mu_sweep, tmp_path):
    """Each member of a batch is the single run of the scene at its value, to float32 round-off: under
    vmap XLA vectorizes the contact kernels differently (a batch of three identical members differs
    from the single run by 9e-9 m after 200 steps, all three alike), and the pour's chaos amplifies
    round-off about tenfold per 100 steps; how much differs between CPUs (the CI machine's sharded run
    was 8x further off than this machine's). Stated tolerances, as for the sharded run: 1 µm at 0.02 s
    (201 steps) and 0.1 mm at 0.04 s (402 steps), D = 10 mm; the members themselves differ by mm."""
    _, out = mu_sweep
    with h5py.File(out) as f:
        pos = f["particles/position"][:]
        assert pos.shape[:2] == (3, 4) and f["diagnostics/bed_height"].shape == (3, 4)
        assert f["time"].shape == (3, 4) and np.allclose(f["members/contact.friction_pp"][:], MU)
        assert [s.decode() for s in f["members/status"][:]] == ["done"] * 3
    for b, mu in enumerate(MU):
        sc = scenes.build(_raw(contact__friction_pp=mu))
        w = io.RunWriter(tmp_path / f"{b}.h5", sc.static.n_bodies)
        simulation.run(sc.static, sc.params, sc.state, 0.06, writer=w, output_interval=0.02, progress=False)
        with h5py.File(tmp_path / f"{b}.h5") as f:
            single = f["particles/position"][:]
        np.testing.assert_allclose(pos[b, 1], single[1], rtol=0, atol=1e-6)
        np.testing.assert_allclose(pos[b, 2], single[2], rtol=0, atol=1e-4)
    assert np.abs(pos[0, -1] - pos[2, -1]).max() > 1e-3  # the members did differ


def test_sweep_plot_draws_height_against_the_parameter(mu_sweep, tmp_path):
    from ibmdem_jax.report.plots import plot_run

    files = plot_run(mu_sweep[1], tmp_path)
    assert any(f.endswith("sweep_observables.png") for f in files)
    rep = json.loads((tmp_path / "sweep_report.json").read_text())
    assert rep["parameters"] == ["contact.friction_pp"] and len(rep["observables"]["bed_height"]["members"]) == 3
    assert rep["observables"]["surface_height"]["points"]["n"] == [1, 1, 1]


def test_seed_ensemble_reports_mean_and_standard_error(mu_sweep, tmp_path, capsys):
    """A seeds-only sweep (``--seeds 3``, no parameter) is an ensemble: ``ibmdem plot`` draws its
    members with the mean ± s.e. and prints each observable's mean ± s.e. over the members."""
    scene = tmp_path / "e.toml"
    scene.write_text(mu_sweep[0].read_text().split("[sweep]")[0])
    out = tmp_path / "ens.h5"
    assert cli.main(["run", str(scene), "--out", str(out), "--quiet", "--seeds", "3"]) == 0
    capsys.readouterr()
    assert cli.main(["plot", str(out), "--out", str(tmp_path / "figs")]) == 0
    text = capsys.readouterr().out
    assert (tmp_path / "figs" / "ensemble_observables.png").exists()
    rep = json.loads((tmp_path / "figs" / "sweep_report.json").read_text())
    h = np.asarray(rep["observables"]["bed_height"]["members"])
    assert rep["parameters"] == [] and len(h) == 3 and np.ptp(h) > 0  # the seeds differ
    pts = rep["observables"]["bed_height"]["points"]
    assert np.isclose(pts["mean"][0], h.mean()) and np.isclose(pts["stderr"][0], h.std(ddof=1) / np.sqrt(3))
    assert f"{h.mean() * 1e3:.4g} ± {h.std(ddof=1) / np.sqrt(3) * 1e3:.3g} mm (mean ± s.e., 3 members)" in text


def test_resumed_sweep_equals_a_straight_one(mu_sweep, tmp_path):
    scene, out = mu_sweep
    half = tmp_path / "half.h5"
    assert cli.main(["run", str(scene), "--out", str(half), "--quiet", "--set", "time.end=0.04"]) == 0
    assert cli.main(["run", str(scene), "--out", str(half), "--quiet", "--resume"]) == 0
    with h5py.File(out) as a, h5py.File(half) as b:
        assert a["time"].shape == b["time"].shape
        for name in ("particles/position", "particles/velocity", "diagnostics/bed_height", "step"):
            assert np.array_equal(a[name][:], b[name][:]), name


def test_a_failing_member_is_frozen_and_reported(tmp_path, capsys):
    """k_n = 1 N/m cannot carry a body's weight (the springs would compress by 4× the sphere radius):
    that member stops with a hard error (overlap too deep) when its bodies land and is frozen; the
    others finish; exit code 4."""
    scene = tmp_path / "s.toml"
    scene.write_text(
        "[domain]\nsize = [0.06, 0.02, 0.12]\n[particles]\ndiameter = 0.01\ndensity = 900.0\n"
        "count = 12\nvelocity_jitter = 0.3\nseed = 2\n[time]\nend = 0.06\n[output]\ninterval = 0.02\n"
        "[sweep]\ncontact.k_n = [810.0, 1.0, 700.0]\n"
    )
    out = tmp_path / "f.h5"
    with pytest.warns(UserWarning, match=r"member 1 \(contact.k_n=1, seed 0\) failed"):
        rc = cli.main(["run", str(scene), "--out", str(out), "--quiet", "--json"])
    assert rc == 4
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["status"] == ["done", "failed", "done"]
    assert "contact.k_n=1," in summary["failures"][0] and "overlap deeper" in summary["failures"][0]
    with h5py.File(out) as f:
        assert [s.decode() for s in f["members/status"][:]] == ["done", "failed", "done"]
        assert f["members/failed_step"][1] > 0 and f["members/failed_step"][0] == -1
        t = f["time"][:]
        assert t[0, -1] == pytest.approx(0.06, abs=1e-4) and t[1, -1] < 0.06


SHARDED = """
import os, sys
os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
import jax
assert jax.device_count() == 4
from ibmdem_jax import cli
sys.exit(cli.main(["run", sys.argv[1], "--out", sys.argv[2], "--quiet"]))
"""


def test_sharded_sweep_equals_unsharded(mu_sweep, tmp_path):
    """Over 4 virtual CPU devices the 3 members are padded to 4 (the padding is never written) and
    the member axis is sharded (one member per device). It equals the one-device run to float32
    round-off — not bit for bit: XLA compiles each device's program for its own member count, and
    vectorizes it differently — amplified by the pour's chaos (replicas separate e-fold every ~10 ms:
    docs/calibration.md). Measured at 0.02 s: 1.4e-8 m here, 1.15e-7 m on the CI machine; at 0.04 s
    2.1e-7 m. Stated tolerances 1 µm at 0.02 s and 0.1 mm at 0.04 s (10 % of a sphere radius): a
    sharding bug that mixed members (their friction differs by 0.35) moves bodies by millimetres."""
    scene, out = mu_sweep
    sharded = tmp_path / "sharded.h5"
    env = dict(os.environ, PYTHONPATH=str(pathlib.Path(__file__).resolve().parents[1]))
    r = subprocess.run(
        [sys.executable, "-c", SHARDED, str(scene), str(sharded)], capture_output=True, text=True, env=env, timeout=900
    )
    assert r.returncode == 0, r.stderr[-2000:]
    with h5py.File(out) as a, h5py.File(sharded) as b:
        assert b["particles/position"].shape == a["particles/position"].shape  # 3 members, not 4
        assert b.attrs["summary_devices"] == 4 and b.attrs["summary_padded_to"] == 4
        pa, pb = a["particles/position"][:], b["particles/position"][:]
        assert np.array_equal(pa[:, 0], pb[:, 0])
        np.testing.assert_allclose(pa[:, 1], pb[:, 1], rtol=0, atol=1e-6)
        np.testing.assert_allclose(pa[:, 2], pb[:, 2], rtol=0, atol=1e-4)
        assert np.array_equal(a["step"][:], b["step"][:])


TINY_BED = (
    "[domain]\nsize = [0.05, 0.02, 0.08]\n[particles]\ndiameter = 0.01\ndensity = 900.0\ncount = 10\nseed = 1\n"
    "[time]\nend = 0.0006\n[fluid]\ncells_per_diameter = 5\n[boundary]\ninlet_velocity = 2.8\n"
    "[output]\ninterval = 0.0003\npressure_tap_height = 0.05\n"
)


def test_coupled_sweep_members_equal_single_runs(tmp_path):
    """A coupled (IBM-DEM) sweep over the gas viscosity: each member keeps its own adaptive gas step
    and its own IBM relaxation reference step (a traced parameter; until 2026-12-17 the members
    shared the scene's and the doubled-viscosity member was 2.4e-4 off its single run in Δp after
    7 steps). Both members equal their single runs (float32 round-off, 1e-6 relative), and the
    viscosity changes the pressure drop."""
    scene = tmp_path / "bed.toml"
    scene.write_text(TINY_BED + "[sweep]\nfluid.viscosity = [1.81e-5, 3.6e-5]\n")
    out = tmp_path / "bed_sweep.h5"
    assert cli.main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    with h5py.File(out) as f:
        assert f["diagnostics/pressure_drop"].shape == (2, 3) and f["particles/fluid_force"].shape == (2, 3, 10, 3)
        dp, force, step = f["diagnostics/pressure_drop"][:], f["particles/fluid_force"][:], f["step"][:]
    single = tmp_path / "single.h5"
    scene.write_text(TINY_BED)
    assert cli.main(["run", str(scene), "--out", str(single), "--quiet"]) == 0
    with h5py.File(single) as f:
        np.testing.assert_allclose(dp[0], f["diagnostics/pressure_drop"][:], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(force[0, -1], f["particles/fluid_force"][-1], rtol=1e-5, atol=1e-9)
        assert np.array_equal(step[0], f["step"][:])
    scene.write_text(TINY_BED.replace("cells_per_diameter = 5", "cells_per_diameter = 5\nviscosity = 3.6e-5"))
    assert cli.main(["run", str(scene), "--out", str(single), "--quiet"]) == 0
    with h5py.File(single) as f:
        np.testing.assert_allclose(dp[1], f["diagnostics/pressure_drop"][:], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(force[1, -1], f["particles/fluid_force"][-1], rtol=1e-5, atol=1e-9)
        assert np.array_equal(step[1], f["step"][:])
    assert abs(dp[1, -1] - dp[0, -1]) > 1e-3 * abs(dp[0, -1])  # the viscosity mattered


def test_coupled_cfl_sweep_member_equals_its_single_run(tmp_path):
    """A sweep over the CFL number: the CFL 0.3 member equals a single run at CFL 0.3 and takes
    smaller gas steps than the 0.4 member. Without the inlet ramp (so the CFL step acts from the
    first step, not the DEM cap) Δp falls from ~53 Pa to ~5.6 Pa between frames; the comparison
    allows float32 round-off of that scale (1e-6 of the largest Δp, 1e-5 of the largest force)."""
    bed = TINY_BED.replace("inlet_velocity = 2.8", "inlet_velocity = 2.8\nramp_time = 0")
    scene = tmp_path / "bed.toml"
    scene.write_text(bed + "[sweep]\nfluid.cfl = [0.4, 0.3]\n")
    out = tmp_path / "cfl_sweep.h5"
    assert cli.main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    with h5py.File(out) as f:
        dp, force, gas_dt = f["diagnostics/pressure_drop"][:], f["particles/fluid_force"][:], f["diagnostics/gas_dt"][:]
    assert np.nanmean(gas_dt[1]) < 0.85 * np.nanmean(gas_dt[0])  # the CFL number acts
    single = tmp_path / "single.h5"
    scene.write_text(bed.replace("cells_per_diameter = 5", "cells_per_diameter = 5\ncfl = 0.3"))
    assert cli.main(["run", str(scene), "--out", str(single), "--quiet"]) == 0
    with h5py.File(single) as f:
        np.testing.assert_allclose(dp[1], f["diagnostics/pressure_drop"][:], rtol=1e-6, atol=1e-6 * np.abs(dp).max())
        np.testing.assert_allclose(
            force[1, -1], f["particles/fluid_force"][-1], rtol=1e-5, atol=1e-5 * np.abs(force[1, -1]).max()
        )
        np.testing.assert_allclose(gas_dt[1], f["diagnostics/gas_dt"][:], rtol=1e-6)


def test_cfl_sweep_needing_different_dem_substeps_is_refused():
    """At u_s = 0.5 m/s the expected gas step (4.6e-4 s at CFL 0.4) is several DEM steps long, so
    CFL 0.1 and 0.4 would need different DEM sub-step counts (a static of the coupled step)."""
    import tomllib

    raw = tomllib.loads(TINY_BED.replace("inlet_velocity = 2.8", "inlet_velocity = 0.5"))
    raw["sweep"] = {"fluid": {"cfl": [0.1, 0.4]}}
    spec = sweep.parse(raw["sweep"], scenes.schema.validate(raw))
    with pytest.raises(SceneError, match=r"sweep.fluid.cfl: the members' gas steps give different DEM sub-step counts"):
        sweep.build(raw, spec)


def test_ensemble_spectrum_averages_the_members_welch_spectra():
    """Fig. 11 of an ensemble: four members with a 2.5 Hz oscillation of random phase in strong
    noise (each member's own peak can be off by bins); the mean PSD is the bin-wise mean of the
    members' Welch spectra (the single-run segments), its standard error their spread / √4, and its
    peak the 2.5 Hz bin."""
    from ibmdem_jax.report import analysis
    from ibmdem_jax.report.sweep import ensemble_spectrum

    rng = np.random.default_rng(3)
    t = np.tile(np.arange(0.0, 4.0, 0.002), (4, 1))
    dp = 300 + 40 * np.sin(2 * np.pi * 2.5 * t + rng.uniform(0, 2 * np.pi, (4, 1))) + rng.normal(0, 60, t.shape)
    sp = ensemble_spectrum(t, dp, t0=0.5)
    members = [analysis.spectrum(t[b][t[b] >= 0.5], dp[b][t[b] >= 0.5], segment_s=2.0)[1] for b in range(4)]
    np.testing.assert_allclose(sp["mean_psd"], np.mean(members, 0), rtol=1e-12)
    np.testing.assert_allclose(sp["stderr_psd"], np.std(members, 0, ddof=1) / 2, rtol=1e-12)
    assert sp["members"] == 4 and sp["bin_hz"] == pytest.approx(0.5)
    assert sp["peak_hz"] == pytest.approx(2.5)


def test_two_processes_run_the_members_of_one_process(tmp_path):
    """A 4-member sweep on two local ``jax.distributed`` processes (CPU collectives through gloo; the
    member axis sharded over one device per process, process 0 writing the file) gives, bit for bit,
    every dataset of the same sweep in one process on two devices — the same SPMD program, with the
    batch-wide rebuild decision an all-reduce across the processes. (One device against two agrees
    to float32 round-off only: test_sharded_sweep_equals_unsharded.)"""
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    base = [sys.executable, "-m", "ibmdem_jax.cli", "run", str(ROOT / "experiments" / "pour_h50.toml"), "--quiet"]
    base += ["--seeds", "4", "--set", "particles.count=20", "--set", "time.end=0.02", "--set", "output.interval=0.01"]
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp_path))  # process 1's private copy goes here
    two = tmp_path / "two.h5"
    procs = [
        subprocess.Popen(
            base
            + ["--out", str(two), "--coordinator", f"localhost:{port}", "--num-processes", "2"]
            + ["--process-id", str(i)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
        )
        for i in range(2)
    ]
    logs = [p.communicate(timeout=900)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), logs[0][-2000:] + logs[1][-2000:]
    one = tmp_path / "one.h5"
    env2 = dict(env, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    r = subprocess.run(base + ["--out", str(one)], capture_output=True, text=True, env=env2, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    compared = 0
    with h5py.File(one) as a, h5py.File(two) as b:
        assert b.attrs["summary_processes"] == 2 and a.attrs["summary_processes"] == 1
        assert b.attrs["summary_devices"] == a.attrs["summary_devices"] == 2

        def same(name, obj):
            nonlocal compared
            if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "fiub":
                np.testing.assert_array_equal(obj[()], b[name][()], err_msg=name)
                compared += 1

        a.visititems(same)
        assert a["particles/position"].shape[:2] == (4, 3)  # 4 members, frames at 0, 0.01, 0.02 s
    assert compared > 30 and not any(tmp_path.glob("ibmdem-process*"))
