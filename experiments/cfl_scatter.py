"""Does a larger gas step hold the bed's answers? CFL 0.4 (the default) against 0.5 (the largest the
AB2 + QUICK stability index allows, docs/gas.md) in seed ensembles of the fluidized bed (issue 17).

    python experiments/cfl_scatter.py run [--seeds 6] [--cells 4] [--end 1.0] [--resume]
    python experiments/cfl_scatter.py report [--t0 0.3]

* ``run``: the H0 = 50 mm bed (``bed_h50_cpu.toml``: u_s = 2.8 m/s, from the poured packing) at
  d_p/dx = ``--cells``, e = 0.6, mu_pp = 0.55 (the middle point of the sensitivity map,
  ``sensitivity_e_mu.py bed``), ``--end`` s, as one sweep: ``fluid.cfl`` in {0.4, 0.5} x ``--seeds``
  replicas (velocity jitter 0.05 m/s, the map's recipe, so seed s has the same perturbation at both
  CFL numbers and in the map: common random numbers). Checkpoints every 0.05 s; ``--resume``.
* ``report``: per CFL number the ensemble mean, seed standard deviation and standard error of the
  time-mean bed height, the Δp standard deviation, Δp / W and mean |omega| over ``--t0`` to the end,
  the difference 0.5 - 0.4 with its standard error (unpaired: after ~0.1 s the members have
  decorrelated) and in units of the seed noise, and the gas steps per simulated second (from the
  frames' gas steps); the map's 4 members at the same point (CFL 0.4) beside them when present.
  Writes ``cfl_scatter.json`` and ``cfl_scatter.md`` in ``experiments/out/cfl_scatter``.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import time
import tomllib

import h5py
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OUT = ROOT / "experiments" / "out" / "cfl_scatter"
MAP = ROOT / "experiments" / "out" / "sensitivity" / "sensitivity_bed.h5"
CFLS = (0.4, 0.5)
POINT = {"contact.restitution": 0.6, "contact.friction_pp": 0.55}
OBS = ("bed_height_mean", "dp_std", "dp_over_weight", "mean_abs_omega")


def scene(seeds: int, cells: int, end: float) -> pathlib.Path:
    text = (ROOT / "experiments" / "bed_h50_cpu.toml").read_text()
    raw = tomllib.loads(text)
    text = text.replace(f"cells_per_diameter = {raw['fluid']['cells_per_diameter']}", f"cells_per_diameter = {cells}")
    text = text.replace(f"end = {raw['time']['end']}", f"end = {end}")
    text = text.replace("fields_every = 25", "fields_every = 0")
    text = text.replace("checkpoint_interval = 0.25", "checkpoint_interval = 0.05")
    text = text.replace('packing = "../pour_h50.h5"', f'packing = "{ROOT / "pour_h50.h5"}"')
    text += ("\n[sweep]\n" + "".join(f"{k} = [{v}]\n" for k, v in POINT.items())
             + f"fluid.cfl = [{', '.join(map(str, CFLS))}]\n"
             + f"seeds = {seeds}\nseed_mode = \"velocity\"\nseed_velocity = 0.05\n")
    OUT.mkdir(parents=True, exist_ok=True)
    p = OUT / "cfl_scatter.toml"
    p.write_text(text)
    return p


def _stats(v: np.ndarray) -> dict:
    v = v[np.isfinite(v)]
    n = len(v)
    sd = float(np.std(v, ddof=1)) if n > 1 else float("nan")
    return {"mean": float(np.mean(v)), "sd": sd, "stderr": sd / np.sqrt(n), "n": n}


def gas_steps_per_s(path) -> np.ndarray:
    """Per member: simulated-time-weighted gas steps per second over the frames (1 / the frames'
    last gas step, averaged over frame intervals)."""
    with h5py.File(path) as f:
        t, dt = f["time"][:], f["diagnostics/gas_dt"][:]
    out = []
    for b in range(t.shape[0]):
        ok = np.isfinite(dt[b]) & (dt[b] > 0)
        out.append(float(np.mean(1.0 / dt[b][ok])))
    return np.asarray(out)


def report(t0: float) -> dict:
    from ibmdem_jax import sweep_report
    h5 = OUT / "cfl_scatter.h5"
    table = sweep_report.members_table(h5)
    obs = sweep_report.member_observables(h5, t0)
    obs["gas_steps_per_s"] = gas_steps_per_s(h5)
    j = table["parameters"].index("fluid.cfl")
    cfl = table["values"][:, j]
    res = {"members": len(cfl), "window_s": [t0, float(obs["window_s"][1])], "point": POINT, "by_cfl": {}}
    for c in CFLS:
        sel = np.isclose(cfl, c)
        res["by_cfl"][str(c)] = {k: _stats(obs[k][sel]) for k in OBS + ("gas_steps_per_s",)}
    lo, hi = res["by_cfl"][str(CFLS[0])], res["by_cfl"][str(CFLS[1])]
    res["difference"] = {}
    for k in OBS:
        d = hi[k]["mean"] - lo[k]["mean"]
        se = float(np.hypot(hi[k]["stderr"], lo[k]["stderr"]))
        noise = float(np.sqrt(0.5 * (hi[k]["sd"] ** 2 + lo[k]["sd"] ** 2)))
        res["difference"][k] = {"value": d, "stderr": se, "over_stderr": d / se, "over_seed_sd": d / noise}
    res["gas_step_ratio"] = hi["gas_steps_per_s"]["mean"] / lo["gas_steps_per_s"]["mean"]
    if MAP.is_file():
        mt = sweep_report.members_table(MAP)
        mo = sweep_report.member_observables(MAP, t0)
        sel = np.ones(len(mt["seed"]), bool)
        for name, v in POINT.items():
            sel &= np.isclose(mt["values"][:, mt["parameters"].index(name)], v)
        res["map_point_cfl_0.4"] = {k: _stats(mo[k][sel]) for k in OBS}
    OUT.joinpath("cfl_scatter.json").write_text(json.dumps(sweep_report.finite(res), indent=1))
    label = {"bed_height_mean": ("time-mean bed height", "mm", 1e3), "dp_std": ("Δp std", "Pa", 1.0),
             "dp_over_weight": ("mean Δp / W", "", 1.0), "mean_abs_omega": ("mean |ω|", "rad/s", 1.0)}
    n_lo, n_hi = lo[OBS[0]]["n"], hi[OBS[0]]["n"]
    head = f"| observable | CFL 0.4 ({n_lo} members) | CFL 0.5 ({n_hi} members) | 0.5 − 0.4 | / its stderr | / seed σ |"
    if "map_point_cfl_0.4" in res:
        head += f" map, CFL 0.4 ({res['map_point_cfl_0.4'][OBS[0]]['n']} members) |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for k in OBS:
        name, unit, s = label[k]
        f = lambda st: f"{st['mean'] * s:.3g} ± {st['stderr'] * s:.2g} (σ {st['sd'] * s:.2g})"
        d = res["difference"][k]
        row = (f"| {name}{f' ({unit})' if unit else ''} | {f(lo[k])} | {f(hi[k])} | {d['value'] * s:+.3g} ± "
               f"{d['stderr'] * s:.2g} | {d['over_stderr']:+.2f} | {d['over_seed_sd']:+.2f} |")
        if "map_point_cfl_0.4" in res:
            row += f" {f(res['map_point_cfl_0.4'][k])} |"
        lines.append(row)
    lines.append(f"| gas steps per simulated s | {lo['gas_steps_per_s']['mean']:.0f} | {hi['gas_steps_per_s']['mean']:.0f} | "
                 f"ratio {res['gas_step_ratio']:.3f} | | |" + (" |" if "map_point_cfl_0.4" in res else ""))
    OUT.joinpath("cfl_scatter.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("part", choices=("run", "report"))
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--cells", type=int, default=4)
    ap.add_argument("--end", type=float, default=1.0)
    ap.add_argument("--t0", type=float, default=0.3, help="start of the statistics window (s)")
    ap.add_argument("--resume", action="store_true")
    a = ap.parse_args(argv)
    if a.part == "run":
        p = scene(a.seeds, a.cells, a.end)
        cmd = [sys.executable, "-m", "ibmdem_jax.cli", "run", str(p), "--out", str(OUT / "cfl_scatter.h5")]
        t = time.perf_counter()
        rc = subprocess.call(cmd + (["--resume"] if a.resume else []), cwd=ROOT)
        print(f"cfl_scatter: exit {rc}, {time.perf_counter() - t:.0f} s wall", file=sys.stderr)
        if rc:
            return rc
    report(a.t0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
