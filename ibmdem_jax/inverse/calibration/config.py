"""The calibration config: its keys, validation (a file or a table), and the transform to the unconstrained u."""

from __future__ import annotations

import dataclasses
import pathlib
import tomllib

import numpy as np

from ibmdem_jax.scene import schema
from ibmdem_jax.scene import build as scenes
from ibmdem_jax.errors import SceneError


CALIBRATABLE = {
    "contact.restitution": "restitution",
    "contact.friction_pp": "friction_pp",
    "contact.friction_pw": "friction_pw",
    "contact.k_n": "k_n",
    "contact.k_t": "k_t",
}
DEFAULT_BOUNDS = {
    "contact.restitution": (0.05, 0.99),
    "contact.friction_pp": (0.02, 2.0),
    "contact.friction_pw": (0.02, 2.0),
    "contact.k_n": (50.0, 1e5),
    "contact.k_t": (20.0, 1e5),
}
KEYS = {
    "parameters": schema.Key("list", schema.REQUIRED, doc="parameters to calibrate"),
    "start": schema.Key("str", None, doc="table {parameter = start value}"),
    "bounds": schema.Key("str", None, doc="table {parameter = [lo, hi]}"),
    "seeds": schema.Key("int", 8, 1, 4096, doc="replicas per evaluation"),
    "seed_velocity": schema.Key("float", 0.05, 0.0, 100.0, lo_open=True, doc="m/s, uniform ± per component"),
    "horizon": schema.Key("float", 0.45, 0.0, 100.0, lo_open=True, doc="simulated seconds of each pour"),
    "estimator": schema.Key("choice", "windowed", choices=("windowed", "fd"), doc="gradient estimator"),
    "window": schema.Key("int", 200, 1, 10**7, doc="steps per window (windowed)"),
    "gradient_seeds": schema.Key("int", 4, 1, 4096, doc="replicas of the windowed gradient"),
    "fd_step": schema.Key("float", 0.05, 0.0, 1.0, lo_open=True, doc="relative step (fd)"),
    "optimizer": schema.Key("str", "gauss-newton", doc="gauss-newton or an optax optimiser name"),
    "learning_rate": schema.Key("float", 1.0, 0.0, 100.0, lo_open=True, doc="step scale"),
    "max_step": schema.Key("float", 1.0, 0.0, 100.0, lo_open=True, doc="largest step in the unconstrained u"),
    "damping": schema.Key("float", 1e-3, 0.0, 1e6, doc="Levenberg damping λ (gauss-newton)"),
    "iterations": schema.Key("int", 12, 1, 10000, doc="gradient iterations at most"),
    "tolerance": schema.Key("float", 1e-4, 0.0, 1e6, doc="stop when the loss is below this"),
    "baselines": schema.Key("bool", False, doc="also run CMA-ES and Nelder–Mead on the same loss"),
    "baseline_budget": schema.Key("int", 600, 1, 10**7, doc="simulations each baseline may use"),
    "output": schema.Key("str", "calibration.h5", doc="trajectory file (relative to the working directory)"),
}
DEM_OBSERVABLES = ("bed_height", "surface_height")
UNIT = {"pressure_drop_std": (1.0, "Pa"), "mean_abs_omega": (1.0, "rad/s")}  # (scale, unit) for messages; else mm
BED_OBSERVABLES = ("bed_height", "pressure_drop_std", "mean_abs_omega")
TARGET_KEYS = {
    "scene": schema.Key("str", schema.REQUIRED, doc="scene file, relative to the config"),
    "observable": schema.Key(
        "choice",
        "bed_height",
        choices=("bed_height", "surface_height", "pressure_drop_std", "mean_abs_omega"),
        doc="pour: at the end of the horizon; bed: time mean over the window",
    ),
    "horizon": schema.Key("float", None, 0.0, 100.0, lo_open=True, doc="s simulated (default calibration.horizon)"),
    "seeds": schema.Key("int", None, 1, 4096, doc="replicas per evaluation (default calibration.seeds)"),
    "average_from": schema.Key(
        "float", None, 0.0, 100.0, doc="s: start of a bed target's time mean (default: bed report rule)"
    ),
    "value": schema.Key("float", None, -1e6, 1e6, doc="measured value (SI); omit with [twin]"),
    "weight": schema.Key("float", 1.0, 0.0, 1e6, lo_open=True, doc="loss weight"),
    "name": schema.Key("str", None, doc="label (default scene:observable)"),
}


@dataclasses.dataclass
class Config:
    opts: dict
    names: list
    start: dict
    bounds: dict
    targets: list
    twin: dict | None
    base_dir: pathlib.Path


def _table(name, v):
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise SceneError(f"{name}: expected a table {{parameter = ...}}, got {v!r}")
    return v


def load_config(path, target_overrides: list[str] | None = None) -> Config:
    """Validate a calibration config file; errors name the key (:func:`config_from_dict`)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise SceneError(f"calibration config not found: {path}")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: not valid TOML: {exc}") from None
    return config_from_dict(raw, path.parent, target_overrides)


def config_from_dict(raw: dict, base_dir=".", target_overrides: list[str] | None = None) -> Config:
    """A calibration config from a table with a config file's sections (``{"calibration": {...},
    "targets": [{...}], "twin": {...}}``), validated as a file is; target scenes are files relative
    to ``base_dir``. ``run(config_from_dict(...), out)`` calibrates from Python."""
    base_dir = pathlib.Path(base_dir)
    for sec in raw:
        if sec not in ("calibration", "targets", "twin"):
            raise SceneError(f"unknown section [{sec}]; allowed: [calibration], [[targets]], [twin]")
    cal = raw.get("calibration")
    if not isinstance(cal, dict):
        raise SceneError("missing section [calibration]")
    opts = schema.check_table("calibration", KEYS, cal, skip=("start", "bounds"))
    names = list(opts["parameters"])
    if not names:
        raise SceneError("calibration.parameters: give at least one parameter")
    for n in names:
        if n not in CALIBRATABLE:
            raise SceneError(f"calibration.parameters: {n!r} cannot be calibrated; allowed: {', '.join(CALIBRATABLE)}")
    start = _table("calibration.start", cal.get("start"))
    bounds = {n: tuple(DEFAULT_BOUNDS[n]) for n in names}
    for n, b in _table("calibration.bounds", cal.get("bounds")).items():
        if n not in names:
            raise SceneError(f"calibration.bounds.{n}: not a calibrated parameter ({', '.join(names)})")
        if not (isinstance(b, list) and len(b) == 2 and all(isinstance(x, (int, float)) for x in b) and b[0] < b[1]):
            raise SceneError(f"calibration.bounds.{n}: expected [lo, hi] with lo < hi, got {b!r}")
        spec = schema.SCHEMA["contact"][n.split(".", 1)[1]]
        for x in b:
            schema.check_value(f"calibration.bounds.{n}", spec, float(x))
        bounds[n] = (float(b[0]), float(b[1]))
    for n, v in start.items():
        if n not in names:
            raise SceneError(f"calibration.start.{n}: not a calibrated parameter ({', '.join(names)})")
        lo, hi = bounds[n]
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not (lo < v < hi):
            raise SceneError(f"calibration.start.{n}: {v!r} is outside its bounds ({lo:g}, {hi:g})")
    targets = raw.get("targets") or []
    if not isinstance(targets, list) or not targets:
        raise SceneError("missing [[targets]]: at least one target (scene, observable, value)")
    tg = []
    for i, t in enumerate(targets):
        if not isinstance(t, dict):
            raise SceneError(f"targets[{i}] must be a table")
        d = schema.check_table(f"targets[{i}]", TARGET_KEYS, t)
        if not (base_dir / d["scene"]).is_file():
            raise SceneError(f"targets[{i}].scene: file not found: {base_dir / d['scene']}")
        d["name"] = d["name"] or f"{pathlib.Path(d['scene']).stem}:{d['observable']}"
        d["horizon"] = d["horizon"] or opts["horizon"]
        d["seeds"] = d["seeds"] or opts["seeds"]
        raw_scene, _ = scenes.read(base_dir / d["scene"])
        d["coupled"] = raw_scene.get("fluid") is not None
        allowed = BED_OBSERVABLES if d["coupled"] else DEM_OBSERVABLES
        kind = "a fluidized-bed (coupled)" if d["coupled"] else "a DEM-only"
        if d["observable"] not in allowed:
            raise SceneError(
                f"targets[{i}].observable: {d['observable']!r} is not defined for {kind} scene; "
                f"allowed: {', '.join(allowed)}"
            )
        if d["coupled"]:
            if d["average_from"] is None:
                from ibmdem_jax.report.bed import default_t0

                d["average_from"] = default_t0(d["horizon"])
            if not d["average_from"] < d["horizon"]:
                raise SceneError(
                    f"targets[{i}].average_from: {d['average_from']:g} s must be below the target's "
                    f"horizon ({d['horizon']:g} s)"
                )
        elif d["average_from"] is not None:
            raise SceneError(
                f"targets[{i}].average_from: only for fluidized-bed (coupled) scenes; "
                f"{d['scene']} is DEM-only (its observable is taken at the end of the horizon)"
            )
        tg.append(d)
    for item in target_overrides or []:
        if "=" not in item:
            raise SceneError(f"--target expects name=value, got {item!r}")
        key, val = item.split("=", 1)
        hits = [t for t in tg if t["name"] == key or t["observable"] == key or f"{t['observable']}_mm" == key]
        if not hits:
            raise SceneError(f"--target {key}: no target of that name; targets: {', '.join(t['name'] for t in tg)}")
        try:
            v = float(val)
        except ValueError:
            raise SceneError(f"--target {key}: {val!r} is not a number") from None
        for t in hits:
            t["value"] = v / 1e3 if key.endswith("_mm") else v
    twin = raw.get("twin")
    if twin is not None:
        for k in twin:
            if k not in ("truth", "seeds"):
                raise SceneError(f"unknown key twin.{k}; allowed keys: truth, seeds")
        twin = {
            "truth": _table("twin.truth", twin.get("truth")),
            "seeds": schema.check_value("twin.seeds", schema.Key("int", 16, 1, 4096), twin.get("seeds", 16)),
        }
        for n in twin["truth"]:
            if n not in CALIBRATABLE:
                raise SceneError(f"twin.truth.{n}: not a contact parameter ({', '.join(CALIBRATABLE)})")
    if opts["estimator"] == "windowed" and "contact.restitution" in names and any(not t["coupled"] for t in tg):
        import warnings

        warnings.warn(
            "calibration: the windowed estimator's restitution slope of a pour was measured with the "
            "wrong sign (docs/calibration.md, the unresolved-bed twin); use estimator = 'fd' to "
            "calibrate contact.restitution from pours",
            stacklevel=2,
        )
    missing = [t["name"] for t in tg if t["value"] is None]
    if missing and twin is None:
        raise SceneError(f"targets {missing} have no value: give targets[].value, --target NAME=VALUE or a [twin]")
    return Config(
        opts,
        names,
        {n: float(start.get(n, np.sqrt(bounds[n][0] * bounds[n][1]))) for n in names},
        bounds,
        tg,
        twin,
        base_dir,
    )


# --- transforms ---------------------------------------------------------------------------------------


def to_u(p: dict, cfg: Config) -> np.ndarray:
    out = []
    for n in cfg.names:
        lo, hi = cfg.bounds[n]
        x = np.clip((p[n] - lo) / (hi - lo), 1e-9, 1 - 1e-9)
        out.append(np.log(x / (1 - x)))
    return np.asarray(out)


def from_u(u, cfg: Config) -> dict:
    return {
        n: float(lo + (hi - lo) / (1 + np.exp(-x)))
        for n, x, (lo, hi) in zip(cfg.names, np.asarray(u, float), (cfg.bounds[n] for n in cfg.names))
    }


def dp_du(u, cfg: Config) -> np.ndarray:
    s = 1 / (1 + np.exp(-np.asarray(u, float)))
    return np.asarray([(cfg.bounds[n][1] - cfg.bounds[n][0]) for n in cfg.names]) * s * (1 - s)


# --- ensembles -------------------------------------------------------------------------------------------
