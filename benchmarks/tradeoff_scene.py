"""The speed/accuracy trade on the paper's scene: one table and one plot from three sweeps.

    mcaframe sweep sweeps/study/tradeoff.toml         --out out/tradeoff
    mcaframe sweep sweeps/study/sensitivity.toml      --out out/sensitivity
    mcaframe sweep sweeps/study/mesh_convergence.toml --out out/mesh
    python benchmarks/tradeoff_scene.py --tradeoff out/tradeoff --sensitivity out/sensitivity \\
        --mesh out/mesh [--png tradeoff_scene.png]

Every setting is probed at the same three adhesion stresses (0.3, 0.6, 0.9 sigma_b) of the
default recipe (d = 25 um, K_e = 1.2 GPa, mu = 0).  The quantity users measure is the wear
regime, so the error of a setting is counted against the reference setting of its knob (the
finest one, or for a model choice the one named below), probe by probe:

* ``labels``: how many of the 3 probes get a different regime (wear_depth rule);
* ``worn``: the sum over the probes of |worn mass - reference worn mass|, in micrograms;
* ``bonds``: the sum over the probes of |broken bonds - reference|;
* the largest |energy residual| of the setting's probes; a run above the 2 % bound ends
  ``unverified`` and its regime is marked "?" (it is counted, not hidden).

The cost is the stepping wall time (``run.wall_time_s`` of each summary, the kernel compile
excluded), summed over the probes, relative to the reference; the element-steps ratio is exact
and given beside it, because wall times on a shared machine drift.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

# knob -> (source, case column value or element size, reference case)
KNOBS = {
    "time step": ("tradeoff", ["dt_factor 0.4", "default", "dt_factor 0.1"], "dt_factor 0.1"),
    "mean-stress sweeps": ("tradeoff", ["1 mean-stress sweep", "default", "4 mean-stress sweeps"],
                           "4 mean-stress sweeps"),
    # ("float32 storage": the case's name in tradeoff.toml before run.precision = "mixed")
    "precision": ("tradeoff", ["float32", "float32 storage", "mixed", "default"], "default"),
    "preset": ("tradeoff", ["preset fast", "default", "preset accurate"], "preset accurate"),
    "element size": ("mesh", ["50 um", "25 um", "12.5 um"], "12.5 um"),
    "sliding velocity": ("sensitivity", ["default", "V / 2"], "V / 2"),
    "damping (a model choice; reference 0.05)": ("sensitivity", ["damping 0.05", "default",
                                                                 "damping 0.2"], "damping 0.05"),
}
LABEL = {"default": "default", "25 um": "d = 25 um (default)", "50 um": "d = 50 um",
         "12.5 um": "d = 12.5 um"}


def _rows(folder: Path) -> list[dict]:
    with open(folder / "runs.csv", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _case(row: dict, source: str) -> str:
    if source == "mesh":
        return row["scene.element_size"].replace("µ", "u").replace(" ", " ")
    return row["case"]


def _stepping(folder: Path, row: dict) -> tuple[float, float]:
    s = json.loads((folder / row["folder"] / "summary.json").read_text(encoding="utf-8"))
    run = s["run"]
    return float(run["wall_time_s"]), float(run["elements"]) * float(run["steps"])


def collect(dirs: dict[str, Path]) -> dict:
    """{source: {case: {stress: {label, worn_ug, bonds, wall, esteps, status}}}}"""
    out: dict = {}
    for source, folder in dirs.items():
        if folder is None:
            continue
        for r in _rows(folder):
            if r["status"] not in ("completed", "unverified"):
                continue
            wall, es = _stepping(folder, r)
            out.setdefault(source, {}).setdefault(_case(r, source), {})[r["laws.adhesion.stress"]] = {
                "label": r["regime"], "worn_ug": float(r["wear_mass_kg"] or 0) * 1e9,
                "bonds": int(float(r["broken_bonds"] or 0)), "wall": wall, "esteps": es,
                "unverified": r["status"] == "unverified",
                "residual": float(r.get("energy_residual") or "nan")}
    return out


def table(data: dict) -> list[dict]:
    rows = []
    for knob, (source, cases, ref) in KNOBS.items():
        got = data.get(source, {})
        if ref not in got:
            continue
        R = got[ref]
        for c in cases:
            if c not in got:
                continue
            C = got[c]
            probes = sorted(set(C) & set(R))
            if not probes:
                continue
            rows.append({
                "knob": knob, "setting": LABEL.get(c, c), "reference": LABEL.get(ref, ref),
                "probes": len(probes),
                # an unverified run (energy balance above 2 %) is marked with "?"
                "labels": [C[p]["label"][0].upper() + ("?" if C[p]["unverified"] else "")
                           for p in probes],
                "max_residual": max(abs(C[p]["residual"]) for p in probes),
                "labels_differ": sum(C[p]["label"] != R[p]["label"] for p in probes),
                "worn_diff_ug": sum(abs(C[p]["worn_ug"] - R[p]["worn_ug"]) for p in probes),
                "bonds_diff": sum(abs(C[p]["bonds"] - R[p]["bonds"]) for p in probes),
                "wall_ratio": sum(C[p]["wall"] for p in probes) / sum(R[p]["wall"] for p in probes),
                "esteps_ratio": (sum(C[p]["esteps"] for p in probes)
                                 / sum(R[p]["esteps"] for p in probes)),
            })
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| knob | setting | regimes at 0.3 / 0.6 / 0.9 σb | labels ≠ ref | Δ worn mass "
             "[µg] | Δ broken bonds | max energy residual | wall time ÷ ref | "
             "element-steps ÷ ref |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ref = "" if r["setting"] != r["reference"] else " (ref)"
        lines.append(f"| {r['knob']} | {r['setting']}{ref} | {' '.join(r['labels'])} | "
                     f"{r['labels_differ']} of {r['probes']} | {r['worn_diff_ug']:.2f} | "
                     f"{r['bonds_diff']} | {100 * r['max_residual']:.2g} % | "
                     f"{r['wall_ratio']:.2f} | {r['esteps_ratio']:.2f} |")
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    from matplotlib.figure import Figure
    fig = Figure(figsize=(7.5, 4.8))
    ax = fig.add_subplot()
    knobs = list(dict.fromkeys(r["knob"] for r in rows))
    markers = "osD^v<>"
    for k, m in zip(knobs, markers):
        rs = [r for r in rows if r["knob"] == k]
        ax.plot([r["wall_ratio"] for r in rs], [r["worn_diff_ug"] for r in rs], m + "-",
                label=k.split(" (")[0], alpha=0.8)
        for r in rs:
            if r["setting"] == r["reference"]:
                continue                      # every reference sits at (1, 0)
            ax.annotate(r["setting"].replace(" (default)", ""), (r["wall_ratio"], r["worn_diff_ug"]),
                        fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("cost: stepping wall time ÷ the knob's reference setting")
    ax.set_ylabel("error: Σ |Δ worn mass| over 3 σ0 probes [µg]")
    ax.annotate("every reference setting", (1.0, 0.0), fontsize=6, xytext=(-60, 8),
                textcoords="offset points")
    ax.set_title("Speed against accuracy on the paper's scene (d = 25 µm, K_e = 1.2 GPa, μ = 0)",
                 fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tradeoff", type=Path, required=True)
    ap.add_argument("--sensitivity", type=Path)
    ap.add_argument("--mesh", type=Path)
    ap.add_argument("--png", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    data = collect({"tradeoff": args.tradeoff, "sensitivity": args.sensitivity, "mesh": args.mesh})
    rows = table(data)
    print(markdown(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    if args.png:
        plot(rows, args.png)
        print(f"plot: {args.png}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
