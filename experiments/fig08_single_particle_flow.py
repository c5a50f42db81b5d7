"""Seed Fig. 8: streamlines of the gas flow past the fixed L = D cylinder at a low and a moderate Re.

    python experiments/fig08_single_particle_flow.py [--quick] [--out experiments/out]
        [--re 5,50] [--dp-over-dx 15] [--t-end 8,10]

Set-up as experiments/fig07_drag_vs_resolution.py (nondimensional D = U = ρ = 1, ν = 1/Re, uniform
inlet at z = 0, pressure outlet, free-slip lateral walls): full: 5D × 5D × 10D channel, cylinder
centre 3D above the inlet, d_p/Δ = 15 (the seed's choice); ``--quick``: 4D × 4D × 8D, 2.5D, d_p/Δ =
10. The cylinder axis lies across the flow along y, so the x–z mid-plane (y = width/2) cuts it
through its circular section, the classic cylinder-wake view. One particle, centred (no sub-cell
offset), run from uniform flow to ``--t-end`` D/U (steady at both Re; the drag over the last 30 %
is reported with its drift). The face velocities of the final state are averaged to cell centres
(boundary faces from the boundary conditions: zero normal velocity on the slip walls, U at the
inlet), linearly interpolated to y = width/2 and drawn with ``matplotlib.streamplot``. The
recirculation length L_r/D is the distance from the rear surface to the last point on the wake
axis where the axial velocity is negative (0 when there is no reversed flow).

Writes fig08.png and fig08.json (resolution, Re, simulated time, steps, wall time, compile time,
C_D, recirculation length).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

from ibmdem_jax.studies.fixed_particle import Channel, drag_coefficient, initial_states, run_history  # noqa: E402

# body z (cylinder axis) -> lab y: rotation by -90° about x
AXIS_Y = np.array([math.cos(-math.pi / 4), math.sin(-math.pi / 4), 0.0, 0.0])


def centre_velocity(u: np.ndarray, inlet: float) -> np.ndarray:
    """Face velocity (3, nx, ny, nz) -> cell-centre velocity (3, nx, ny, nz). Component d at index k
    lives on the face (k + 1) h along axis d; the face at 0 is a boundary face (0 on the lateral
    slip walls, ``inlet`` at z = 0)."""
    out = []
    for d in range(3):
        lo = np.take(u[d], [0], axis=d) * 0.0 + (inlet if d == 2 else 0.0)
        padded = np.concatenate([lo, u[d]], axis=d)
        a = np.take(padded, np.arange(0, u.shape[d + 1]), axis=d)
        b = np.take(padded, np.arange(1, u.shape[d + 1] + 1), axis=d)
        out.append(0.5 * (a + b))
    return np.stack(out)


def mid_plane(uc: np.ndarray, h: float, y: float) -> np.ndarray:
    """Cell-centre field (3, nx, ny, nz) linearly interpolated to the plane y -> (3, nx, nz)."""
    s = y / h - 0.5
    j = int(np.floor(s))
    w = s - j
    return (1.0 - w) * uc[:, :, j, :] + w * uc[:, :, j + 1, :]


def recirculation_length(w_axis: np.ndarray, z: np.ndarray, z_rear: float) -> float:
    """Rear surface -> last reversed-flow point on the wake axis (linear zero crossing), in D."""
    behind = z > z_rear
    neg = np.nonzero(behind & (w_axis < 0))[0]
    if not len(neg):
        return 0.0
    k = neg[-1]
    if k + 1 < len(z):
        z0 = z[k] + (z[k + 1] - z[k]) * (-w_axis[k]) / (w_axis[k + 1] - w_axis[k])
    else:
        z0 = z[k]
    return float(z0 - z_rear)


def run_case(ch: Channel, t_end: float):
    t0 = time.perf_counter()
    static, params = ch.build()
    states = initial_states(ch, static, params, [(0.0, 0.0, 0.0)], orientation=AXIS_Y)
    states, t_a, f_a, _, _, n_a = run_history(static, params, states, 1e-9, chunk=100)
    compile_s = time.perf_counter() - t0
    states, t_b, f_b, _, wall, n_b = run_history(static, params, states, t_end, chunk=100)
    t = np.concatenate([t_a, t_b], 1)[0]
    cd = drag_coefficient(np.concatenate([f_a, f_b], 1)[0, :, 2], 1.0)  # A = D·L = 1 (axis across)
    m = t >= 0.7 * t[-1]
    idx = np.nonzero(m)[0]
    half = len(idx) // 2
    drift = (cd[idx[half:]].mean() - cd[idx[:half]].mean()) / cd[idx[half:]].mean()
    u = np.asarray(states.fluid.u[0], float)
    return u, {
        "t_end": float(t[-1]),
        "steps": int(n_a + n_b),
        "wall_s": compile_s + wall,
        "compile_s": compile_s,
        "run_wall_s": wall,
        "cd": float(cd[m].mean()),
        "cd_drift_rel": float(drift),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out"))
    ap.add_argument("--re", default="5,50", help="comma list of Re on D")
    ap.add_argument("--dp-over-dx", type=float, default=None, help="default 15 (quick: 10)")
    ap.add_argument("--t-end", default="8,10", help="D/U per Re (one value: the same for all)")
    a = ap.parse_args(argv)
    geo = dict(width=4.0, length=8.0, upstream=2.5) if a.quick else dict(width=5.0, length=10.0, upstream=3.0)
    n = a.dp_over_dx or (10.0 if a.quick else 15.0)
    res = [float(r) for r in a.re.split(",")]
    tends = [float(t) for t in a.t_end.split(",")]
    tends = tends * len(res) if len(tends) == 1 else tends
    os.makedirs(a.out, exist_ok=True)
    t_start = time.perf_counter()
    cases, fields = [], []
    for re, t_end in zip(res, tends):
        ch = Channel(n, re, shape="cylinder", lateral="slip", **geo)
        u, info = run_case(ch, t_end)
        uc = centre_velocity(u, ch.inlet_velocity)
        plane = mid_plane(uc, ch.h, 0.5 * ch.width)
        nx, _, nz = ch.cells()
        x = (np.arange(nx) + 0.5) * ch.h
        z = (np.arange(nz) + 0.5) * ch.h
        ix = 0.5 * ch.width / ch.h - 0.5  # wake axis x = width / 2 (between cells if even)
        i0 = int(np.floor(ix))
        wx = ix - i0
        w_axis = (1 - wx) * plane[2, i0] + wx * plane[2, i0 + 1]
        lr = recirculation_length(w_axis, z, ch.upstream + 0.5)
        info.update(
            {
                "reynolds": re,
                "dp_over_dx": n,
                "cells": int(np.prod(ch.cells())),
                "recirculation_length_D": lr,
                "min_axial_velocity_on_wake_axis": float(w_axis[z > ch.upstream + 0.5].min()),
            }
        )
        cases.append(info)
        fields.append((x, z, plane, ch))
        print(
            f"Re = {re:g}: d_p/dx = {n:g}, t = {info['t_end']:.2f}, steps {info['steps']}, wall {info['wall_s']:.1f} s "
            f"(compile {info['compile_s']:.1f}), C_D = {info['cd']:.4f} (drift {info['cd_drift_rel']:+.1e}), "
            f"L_r = {lr:.3f} D",
            flush=True,
        )
    wall_total = time.perf_counter() - t_start
    out = {
        "case": "fig08_single_particle_flow",
        "quick": a.quick,
        "dp_over_dx": n,
        "channel": {
            "shape": "cylinder L = D",
            "axis": "across the flow, along y",
            "lateral": "slip",
            **{k + "_D": v for k, v in geo.items()},
        },
        "plane": "x-z mid-plane y = width/2, cell-centre velocities",
        "cd_area": "D L = 1 (projected, axis across)",
        "cases": cases,
        "wall_s_total": wall_total,
        "device": str(jax.devices()[0]),
    }
    with open(os.path.join(a.out, "fig08.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    plot(fields, cases, os.path.join(a.out, "fig08.png"))
    print(f"wrote {a.out}/fig08.json, fig08.png; total {wall_total:.1f} s")


def plot(fields, cases, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    fig, axs = plt.subplots(1, len(fields), figsize=(3.6 * len(fields), 6.0), squeeze=False)
    for ax, (x, z, plane, ch), c in zip(axs[0], fields, cases):
        zc = ch.upstream
        sel = (z > zc - 1.5) & (z < zc + 4.0)
        speed = np.hypot(plane[0], plane[2])[:, sel].T
        pc = ax.pcolormesh(x, z[sel], speed, shading="auto", cmap="viridis", vmin=0, vmax=1.4)
        fig.colorbar(pc, ax=ax, shrink=0.6, label="|u| / U (x–z components)")
        ax.streamplot(
            x, z[sel], plane[0][:, sel].T, plane[2][:, sel].T, density=1.6, color="w", linewidth=0.6, arrowsize=0.6
        )
        ax.add_patch(Circle((0.5 * ch.width, zc), 0.5, facecolor="0.6", edgecolor="r", lw=1.2, zorder=5))
        if c["recirculation_length_D"] > 0:
            ax.plot([0.5 * ch.width] * 2, [zc + 0.5, zc + 0.5 + c["recirculation_length_D"]], "r--", lw=1)
        ax.set_aspect("equal")
        ax.set_xlim(x[0], x[-1])
        ax.set_title(
            f"Re = {c['reynolds']:g}, d_p/Δ = {c['dp_over_dx']:g}\nt = {c['t_end']:.1f} D/U, "
            f"L_r = {c['recirculation_length_D']:.2f} D",
            fontsize=9,
        )
        ax.set_xlabel("x / D")
        ax.set_ylabel("z / D (flow upward)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    main()
