"""Identifiability map for the calibration: which observable moves with which contact parameter,
against the seed noise (issue 15's sensitivity study; docs/sweeps.md, docs/calibration.md).

    python experiments/sensitivity_e_mu.py pour [--seeds 4] [--out experiments/out/sensitivity]
    python experiments/sensitivity_e_mu.py bed  [--seeds 4] [--cells 4] [--end 1.0] [--resume]
    python experiments/sensitivity_e_mu.py report [--out ...]

* ``pour``: the H0 = 50 mm pour (``pour_h50.toml``, 110 cylinders, poured to rest) as one batch of
  12 points x ``seeds`` replicas (velocity jitter 0.05 m/s): three one-parameter lines through the
  seed's values (e = 0.59, mu_pp = 0.64, mu_pw = 0.34) — mu_pp in {0.2, 0.4, 0.64, 0.9}, mu_pw in
  {0.1, 0.2, 0.34, 0.5, 0.7}, e in {0.3, 0.45, 0.59, 0.75, 0.9} — observables: settled 2<z> and
  surface height. About 5 min on 2 cores.
* ``bed``: the fluidized H0 = 50 mm bed at u_s = 2.8 m/s, d_p/dx = ``--cells`` (4), from the poured
  packing, ``--end`` s (1.0; window 0.3 s to the end) on the grid e in {0.3, 0.6, 0.9} x mu_pp in
  {0.2, 0.55, 0.9} x ``seeds`` — observables: time-mean bed height, Dp standard deviation,
  dominant frequency, mean |omega|. Hours on 2 cores; ``--resume`` continues the sweep file.
* ``report``: for every observable and parameter, the slope over the line (or grid), its standard
  error, the seed noise (pooled standard deviation over seeds), the local slope at the seed's value
  (central difference of the neighbouring point means) and ``span_over_noise`` = |slope| x range /
  noise; writes ``sensitivity.json``, ``sensitivity.md`` (the table) and the plots.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import time
import tomllib

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

NOMINAL = {"contact.restitution": 0.59, "contact.friction_pp": 0.64, "contact.friction_pw": 0.34}
LINES = {
    "contact.friction_pp": [0.2, 0.4, 0.64, 0.9],
    "contact.friction_pw": [0.1, 0.2, 0.34, 0.5, 0.7],
    "contact.restitution": [0.3, 0.45, 0.59, 0.75, 0.9],
}


def pour_scene(out: pathlib.Path, seeds: int) -> pathlib.Path:
    cols = {k: [] for k in NOMINAL}
    first = True
    for name, vals in LINES.items():
        for v in vals:
            if not first and v == NOMINAL[name]:
                continue  # the seed's point once (its members serve every line)
            for k in NOMINAL:
                cols[k].append(v if k == name else NOMINAL[k])
        first = False
    text = (ROOT / "experiments" / "pour_h50.toml").read_text()
    text = text.replace("end = 3.0 ", "end = 1.5 ")
    sw = "\n[sweep]\nmode = \"zip\"\n" + "".join(f"{k} = {v}\n" for k, v in cols.items())
    sw += f"seeds = {seeds}\nseed_mode = \"velocity\"\nseed_velocity = 0.05\n"
    p = out / "sensitivity_pour.toml"
    p.write_text(text + sw)
    return p


def bed_scene(out: pathlib.Path, seeds: int, cells: int, end: float) -> pathlib.Path:
    text = (ROOT / "experiments" / "bed_h50_cpu.toml").read_text()
    raw = tomllib.loads(text)
    text = text.replace(f"cells_per_diameter = {raw['fluid']['cells_per_diameter']}", f"cells_per_diameter = {cells}")
    text = text.replace(f"end = {raw['time']['end']}", f"end = {end}")
    text = text.replace("fields_every = 25", "fields_every = 0")
    text = text.replace("checkpoint_interval = 0.25", "checkpoint_interval = 0.05")  # hours of wall: lose little
    text = text.replace('packing = "../pour_h50.h5"', f'packing = "{ROOT / "pour_h50.h5"}"')
    text += (
        "\n[sweep]\ncontact.restitution = [0.3, 0.6, 0.9]\ncontact.friction_pp = [0.2, 0.55, 0.9]\n"
        f"seeds = {seeds}\nseed_mode = \"velocity\"\nseed_velocity = 0.05\n"
    )
    p = out / "sensitivity_bed.toml"
    p.write_text(text)
    return p


def run(scene: pathlib.Path, h5: pathlib.Path, resume: bool) -> None:
    cmd = [sys.executable, "-m", "ibmdem_jax.cli", "run", str(scene), "--out", str(h5)] + (
        ["--resume"] if resume else []
    )
    t0 = time.perf_counter()
    rc = subprocess.call(cmd, cwd=ROOT)
    print(f"{scene.name}: exit {rc}, {time.perf_counter() - t0:.0f} s wall", file=sys.stderr)


def _line_numbers(table, obs, name):
    """Slope over one parameter's line (the members whose other parameters are nominal)."""
    from ibmdem_jax.report import sweep as sweep_report

    X, names = table["values"], table["parameters"]
    j = names.index(name)
    others = [i for i, n in enumerate(names) if n != name and n in NOMINAL]
    on = (
        np.all(np.isclose(X[:, others], [NOMINAL[names[i]] for i in others]), axis=1)
        if others
        else np.ones(len(X), bool)
    )
    if not on.any():
        return _grid_numbers(table, obs, j)
    sub = {"values": X[on][:, [j]], "parameters": [name], "point": table["point"][on], "seed": table["seed"][on]}
    sens = sweep_report.sensitivity(sub, obs[on])
    res = sens[0] if sens else {}
    pm = sweep_report.point_means(sub, obs[on])
    xs, means, se = pm["values"][:, 0], pm["mean"], pm["stderr"]
    order = np.argsort(xs)
    xs, means, se = xs[order], means[order], se[order]
    k = int(np.argmin(np.abs(xs - NOMINAL.get(name, xs.mean()))))
    return _with_points(res, xs, means, se, pm["n"][order], k)


def _with_points(res, xs, means, se, n, k):
    """``res`` with the point means along the parameter and, where point k has neighbours on both
    sides, the central-difference local slope there (with its standard error)."""
    if 0 < k < len(xs) - 1:
        d = xs[k + 1] - xs[k - 1]
        res["local_slope"] = float((means[k + 1] - means[k - 1]) / d)
        res["local_slope_stderr"] = float(np.sqrt(se[k + 1] ** 2 + se[k - 1] ** 2) / d)
    res["points"] = {"x": xs.tolist(), "mean": means.tolist(), "stderr": se.tolist(), "n": np.asarray(n).tolist()}
    return res


def _grid_numbers(table, obs, j):
    """A grid without the nominal values on it (the bed): parameter j's slope from the fit over all
    members (a + Σ b_k p_k: the partial slope, the other parameter held), the seed noise pooled over
    all points, and parameter j's point means averaged over the other parameter's values (standard
    error from the points' own)."""
    from ibmdem_jax.report import sweep as sweep_report

    sens = sweep_report.sensitivity(table, obs)
    res = dict(sens[j]) if sens else {}
    pm = sweep_report.point_means(table, obs)
    col = pm["values"][:, j]
    xs = np.unique(col)
    means = np.array([np.nanmean(pm["mean"][col == x]) for x in xs])
    se = np.array([np.sqrt(np.nansum(pm["stderr"][col == x] ** 2)) / np.sum(col == x) for x in xs])
    n = np.array([int(np.sum(pm["n"][col == x])) for x in xs])
    return _with_points(res, xs, means, se, n, len(xs) // 2)


def _plot_lines(r: dict, path: pathlib.Path, part: str) -> None:
    """One panel per parameter: each observable's point means (± standard error over the seeds)
    along that parameter's line (pour) or averaged over the other grid parameter (bed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ibmdem_jax.report import sweep as sweep_report

    obs = list(r["observables"])
    params = list(next(iter(r["observables"].values())))
    fig, axes = plt.subplots(len(obs), len(params), figsize=(3.6 * len(params), 2.8 * len(obs)), squeeze=False)
    for i, k in enumerate(obs):
        label, unit, scale = sweep_report.UNITS.get(k, (k, "", 1.0))
        for j, n in enumerate(params):
            s = r["observables"][k][n]
            ax = axes[i, j]
            if s:
                pts = s["points"]
                ax.errorbar(
                    pts["x"],
                    np.asarray(pts["mean"], float) * scale,
                    yerr=np.nan_to_num(np.asarray(pts["stderr"], float)) * scale,
                    marker="o",
                    capsize=3,
                )
                ax.set_title(f"span/noise {s['span_over_noise']:.1f}", fontsize=8)
            if n in NOMINAL:
                ax.axvline(NOMINAL[n], color="0.7", ls=":")
            ax.set_xlabel(n)
            if j == 0:
                ax.set_ylabel(f"{label} ({unit})", fontsize=8)
    fig.suptitle(f"{part}: {r['members']} members, {r['seeds']} seeds per point (mean ± standard error)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(out: pathlib.Path, t0: float | None) -> dict:
    from ibmdem_jax.report import sweep as sweep_report

    res = {}
    for part in ("pour", "bed"):
        h5 = out / f"sensitivity_{part}.h5"
        if not h5.is_file():
            continue
        table = sweep_report.members_table(h5)
        obs = sweep_report.member_observables(h5, t0)
        obs.pop("window_s", None)
        res[part] = {"members": len(table["seed"]), "seeds": int(table["seed"].max() + 1), "observables": {}}
        res[part]["withheld"] = {}
        for k, v in obs.items():
            if np.isfinite(v).sum() < 0.5 * len(v):  # e.g. a frequency from windows of < 3 periods
                res[part]["withheld"][k] = f"{int(np.isfinite(v).sum())} of {len(v)} members have a value"
                continue
            res[part]["observables"][k] = {n: _line_numbers(table, v, n) for n in table["parameters"]}
        sweep_report.plot(h5, out / f"figures_{part}", t0)
        _plot_lines(res[part], out / f"sensitivity_{part}.png", part)
    (out / "sensitivity.json").write_text(json.dumps(sweep_report.finite(res), indent=1))
    lines = [
        "| part | observable | parameter | slope over the range | local slope at the seed's value (bed: the grid's middle) | seed noise | span / noise |",
        "|---|---|---|---|---|---|---|",
    ]
    for part, r in res.items():
        for k, per in r["observables"].items():
            label, unit, scale = sweep_report.UNITS.get(k, (k, "", 1.0))
            for n, s in per.items():
                if not s:
                    continue
                loc = (
                    f"{s['local_slope'] * scale:.3g} ± {s['local_slope_stderr'] * scale:.2g}"
                    if "local_slope" in s
                    else "–"
                )
                lines.append(
                    f"| {part} ({r['members']} members, {r['seeds']} seeds) | {label} ({unit}) | {n} | "
                    f"{s['slope'] * scale:.3g} ± {s['slope_stderr'] * scale:.2g} | {loc} | "
                    f"{s['seed_noise'] * scale:.3g} | {s['span_over_noise']:.2f} |"
                )
        for k, why in r.get("withheld", {}).items():
            label = sweep_report.UNITS.get(k, (k, "", 1.0))[0]
            lines.append(
                f"| {part} ({r['members']} members, {r['seeds']} seeds) | {label} | – | withheld: {why} | | | |"
            )
    (out / "sensitivity.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("part", choices=("pour", "bed", "report"))
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--cells", type=int, default=4)
    ap.add_argument("--end", type=float, default=1.0)
    ap.add_argument("--t0", type=float, default=None, help="bed: start of the averaging window (default 0.3 s)")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "out" / "sensitivity"))
    ap.add_argument("--resume", action="store_true")
    a = ap.parse_args(argv)
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.part == "pour":
        run(pour_scene(out, a.seeds), out / "sensitivity_pour.h5", a.resume)
    elif a.part == "bed":
        if not (ROOT / "pour_h50.h5").is_file():
            subprocess.check_call(
                [
                    sys.executable,
                    "-m",
                    "ibmdem_jax.cli",
                    "run",
                    "experiments/pour_h50.toml",
                    "--out",
                    "pour_h50.h5",
                    "--quiet",
                ],
                cwd=ROOT,
            )
        run(bed_scene(out, a.seeds, a.cells, a.end), out / "sensitivity_bed.h5", a.resume)
    report(out, a.t0)


if __name__ == "__main__":
    main()
