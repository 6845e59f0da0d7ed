"""`zenav compare`: the study's comparison of its three estimation modes, as one report.

    zenav compare [--scenario NAME] [--seeds N] [--out DIR] [--variant NAME ...] [--set KEY=VALUE ...]

Runs the scenario once per `--drive-with` mode and seed, one after the other, each as its own
`zenav run` (python -m processes.supervisor run ... --out DIR/<scenario>/<mode>-s<seed>), then reads
the runs back and writes DIR/compare.json (every number), DIR/report.md and DIR/report.html (the same
tables, the figures embedded) and the figures as PNG:
- Table 1, per estimator in the run it drove: mean and RMS position and heading error against ground
  truth, max position error, ATE, RPE over 1 m, NEES (EKF);
- Table 2, per mode driving: mean and max deviation of ground truth from the plan, path length,
  smoothness, share of samples within 0.1/0.2/0.5 m, completion time, collisions, and the RMS error
  of the pose driven by (the estimate moved into the map frame by the mapper's map_odom);
- figures: trajectories (plan, ground truth, estimate) per mode; histograms of position and heading
  error per mode; bars of mean/max deviation, path length and completion time. With several seeds,
  every figure shows the mean and the spread (one standard deviation) over seeds.
A variant scenario (by default `high_noise` beside `study`, when it exists) is run the same way and
shown beside the main one.

ATE is the RMSE of position over ticks with no alignment (the start pose is known and shared, so
aligning would hide the drift being measured); `evo_ape tum ground_truth.tum ekf.tum` (no -a) gives
the same number from the TUM files. RPE is evo's: pairs of poses 1 m of ground-truth path apart,
translation part of (gt_i^-1 gt_j)^-1 (est_i^-1 est_j), RMSE; `evo_rpe tum ground_truth.tum ekf.tum
--delta 1 --delta_unit m --pairs_from_reference` gives the same number (evo's default pairs along
the estimate's path instead).
"""

from __future__ import annotations

import argparse
import base64
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from zenav.common.errors import ZenavError
from zenav.common.geometry import wrap_angle
from zenav.common.evaluation.metrics import read_tum
from zenav.common.protocol.topics import ESTIMATE_MODES

ROOT = Path(__file__).resolve().parents[1]
RPE_DELTA_M = 1.0
COLORS = {"ekf": "tab:green", "odom_only": "tab:blue", "dead_reckoning": "tab:purple"}
TABLE1 = [("mean_pos_err_m", "mean pos err [m]"), ("rms_pos_err_m", "RMS pos err [m]"),
          ("max_pos_err_m", "max pos err [m]"), ("mean_heading_err_rad", "mean hdg err [rad]"),
          ("rms_heading_err_rad", "RMS hdg err [rad]"), ("ate_m", "ATE [m]"), ("rpe_1m_m", "RPE 1 m [m]"),
          ("nees_mean", "NEES (3 dof)")]
TABLE2 = [("mean_dev_m", "mean dev [m]"), ("max_dev_m", "max dev [m]"), ("length_m", "path length [m]"),
          ("smoothness_rad", "smoothness [rad]"), ("within_0_1_pct", "within 0.1 m [%]"),
          ("within_0_2_pct", "within 0.2 m [%]"), ("within_0_5_pct", "within 0.5 m [%]"),
          ("completion_time_s", "completion [s]"), ("collisions", "collisions"),
          ("drive_pose_rms_m", "drive pose RMS err [m]")]


# ---- the figures of one run, from its folder --------------------------------------------------
def se2(poses: np.ndarray) -> np.ndarray:
    """(N, 3) (x, y, yaw) -> (N, 3, 3) homogeneous transforms world_from_base."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    T = np.zeros((len(poses), 3, 3))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 0, 2], T[:, 1, 2], T[:, 2, 2] = poses[:, 0], poses[:, 1], 1.0
    return T


def associate(t_ref: np.ndarray, t_est: np.ndarray, max_dt_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Indices (i_ref, i_est) of samples with the same stamp (within max_dt_s), as evo associates."""
    j = np.clip(np.searchsorted(t_est, t_ref), 0, len(t_est) - 1)
    jm = np.clip(j - 1, 0, len(t_est) - 1)
    j = np.where(np.abs(t_est[jm] - t_ref) < np.abs(t_est[j] - t_ref), jm, j)
    ok = np.abs(t_est[j] - t_ref) <= max_dt_s
    return np.nonzero(ok)[0], j[ok]


def ate_m(gt: np.ndarray, est: np.ndarray) -> float:
    """RMSE [m] of position, no alignment. gt, est: (N, 3) associated poses."""
    return float(np.sqrt(np.mean(np.sum((est[:, :2] - gt[:, :2]) ** 2, axis=1))))


def rpe_pairs(gt: np.ndarray, delta_m: float) -> list[tuple[int, int]]:
    """evo's filter_pairs_by_path (all_pairs=False): consecutive indices, from the first, delta_m of
    gt path apart."""
    steps = np.linalg.norm(np.diff(gt[:, :2], axis=0), axis=1)
    ids, run = [0], 0.0
    for i, d in enumerate(steps, start=1):
        run += d
        if run >= delta_m:
            ids.append(i)
            run = 0.0
    return list(zip(ids, ids[1:]))


def rpe_m(gt: np.ndarray, est: np.ndarray, delta_m: float = RPE_DELTA_M) -> float | None:
    """RMSE [m] of the translation of (gt_i^-1 gt_j)^-1 (est_i^-1 est_j) over rpe_pairs."""
    pairs = rpe_pairs(gt, delta_m)
    if not pairs:
        return None
    G, E = se2(gt), se2(est)
    i, j = np.array(pairs).T
    rel_g = np.linalg.inv(G[i]) @ G[j]
    rel_e = np.linalg.inv(E[i]) @ E[j]
    err = np.linalg.inv(rel_g) @ rel_e
    return float(np.sqrt(np.mean(np.sum(err[:, :2, 2] ** 2, axis=1))))


def read_run(run_dir: Path) -> dict:
    """A finished run: its summary, and per estimator the per-tick errors, ATE, RPE, trajectory."""
    from zenav.common.evaluation.summary import read_plans

    summary = json.loads((run_dir / "summary.json").read_text())
    t_gt, gt = read_tum(run_dir / "trajectories" / "ground_truth.tum")
    modes = {}
    for mode in ESTIMATE_MODES:
        f = run_dir / "trajectories" / f"{mode}.tum"
        if not f.exists():
            continue
        t_est, est = read_tum(f)
        i, j = associate(t_gt, t_est)
        g, e = gt[i], est[j]
        modes[mode] = {"pos_err": np.linalg.norm(e[:, :2] - g[:, :2], axis=1),
                       "heading_err": np.abs(wrap_angle(e[:, 2] - g[:, 2])),
                       "ate_m": ate_m(g, e), "rpe_1m_m": rpe_m(g, e), "xy": e[:, :2]}
    plans = read_plans(run_dir / "planner.mcap", "carter")
    return {"summary": summary, "gt_xy": gt[:, :2], "modes": modes,
            "plans_xy": [plan[:, :2] for _, plan in plans],
            "t_gt": t_gt, "gt": gt, "plans": plans}


def run_figures(run: dict) -> tuple[dict, dict]:
    """(Table 1 row of the driving estimator, Table 2 row of the drive) of one run."""
    s = run["summary"]
    mode = s["drive_with"]
    est = dict(s["estimation"].get(mode, {}))
    m = run["modes"].get(mode)
    if m is not None:
        est.update(ate_m=m["ate_m"], rpe_1m_m=m["rpe_1m_m"])
    if mode != "ekf":
        est["nees_mean"] = None
    drive = {k: s["path"].get(k) for k, _ in TABLE2 if k not in ("collisions", "drive_pose_rms_m")}
    # the pose the planner and controller drove by: the estimate moved by the mapper's map_odom
    drive.update(collisions=s["collisions"], reached_goal=s["reached_goal"],
                 drive_pose_rms_m=(s.get("localization") or {}).get("rms_pos_err_m"))
    return {k: est.get(k) for k, _ in TABLE1} | {"nees_inside": est.get("nees_inside") if mode == "ekf" else None,
                                                  "nees_band": est.get("nees_band") if mode == "ekf" else None}, drive


def stats(values: list) -> dict:
    """mean, std (over seeds, ddof 0) and every value; None where no run had the figure."""
    vals = [float(v) for v in values if v is not None]
    if not vals:
        return {"mean": None, "std": None, "values": values}
    return {"mean": float(np.mean(vals)), "std": float(np.std(vals)), "values": values}


# ---- running -----------------------------------------------------------------------------------
def run_scenario(scenario: str, mode: str, seed: int, out: Path, sets: list[str], progress: str,
                 reuse: bool = False) -> Path:
    run_dir = out / Path(scenario).stem / f"{mode}-s{seed}"
    if reuse and (run_dir / "summary.json").exists():
        print(f"{progress} {scenario}: driving with {mode}, seed {seed}: reusing {run_dir}", flush=True)
        return run_dir
    cmd = [sys.executable, "-m", "zenav.processes.supervisor", "run", "--scenario", scenario, "--drive-with", mode,
           "--seed", str(seed), "--out", str(run_dir), "--quiet"]
    for item in sets:
        cmd += ["--set", item]
    print(f"{progress} {scenario}: driving with {mode}, seed {seed} ...", end="", flush=True)
    t0 = time.monotonic()
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    with open(run_dir.parent / f"{mode}-s{seed}.log", "w") as log:
        code = subprocess.run(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT).returncode
    done = (run_dir / "summary.json").exists()
    status = "no summary" if not done else ("reached goal" if code == 0 else f"exit {code}")
    print(f" {status} ({time.monotonic() - t0:.0f} s wall)", flush=True)
    return run_dir


def compare_scenario(runs: dict[str, list[dict]]) -> dict:
    """Tables of one scenario: {mode: {figure: stats over seeds}} for the estimator and the drive."""
    table1, table2 = {}, {}
    for mode, rs in runs.items():
        rows = [run_figures(r) for r in rs]
        table1[mode] = {k: stats([r[0].get(k) for r in rows]) for k, _ in TABLE1}
        table1[mode]["nees_inside"] = [r[0]["nees_inside"] for r in rows]
        table1[mode]["nees_band"] = [r[0]["nees_band"] for r in rows]
        table2[mode] = {k: stats([r[1].get(k) for r in rows]) for k, _ in TABLE2}
        table2[mode]["reached_goal"] = [r[1]["reached_goal"] for r in rows]
    return {"table1": table1, "table2": table2}


# ---- figures -------------------------------------------------------------------------------------
def figures(name: str, runs: dict[str, list[dict]], out: Path) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    made = []
    modes = list(runs)
    seeds = len(next(iter(runs.values())))
    fig, axes = plt.subplots(1, len(modes), figsize=(5 * len(modes), 4.2), squeeze=False)
    for ax, mode in zip(axes[0], modes):
        for k, r in enumerate(runs[mode]):
            first = k == 0
            for n, plan in enumerate(r["plans_xy"] if first else []):
                ax.plot(*plan.T, "--", color="orange", lw=1.4 if n == 0 else 0.8, alpha=1 if n == 0 else 0.5,
                        label="plan" if n == 0 else ("replans" if n == 1 else None))
            ax.plot(*r["gt_xy"].T, "k-", lw=1.0, alpha=1 if first else 0.35, label="ground truth" if first else None)
            if mode in r["modes"]:
                ax.plot(*r["modes"][mode]["xy"].T, color=COLORS[mode], lw=1.0, alpha=1 if first else 0.35,
                        label=f"{mode} estimate" if first else None)
        ax.set_title(f"{name}: driving with {mode}" + (f" ({seeds} seeds)" if seeds > 1 else ""))
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(fontsize=7, loc="best")
    made.append(_save(fig, out / f"{name}_trajectories.png", "Trajectories: plan, ground truth and the driving "
                      "estimate, per mode" + (" (every seed; the first in full colour)" if seeds > 1 else "")))
    fig, axes = plt.subplots(2, len(modes), figsize=(5 * len(modes), 6.5), squeeze=False)
    for col, mode in enumerate(modes):
        for row, (key, unit) in enumerate((("pos_err", "position error [m]"), ("heading_err", "heading error [rad]"))):
            ax = axes[row][col]
            series = [r["modes"][mode][key] for r in runs[mode] if mode in r["modes"]]
            top = max(float(np.max(s)) for s in series) or 1.0
            bins = np.linspace(0.0, top, 31)
            dens = np.array([np.histogram(s, bins=bins, density=True)[0] for s in series])
            centers, width = (bins[1:] + bins[:-1]) / 2, bins[1] - bins[0]
            ax.bar(centers, dens.mean(axis=0), width=width, color=COLORS[mode], alpha=0.7,
                   yerr=dens.std(axis=0) if seeds > 1 else None, ecolor="k", error_kw={"lw": 0.6})
            ax.set_xlabel(unit)
            ax.set_ylabel("density")
            ax.set_title(f"{mode} driving: {unit.split(' [')[0]}")
    made.append(_save(fig, out / f"{name}_errors.png", "Error distributions against ground truth, per mode"
                      + (" (mean density over seeds, bars: one standard deviation)" if seeds > 1 else "")))
    return made


def bar_figure(tables: dict[str, dict], out: Path) -> tuple[str, str]:
    """Mean/max deviation, path length, completion time per mode, each scenario a group of bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [("mean_dev_m", "mean deviation [m]"), ("max_dev_m", "max deviation [m]"),
            ("length_m", "path length [m]"), ("completion_time_s", "completion time [s]")]
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.8))
    names = list(tables)
    for ax, (key, label) in zip(axes, keys):
        modes = list(next(iter(tables.values()))["table2"])
        width = 0.8 / len(names)
        for n, name in enumerate(names):
            t2 = tables[name]["table2"]
            means = [t2[m][key]["mean"] or 0.0 for m in modes]
            stds = [t2[m][key]["std"] or 0.0 for m in modes]
            ax.bar(np.arange(len(modes)) + n * width, means, width, yerr=stds, capsize=3, label=name,
                   color=[COLORS[m] for m in modes], alpha=1.0 - 0.45 * n, edgecolor="k")
        ax.set_xticks(np.arange(len(modes)) + width * (len(names) - 1) / 2, modes, fontsize=8)
        ax.set_title(label)
    if len(names) > 1:
        axes[0].legend(fontsize=7)
    return _save(fig, out / "path_bars.png", "Ground truth against the plan, per mode driving"
                 + (f" ({' | '.join(names)}, left to right in each group)" if len(names) > 1 else "")
                 + "; error bars: one standard deviation over seeds")


def _save(fig, path: Path, caption: str) -> tuple[str, str]:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path.name, caption


# ---- the report ----------------------------------------------------------------------------------
def cell(st: dict, fmt: str = ".4f") -> str:
    if st["mean"] is None:
        return "n/a"
    return format(st["mean"], fmt) + (f" ± {st['std']:{fmt}}" if len(st["values"]) > 1 else "")


def tables_md(name: str, t: dict) -> list[str]:
    lines = [f"### {name}: Table 1, estimators against ground truth (each in the run it drove)", "",
             "| estimator | " + " | ".join(label for _, label in TABLE1) + " | NEES inside band |",
             "|---" * (len(TABLE1) + 2) + "|"]
    for mode, row in t["table1"].items():
        inside = row["nees_inside"]
        lines.append(f"| {mode} | " + " | ".join(cell(row[k], ".2f" if k == "nees_mean" else ".4f") for k, _ in TABLE1)
                     + f" | {'n/a' if mode != 'ekf' else ', '.join(str(v) for v in inside)} |")
    lines += ["", f"### {name}: Table 2, ground truth against the plan, per mode driving", "",
              "| driving with | " + " | ".join(label for _, label in TABLE2) + " | reached goal |",
              "|---" * (len(TABLE2) + 2) + "|"]
    for mode, row in t["table2"].items():
        fmts = {"length_m": ".2f", "completion_time_s": ".2f", "collisions": ".1f"}
        fmts.update({k: ".1f" for k in ("within_0_1_pct", "within_0_2_pct", "within_0_5_pct")})
        lines.append(f"| {mode} | " + " | ".join(cell(row[k], fmts.get(k, ".4f")) for k, _ in TABLE2)
                     + f" | {', '.join(str(v) for v in row['reached_goal'])} |")
    return lines + [""]


def write_report(result: dict, out: Path, pictures: list[tuple[str, str]]) -> None:
    seeds = result["seeds"]
    head = [f"# zenav compare: {result['scenario']}", "",
            f"Seeds {', '.join(map(str, seeds))}; one run per mode and seed (`zenav run --drive-with MODE`)."
            + (" Cells: mean ± standard deviation over seeds." if len(seeds) > 1 else ""), "",
            "ATE: RMSE of position with no alignment (the start pose is known, so none is applied); "
            "RPE: translation RMSE over pose pairs 1 m of ground-truth path apart (evo's definition). "
            "NEES: the EKF's mean over (x, y, yaw); its 95 % chi-square band for the mean uses the "
            "effective number of independent samples (common/evaluation/nees.py). Every number: compare.json.", ""]
    body = []
    for name, t in result["scenarios"].items():
        body += tables_md(name, t)
    md = head + body + ["## Figures", ""]
    for f, caption in pictures:
        md += [f"![{caption}]({f})", "", f"*{caption}*", ""]
    (out / "report.md").write_text("\n".join(md))
    (out / "report.html").write_text(md_to_html(md, out))


def md_to_html(lines: list[str], out: Path) -> str:
    """The report's own small Markdown (headings, tables, images, paragraphs) as one HTML file with
    the PNGs embedded, so it opens anywhere."""
    import html
    import re

    body, in_table = [], False
    for line in lines:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if set("".join(cells)) <= set("-"):
                continue
            tag = "th" if not in_table else "td"
            if not in_table:
                body.append("<table>")
                in_table = True
            body.append("<tr>" + "".join(f"<{tag}>{html.escape(c)}</{tag}>" for c in cells) + "</tr>")
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        m = re.match(r"!\[(.*)\]\((.*)\)", line)
        if m:
            data = base64.b64encode((out / m.group(2)).read_bytes()).decode()
            body.append(f'<img alt="{html.escape(m.group(1))}" src="data:image/png;base64,{data}">')
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{html.escape(line.lstrip('# '))}</h{level}>")
        elif line:
            body.append(f"<p>{html.escape(line.strip('*'))}</p>")
    if in_table:
        body.append("</table>")
    style = ("body{font-family:sans-serif;max-width:1400px;margin:auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #999;padding:3px 6px;font-size:13px}img{max-width:100%}")
    return f"<!doctype html><html><head><meta charset='utf-8'><style>{style}</style></head><body>" + \
        "\n".join(body) + "</body></html>\n"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="zenav compare", description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="default", help="built-in name or path to a .toml")
    p.add_argument("--seeds", type=int, default=1, help="runs per mode: the scenario's seed, +1, ...")
    p.add_argument("--out", type=Path, default=None, help="report folder (default recordings/compare-<scenario>)")
    p.add_argument("--modes", default=",".join(ESTIMATE_MODES), help="comma-separated --drive-with modes")
    p.add_argument("--variant", action="append", default=None, metavar="NAME",
                   help="another scenario beside it (default: high_noise beside study, when it exists)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="passed to every run")
    p.add_argument("--reuse", action="store_true", help="keep runs already in DIR (a summary.json), run the rest")
    return p


def main(argv=None) -> int:
    from zenav.common.scenario.params import builtin_names, load

    args = parser().parse_args(argv)
    modes = [m for m in args.modes.split(",") if m]
    try:
        if args.seeds < 1:
            raise ZenavError(f"--seeds {args.seeds}: expected a whole number >= 1")
        bad = [m for m in modes if m not in ESTIMATE_MODES]
        if bad or not modes:
            raise ZenavError(f"--modes: expected some of {', '.join(ESTIMATE_MODES)}, got {args.modes!r}")
        variants = args.variant if args.variant is not None else (
            ["high_noise"] if args.scenario == "study" and "high_noise" in builtin_names() else [])
        base = {name: load(name).seed for name in [args.scenario, *variants]}
    except ZenavError as exc:
        print(f"zenav compare: {exc}", file=sys.stderr)
        return 2
    out = (args.out or ROOT / "recordings" / f"compare-{Path(args.scenario).stem}").resolve()
    out.mkdir(parents=True, exist_ok=True)
    total, n = len(base) * len(modes) * args.seeds, 0
    collected: dict[str, dict[str, list[dict]]] = {}
    missing = []
    for name, seed0 in base.items():
        collected[name] = {}
        for mode in modes:
            collected[name][mode] = []
            for seed in range(seed0, seed0 + args.seeds):
                n += 1
                run_dir = run_scenario(name, mode, seed, out, args.set, f"[{n}/{total}]", args.reuse)
                if (run_dir / "summary.json").exists():
                    collected[name][mode].append(read_run(run_dir))
                else:
                    missing.append(str(run_dir))
            if not collected[name][mode]:
                del collected[name][mode]
    labels = {name: Path(name).stem for name in collected}
    result = {"scenario": labels[args.scenario], "seeds": list(range(base[args.scenario], base[args.scenario] + args.seeds)),
              "modes": modes, "missing_runs": missing,
              "definitions": {"ate": "RMSE of position [m], no alignment (start pose known)",
                              "rpe_1m": "RMSE of relative translation [m], pairs 1 m of ground-truth path apart",
                              "nees": "mean over ticks of e^T P^-1 e over (x, y, yaw); band: 95 % for the mean, "
                                      "effective sample count"},
              "scenarios": {}, "runs": {}}
    pictures = []
    for name, runs in collected.items():
        if not runs:
            continue
        result["scenarios"][labels[name]] = compare_scenario(runs)
        result["runs"][labels[name]] = {mode: [str(out / labels[name] / f"{mode}-s{r['summary']['seed']}") for r in rs]
                                        for mode, rs in runs.items()}
        pictures += figures(labels[name], runs, out)
    if result["scenarios"]:
        pictures.append(bar_figure(result["scenarios"], out))
    (out / "compare.json").write_text(json.dumps(result, indent=2))
    write_report(result, out, pictures)
    print(f"report: {out / 'report.md'} (and report.html, compare.json)")
    for line in tables_md(result["scenario"], result["scenarios"].get(result["scenario"], {"table1": {}, "table2": {}})):
        print(line)
    return 1 if missing else 0


if __name__ == "__main__":
    raise SystemExit(main())
