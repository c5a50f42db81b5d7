"""Draw the validation summary figure from a results file of `ibmdem validate --record FILE`.

    ibmdem validate --record docs/validation_results.json          # the default tier (~30 min, 2 cores)
    ibmdem validate bed-ergun-1ms bed-umf --record docs/validation_results.json   # add cases by name
    python experiments/validation_summary.py docs/validation_results.json --out docs/figures/validation_summary.png

One bar per metric: |measured − reference| / tolerance (a relative error for relative tolerances),
so every bar left of 1 passes; metrics printed as information (a correlation that independent
evidence contradicts) are grey and do not count. Bound metrics (reference 0) show value / bound.
"""

from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np


def metric_ratio(m: dict) -> float:
    err = abs(m["value"] - m["reference"])
    if m["tolerance_kind"] == "relative" and m["reference"] != 0:
        err /= abs(m["reference"])
    return err / m["tolerance"] if m["tolerance"] > 0 else (0.0 if err == 0 else np.inf)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", help="the JSON file of `ibmdem validate --record`")
    ap.add_argument("--out", default="docs/figures/validation_summary.png")
    a = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    doc = json.loads(pathlib.Path(a.results).read_text())
    labels, ratios, colours = [], [], []
    for c in doc["cases"]:
        for k, m in c["metrics"].items():
            labels.append(f"{c['case']}: {k}")
            r = metric_ratio(m)
            ratios.append(min(r, 3.0))
            colours.append("0.6" if m.get("info") else ("tab:green" if m["passed"] else "tab:red"))
    fig, ax = plt.subplots(figsize=(8, 0.18 * len(labels) + 1.2))
    y = np.arange(len(labels))[::-1]
    ax.barh(y, np.maximum(ratios, 1e-3), color=colours)
    ax.axvline(1.0, color="k", lw=0.8)
    ax.set_yticks(y, labels, fontsize=6)
    ax.set_xlim(0, 3.0)
    ax.set_ylim(-0.7, len(labels) - 0.3)
    ax.set_xlabel("|error| / tolerance (passes left of 1; grey: information only; clipped at 3)")
    dates = sorted({c["date"] for c in doc["cases"]})
    ax.set_title(f"{len(doc['cases'])} validation cases, {len(labels)} metrics ({dates[0]}–{dates[-1]})", fontsize=9)
    fig.tight_layout()
    pathlib.Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=130)
    print(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
