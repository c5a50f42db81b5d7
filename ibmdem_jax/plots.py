"""Figures of a run file: packing views with the true cylinder outlines, and the height / energy
history (``ibmdem plot RUN.h5``)."""
from __future__ import annotations

import pathlib

import h5py
import numpy as np


def _rotation_matrices(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def _cross2(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _convex_hull(p: np.ndarray) -> np.ndarray:
    """Monotone-chain convex hull of 2-D points (counter-clockwise)."""
    p = p[np.lexsort((p[:, 1], p[:, 0]))]

    def half(pts):
        out = []
        for q in pts:
            while len(out) >= 2 and _cross2(out[-1] - out[-2], q - out[-2]) <= 0:
                out.pop()
            out.append(q)
        return out[:-1]
    return np.array(half(p) + half(p[::-1]))


def cylinder_outline(centre, R, diameter, length, axes=(0, 2), n=48) -> np.ndarray:
    """Silhouette of a solid cylinder projected on the plane of ``axes``: the convex hull of its two
    end circles (exact for a cylinder)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], 1) * (diameter / 2)
    pts = np.concatenate([ring + [0, 0, length / 2], ring - [0, 0, length / 2]]) @ R.T + centre
    return _convex_hull(pts[:, list(axes)])


def plot_packing(ax, pos, quat, diameter, length, kind, axes=(0, 2), colour_by=None):
    """Draw the bodies' silhouettes on ``axes`` (mm), coloured by depth (mm) or by ``colour_by``
    (per body, as given); returns the PolyCollection."""
    from matplotlib.collections import PolyCollection
    Rs = _rotation_matrices(quat)
    if kind == "sphere":
        t = np.linspace(0, 2 * np.pi, 40)
        polys = [np.stack([c[axes[0]] + diameter / 2 * np.cos(t), c[axes[1]] + diameter / 2 * np.sin(t)], 1) for c in pos]
    else:
        polys = [cylinder_outline(c, R, diameter, length, axes) for c, R in zip(pos, Rs)]
    depth_axis = ({0, 1, 2} - set(axes)).pop()
    order = np.argsort(pos[:, depth_axis])[::-1]  # draw far bodies first
    col = PolyCollection([np.asarray(polys[i]) * 1e3 for i in order], edgecolors="k", linewidths=0.5,
                         array=(pos[:, depth_axis] * 1e3 if colour_by is None else np.asarray(colour_by))[order],
                         cmap="viridis", alpha=0.9)
    ax.add_collection(col)
    return col


def plot_run(path, out_dir="figures", t0: float | None = None) -> list[str]:
    """Packing views and the history of a run; for a coupled (bed) run also the bed report
    (:mod:`ibmdem_jax.bed_report`, averaging after ``t0``: default 0.3 s or a third of the run). A sweep
    file (member axis) gets the sweep figures instead (:func:`sweep_report.plot`)."""
    from . import sweep_report
    if sweep_report.is_sweep(path):
        return sweep_report.plot(path, out_dir, t0)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import tomllib
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "r") as f:
        t = f["time"][:]
        pos = f["particles/position"][-1].astype(float)
        quat = f["particles/orientation"][-1].astype(float)
        diag = {k: f["diagnostics"][k][:] for k in f["diagnostics"]}
        scene = tomllib.loads(f.attrs.get("scene", ""))
    par = scene.get("particles", {})
    dom = scene.get("domain", {})
    d = par.get("diameter", 0.01)
    length = par.get("length", d)
    kind = par.get("shape", "cylinder")
    size = np.asarray(dom.get("size", [pos[:, 0].max(), pos[:, 1].max(), pos[:, 2].max()]))
    stem = pathlib.Path(path).stem
    files = []
    zmax = max(pos[:, 2].max() + d, diag.get("bed_height", [0])[-1] * 1.3, 0.02)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 5), gridspec_kw={"width_ratios": [size[0], max(size[1], 0.03)]})
    c = plot_packing(a1, pos, quat, d, length, kind, axes=(0, 2))
    plot_packing(a2, pos, quat, d, length, kind, axes=(1, 2))
    H = diag["bed_height"][-1] if "bed_height" in diag else None
    for ax, w, lab in ((a1, size[0], "x (mm)"), (a2, size[1], "y (mm)")):
        ax.set_xlim(0, w * 1e3)
        ax.set_ylim(0, zmax * 1e3)
        ax.set_aspect("equal")
        ax.set_xlabel(lab)
        if H is not None:
            ax.axhline(H * 1e3, color="r", ls="--", lw=1)
    a1.set_ylabel("z (mm)")
    a1.set_title(f"front view (x–z), t = {t[-1]:.3f} s, {len(pos)} bodies; H = {H * 1e3:.1f} mm (red)")
    a2.set_title("side (y–z)")
    fig.colorbar(c, ax=a2, label="depth (mm)")
    fig.tight_layout()
    fn = out / f"{stem}_packing.png"
    fig.savefig(fn, dpi=130)
    plt.close(fig)
    files.append(str(fn))

    coupled = "pressure_drop" in diag
    fig, axes = plt.subplots(3 if coupled else 2, 1, figsize=(7, 8.5 if coupled else 6), sharex=True)
    b1, b2 = axes[0], axes[-1]
    b1.plot(t, diag["bed_height"] * 1e3)
    b1.set_ylabel("bed height 2⟨z⟩ (mm)")
    if coupled:   # coupled scenes: the pressure drop between the plenum and the upper tap
        axes[1].plot(t, diag["pressure_drop"], lw=0.8)
        axes[1].set_ylabel("pressure drop (Pa)")
    b2.semilogy(t, np.maximum(diag["kinetic_energy"], 1e-12), label="translational")
    b2.semilogy(t, np.maximum(diag["rotational_energy"], 1e-12), label="rotational")
    b2.set_ylabel("kinetic energy (J)")
    b2.set_xlabel("t (s)")
    b2.legend()
    fig.tight_layout()
    fn = out / f"{stem}_history.png"
    fig.savefig(fn, dpi=130)
    plt.close(fig)
    files.append(str(fn))
    if coupled:
        from .bed_report import analyse
        rep = analyse(path, out, t0=min(0.3, t[-1] / 3) if t0 is None else t0, name=stem)
        files += rep["figures"] + [str(out / f"{stem}_report.json")]
    return files
