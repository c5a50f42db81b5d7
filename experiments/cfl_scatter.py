"""Does a larger gas step hold the bed's answers? CFL 0.4 (the default) against 0.5 (the largest the
AB2 + QUICK stability index allows, docs/gas.md) in seed ensembles of the fluidized bed (issue 17).

    python experiments/cfl_scatter.py run [--cfl 0.4,0.5] [--seeds 6] [--cells 4] [--end 1.0] [--resume]
    python experiments/cfl_scatter.py run --cfl 0.3          # a further value, its own file
    python experiments/cfl_scatter.py report [--t0 0.3]

* ``run``: the H0 = 50 mm bed (``bed_h50_cpu.toml``: u_s = 2.8 m/s, from the poured packing) at
  d_p/dx = ``--cells``, e = 0.6, mu_pp = 0.55 (the middle point of the sensitivity map,
  ``sensitivity_e_mu.py bed``), ``--end`` s, as one sweep: ``fluid.cfl`` over ``--cfl`` x ``--seeds``
  replicas (velocity jitter 0.05 m/s, the map's recipe, so seed s has the same perturbation at both
  CFL numbers and in the map: common random numbers). Checkpoints every 0.05 s; ``--resume``.
  The default pair goes to ``cfl_scatter.h5``, any other set to ``cfl_scatter_<values>.h5``.
* ``report``: over every ``cfl_scatter*.h5``, per CFL number the ensemble mean, seed standard
  deviation and standard error of the time-mean bed height, the Δp standard deviation, Δp / W and
  mean |omega| over ``--t0`` to the end, the difference of each CFL number from 0.4 with its
  standard error (unpaired: after ~0.1 s the members have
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
REF = 0.4
POINT = {"contact.restitution": 0.6, "contact.friction_pp": 0.55}
OBS = ("bed_height_mean", "dp_std", "dp_over_weight", "mean_abs_omega")


def _h5(cfls) -> pathlib.Path:
    return OUT / ("cfl_scatter.h5" if tuple(cfls) == CFLS else f"cfl_scatter_{'_'.join(map(str, cfls))}.h5")


def scene(seeds: int, cells: int, end: float, cfls=CFLS) -> pathlib.Path:
    text = (ROOT / "experiments" / "bed_h50_cpu.toml").read_text()
    raw = tomllib.loads(text)
    text = text.replace(f"cells_per_diameter = {raw['fluid']['cells_per_diameter']}", f"cells_per_diameter = {cells}")
    text = text.replace(f"end = {raw['time']['end']}", f"end = {end}")
    text = text.replace("fields_every = 25", "fields_every = 0")
    text = text.replace("checkpoint_interval = 0.25", "checkpoint_interval = 0.05")
    text = text.replace('packing = "../pour_h50.h5"', f'packing = "{ROOT / "pour_h50.h5"}"')
    text += (
        "\n[sweep]\n"
        + "".join(f"{k} = [{v}]\n" for k, v in POINT.items())
        + f"fluid.cfl = [{', '.join(map(str, cfls))}]\n"
        + f"seeds = {seeds}\nseed_mode = \"velocity\"\nseed_velocity = 0.05\n"
    )
    OUT.mkdir(parents=True, exist_ok=True)
    p = _h5(cfls).with_suffix(".toml")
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
    from ibmdem_jax.report import sweep as sweep_report

    cfl, obs = [], {k: [] for k in OBS + ("gas_steps_per_s",)}
    for h5 in sorted(OUT.glob("cfl_scatter*.h5")):
        table = sweep_report.members_table(h5)
        o = sweep_report.member_observables(h5, t0)
        o["gas_steps_per_s"] = gas_steps_per_s(h5)
        cfl.append(table["values"][:, table["parameters"].index("fluid.cfl")])
        for k in obs:
            obs[k].append(o[k])
        T = float(o["window_s"][1])
    cfl = np.concatenate(cfl)
    obs = {k: np.concatenate(v) for k, v in obs.items()}
    values = sorted({round(float(c), 6) for c in cfl})
    res = {
        "members": len(cfl),
        "window_s": [t0, T],
        "point": POINT,
        "reference_cfl": REF,
        "by_cfl": {},
        "difference": {},
    }
    for c in values:
        sel = np.isclose(cfl, c)
        res["by_cfl"][str(c)] = {k: _stats(obs[k][sel]) for k in obs}
    ref = res["by_cfl"][str(REF)]
    for c in values:
        if c == REF:
            continue
        hi = res["by_cfl"][str(c)]
        res["difference"][str(c)] = {}
        for k in OBS:
            d = hi[k]["mean"] - ref[k]["mean"]
            se = float(np.hypot(hi[k]["stderr"], ref[k]["stderr"]))
            noise = float(np.sqrt(0.5 * (hi[k]["sd"] ** 2 + ref[k]["sd"] ** 2)))
            res["difference"][str(c)][k] = {"value": d, "stderr": se, "over_stderr": d / se, "over_seed_sd": d / noise}
        res["difference"][str(c)]["gas_step_ratio"] = hi["gas_steps_per_s"]["mean"] / ref["gas_steps_per_s"]["mean"]
    if MAP.is_file():
        mt = sweep_report.members_table(MAP)
        mo = sweep_report.member_observables(MAP, t0)
        sel = np.ones(len(mt["seed"]), bool)
        for name, v in POINT.items():
            sel &= np.isclose(mt["values"][:, mt["parameters"].index(name)], v)
        res["map_point_cfl_0.4"] = {k: _stats(mo[k][sel]) for k in OBS}
    OUT.joinpath("cfl_scatter.json").write_text(json.dumps(sweep_report.finite(res), indent=1))
    label = {
        "bed_height_mean": ("time-mean bed height", "mm", 1e3),
        "dp_std": ("Δp std", "Pa", 1.0),
        "dp_over_weight": ("mean Δp / W", "", 1.0),
        "mean_abs_omega": ("mean |ω|", "rad/s", 1.0),
    }
    f = lambda st, s: f"{st['mean'] * s:.3g} ± {st['stderr'] * s:.2g} (σ {st['sd'] * s:.2g})"
    cols = [f"CFL {c} ({res['by_cfl'][str(c)][OBS[0]]['n']} members)" for c in values]
    diffs = [str(c) for c in values if c != REF]
    head = "| observable | " + " | ".join(cols) + " | " + " | ".join(f"{c} − {REF} (/ stderr)" for c in diffs) + " |"
    if "map_point_cfl_0.4" in res:
        head += f" map, CFL 0.4 ({res['map_point_cfl_0.4'][OBS[0]]['n']} members) |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for k in OBS:
        name, unit, s = label[k]
        row = f"| {name}{f' ({unit})' if unit else ''} | " + " | ".join(f(res["by_cfl"][str(c)][k], s) for c in values)
        for c in diffs:
            d = res["difference"][c][k]
            row += f" | {d['value'] * s:+.3g} ± {d['stderr'] * s:.2g} ({d['over_stderr']:+.1f})"
        row += " |" + (f" {f(res['map_point_cfl_0.4'][k], s)} |" if "map_point_cfl_0.4" in res else "")
        lines.append(row)
    row = "| gas steps per simulated s | " + " | ".join(
        f"{res['by_cfl'][str(c)]['gas_steps_per_s']['mean']:.0f}" for c in values
    )
    row += "".join(f" | ratio {res['difference'][c]['gas_step_ratio']:.3f}" for c in diffs) + " |"
    lines.append(row + (" |" if "map_point_cfl_0.4" in res else ""))
    OUT.joinpath("cfl_scatter.md").write_text("\n".join(lines) + "\n")
    _plot(res, values, label, OUT / "cfl_scatter.png")
    print("\n".join(lines))
    return res


def _plot(res: dict, values, label: dict, path: pathlib.Path) -> None:
    """Each observable's ensemble mean ± standard error against the CFL number (the map's point beside
    CFL 0.4), and the gas steps per simulated second."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, len(OBS) + 1, figsize=(3.2 * (len(OBS) + 1), 3.0))
    for ax, k in zip(axs, OBS):
        name, unit, s = label[k]
        m = [res["by_cfl"][str(c)][k]["mean"] * s for c in values]
        e = [res["by_cfl"][str(c)][k]["stderr"] * s for c in values]
        ax.errorbar(values, m, yerr=e, fmt="o-", capsize=3, label="ensemble (mean ± s.e.)")
        if "map_point_cfl_0.4" in res:
            mp = res["map_point_cfl_0.4"][k]
            ax.errorbar(
                [REF + 0.01],
                [mp["mean"] * s],
                yerr=[mp["stderr"] * s],
                fmt="s",
                color="grey",
                capsize=3,
                label="identifiability map",
            )
        ax.set_xlabel("CFL number")
        ax.set_title(f"{name}{f' ({unit})' if unit else ''}", fontsize=9)
    axs[0].legend(fontsize=7)
    axs[-1].plot(values, [res["by_cfl"][str(c)]["gas_steps_per_s"]["mean"] for c in values], "o-")
    axs[-1].set_xlabel("CFL number")
    axs[-1].set_title("gas steps per simulated s", fontsize=9)
    n = res["by_cfl"][str(REF)][OBS[0]]["n"]
    fig.suptitle(
        f"H0 = 50 mm bed, d_p/Δ = 4, {n} seeds per CFL number, window {res['window_s'][0]:g}–"
        f"{res['window_s'][1]:.2g} s",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("part", choices=("run", "report"))
    ap.add_argument("--cfl", default=",".join(map(str, CFLS)), help="CFL numbers of the run (comma-separated)")
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--cells", type=int, default=4)
    ap.add_argument("--end", type=float, default=1.0)
    ap.add_argument("--t0", type=float, default=0.3, help="start of the statistics window (s)")
    ap.add_argument("--resume", action="store_true")
    a = ap.parse_args(argv)
    if a.part == "run":
        cfls = tuple(float(v) for v in a.cfl.split(","))
        p = scene(a.seeds, a.cells, a.end, cfls)
        cmd = [sys.executable, "-m", "ibmdem_jax.cli", "run", str(p), "--out", str(_h5(cfls))]
        t = time.perf_counter()
        rc = subprocess.call(cmd + (["--resume"] if a.resume else []), cwd=ROOT)
        print(f"cfl_scatter: exit {rc}, {time.perf_counter() - t:.0f} s wall", file=sys.stderr)
        if rc:
            return rc
    report(a.t0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
