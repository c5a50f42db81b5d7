"""The calibration's output: the JSON summary, the HDF5 trajectory and the plot."""

from __future__ import annotations

import json
import pathlib

import h5py
import numpy as np

from ibmdem_jax.inverse.calibration.config import Config


def write(out: pathlib.Path, cfg: Config, traj: list, result: dict, evaluations: list | None = None) -> None:
    """calibration.h5 (the trajectory, and the finished ensemble evaluations) and calibration.png next to it."""
    out = pathlib.Path(out)
    with h5py.File(out, "w") as f:
        f.attrs["config"] = json.dumps(
            {
                "opts": cfg.opts,
                "names": cfg.names,
                "start": cfg.start,
                "bounds": cfg.bounds,
                "targets": cfg.targets,
                "twin": cfg.twin,
            },
            default=str,
        )
        f.attrs["result"] = json.dumps(result, default=str)
        f.attrs["trajectory"] = json.dumps(traj, default=float)  # what --resume continues from
        f.attrs["evaluations"] = json.dumps(evaluations or [], default=float)  # and within an iteration
        f.create_dataset("iteration", data=[r["iteration"] for r in traj])
        f.create_dataset("loss", data=[r["loss"] for r in traj])
        f.create_dataset("simulations", data=[r["simulations"] for r in traj])
        f.create_dataset("wall_s", data=[r["wall_s"] for r in traj])
        g = f.create_group("parameters")
        for n in cfg.names:
            g.create_dataset(n, data=[r["params"][n] for r in traj])
        g = f.create_group("means")
        for t in cfg.targets:
            g.create_dataset(t["name"], data=[r["means"][t["name"]] for r in traj]).attrs["target"] = t["value"]
    if traj:
        plot(out, cfg, traj, result)


def plot(out: pathlib.Path, cfg: Config, traj: list, result: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(cfg.names)
    plane = n == 2  # two parameters: also their plane (the path, truth, 1σ ellipse)
    fig, axes = plt.subplots(1, n + 1 + plane, figsize=(4 * (n + 1 + plane), 3.4))
    sims = [r["simulations"] for r in traj]
    unc = result.get("uncertainty")
    best = min(traj, key=lambda r: r["loss"])  # the point the uncertainty is of
    for ax, name in zip(axes, cfg.names):
        ax.plot(sims, [r["params"][name] for r in traj], "o-", label="gradient")
        if unc:  # the best point with its linearised 1σ (parameter_uncertainty)
            ax.errorbar(
                [best["simulations"]],
                [best["params"][name]],
                yerr=[unc["sigma"][name]],
                fmt="s",
                color="C3",
                capsize=4,
                label="best ± 1σ (sampling)",
            )
        if cfg.twin and name in cfg.twin["truth"]:
            ax.axhline(cfg.twin["truth"][name], color="k", ls=":", label="truth")
        ax.set_xlabel("simulations")
        ax.set_ylabel(name)
        ax.legend(fontsize=7)
    if plane:
        ax, (a, b) = axes[n], cfg.names
        ax.plot([r["params"][a] for r in traj], [r["params"][b] for r in traj], "o-", label="iterates")
        ax.plot([traj[0]["params"][a]], [traj[0]["params"][b]], "o", color="C0", mfc="w", label="start")
        if cfg.twin and a in cfg.twin["truth"] and b in cfg.twin["truth"]:
            ax.plot([cfg.twin["truth"][a]], [cfg.twin["truth"][b]], "k*", ms=10, label="truth")
        if unc:
            sa, sb, c = unc["sigma"][a], unc["sigma"][b], unc["correlation"][0][1]
            w, v = np.linalg.eigh(np.asarray([[sa * sa, c * sa * sb], [c * sa * sb, sb * sb]]))
            t = np.linspace(0, 2 * np.pi, 100)
            ell = v @ (np.sqrt(np.maximum(w, 0))[:, None] * np.vstack([np.cos(t), np.sin(t)]))
            ax.plot(best["params"][a] + ell[0], best["params"][b] + ell[1], color="C3", label="best, 1σ (sampling)")
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        ax.legend(fontsize=7)
    ax = axes[-1]
    ax.semilogy(sims, [r["loss"] for r in traj], "o-", label="gradient")
    for bname, d in (result.get("baselines") or {}).items():
        h = np.asarray(d["history"])
        if len(h):
            ax.semilogy(h[:, 0], np.minimum.accumulate(h[:, 1]), "-", label=f"{bname} (best so far)")
    if result.get("noise_floor_loss"):
        ax.axhline(result["noise_floor_loss"], color="k", ls=":", label="noise floor (loss expected at the truth)")
    ax.set_xlabel("simulations")
    ax.set_ylabel("loss")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=120)
    plt.close(fig)
