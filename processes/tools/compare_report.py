"""`zenav compare`'s report: the figures (PNG), the two tables as Markdown, and one HTML file
with the figures embedded."""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np
from zenav.common.protocol.topics import drive_estimate

COLORS = {"ekf": "tab:green", "odom_only": "tab:blue", "dead_reckoning": "tab:purple",
          "ekf+map": "tab:olive", "odom_only+map": "tab:cyan", "dead_reckoning+map": "tab:pink"}
TABLE1 = [("mean_pos_err_m", "mean pos err [m]"), ("rms_pos_err_m", "RMS pos err [m]"),
          ("max_pos_err_m", "max pos err [m]"), ("mean_heading_err_rad", "mean hdg err [rad]"),
          ("rms_heading_err_rad", "RMS hdg err [rad]"), ("ate_m", "ATE [m]"), ("rpe_1m_m", "RPE 1 m [m]"),
          ("nees_mean", "NEES (3 dof)")]
# the path columns: "ref" is ground truth against the first plan to each goal (the study's
# deviation), "tracking" against the plan in force, which replans keep within the planner's
# replan_off_plan_m; the within shares are of the reference, over the samples while moving
# (common/evaluation/metrics.py)
WITHIN_KEYS = ("reference_within_0_1_pct", "reference_within_0_2_pct", "reference_within_0_5_pct")
TABLE2 = [("reference_dev_mean_m", "ref dev mean [m]"), ("reference_dev_p95_m", "ref dev p95 [m]"),
          ("reference_dev_max_m", "ref dev max [m]"), ("reference_within_0_1_pct", "ref within 0.1 m [%]"),
          ("reference_within_0_2_pct", "ref within 0.2 m [%]"), ("reference_within_0_5_pct", "ref within 0.5 m [%]"),
          ("tracking_dev_mean_m", "tracking dev mean [m]"), ("tracking_dev_max_m", "tracking dev max [m]"),
          ("replans", "replans"), ("replans_off_plan", "replans off plan"), ("length_m", "path length [m]"),
          ("smoothness_rad", "smoothness [rad]"), ("completion_time_s", "completion [s]"), ("collisions", "collisions"),
          ("drive_pose_rms_m", "drive pose RMS err [m]")]


# ---- figures -------------------------------------------------------------------------------------
def figures(name: str, runs: dict[str, list[dict]], out: Path) -> list[tuple[str, str]]:
    """One scenario's trajectories and error histograms, per mode, as PNGs in out: [(file, caption)]."""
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
            base = drive_estimate(mode)
            if base in r["modes"]:
                ax.plot(*r["modes"][base]["xy"].T, color=COLORS[mode], lw=1.0, alpha=1 if first else 0.35,
                        label=f"{base} estimate" if first else None)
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
            series = [r["modes"][drive_estimate(mode)][key] for r in runs[mode] if drive_estimate(mode) in r["modes"]]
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

    keys = [("reference_dev_mean_m", "mean deviation from first plan [m]"),
            ("reference_dev_max_m", "max deviation from first plan [m]"),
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
    return _save(fig, out / "path_bars.png", "Ground truth against the first plan to each goal, per mode driving"
                 + (f" ({' | '.join(names)}, left to right in each group)" if len(names) > 1 else "")
                 + "; error bars: one standard deviation over seeds")


def _save(fig, path: Path, caption: str) -> tuple[str, str]:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path.name, caption


# ---- the report ----------------------------------------------------------------------------------
# Table 2's last columns, how each run ended: per seed its outcome and ground truth x, y at the end,
# and the end's distance to the last goal (mean over seeds)
ENDED = ("ended", "end x, y [m]", "end to goal [m]")


def ended_cells(row: dict) -> list[str]:
    """The ENDED cells of a Table 2 row: per seed, in seed order, "; "-separated."""
    xy = "; ".join("n/a" if p is None else f"{p[0]:.2f}, {p[1]:.2f}" for p in row["end_xy_m"])
    return ["; ".join(row["outcome"]), xy, cell(row["end_to_goal_m"], ".3f")]


def cell(st: dict, fmt: str = ".4f") -> str:
    """A table cell: the mean, and ± the standard deviation over several seeds."""
    if st["mean"] is None:
        return "n/a"
    return format(st["mean"], fmt) + (f" ± {st['std']:{fmt}}" if len(st["values"]) > 1 else "")


def tables_md(name: str, t: dict) -> list[str]:
    """Tables 1 and 2 of one scenario as Markdown lines."""
    lines = [f"### {name}: Table 1, estimators against ground truth (each in the run it drove)", "",
             "| driving with | " + " | ".join(label for _, label in TABLE1) + " | NEES inside band |",
             "|---" * (len(TABLE1) + 2) + "|"]
    for mode, row in t["table1"].items():
        inside = row["nees_inside"]
        lines.append(f"| {mode} | " + " | ".join(cell(row[k], ".2f" if k == "nees_mean" else ".4f") for k, _ in TABLE1)
                     + f" | {'n/a' if drive_estimate(mode) != 'ekf' else ', '.join(str(v) for v in inside)} |")
    lines += ["", f"### {name}: Table 2, ground truth against the plan, per mode driving", "",
              ("ref: against the first plan made to each goal, fixed for the goal's leg (the study's "
               "deviation; within shares over the samples while moving); tracking: against the plan in "
               "force, which the planner replaces once the robot is off it."), "",
              "| driving with | " + " | ".join(label for _, label in TABLE2) + " | " + " | ".join(ENDED) + " |",
              "|---" * (len(TABLE2) + 1 + len(ENDED)) + "|"]
    for mode, row in t["table2"].items():
        fmts = {"length_m": ".2f", "completion_time_s": ".2f", "collisions": ".1f", "replans": ".1f",
                "replans_off_plan": ".1f"}
        fmts.update({k: ".1f" for k in WITHIN_KEYS})
        lines.append(f"| {mode} | " + " | ".join(cell(row[k], fmts.get(k, ".4f")) for k, _ in TABLE2)
                     + " | " + " | ".join(ended_cells(row)) + " |")
    return lines + [""]


def write_report(result: dict, out: Path, pictures: list[tuple[str, str]]) -> None:
    """out/report.md and out/report.html: the definitions, every scenario's tables, the figures."""
    seeds = result["seeds"]
    head = [f"# zenav compare: {result['scenario']}", "",
            f"Seeds {', '.join(map(str, seeds))}; one run per mode and seed (`zenav run --drive-with MODE`)."
            + (" Cells: mean ± standard deviation over seeds." if len(seeds) > 1 else ""), "",
            "ekf, odom_only, dead_reckoning: the planner and controller drive by that estimate alone, blind "
            "(the study's comparison; the mapper still maps with its scan matching and the planner plans on "
            "that map). A mode ending in +map drives by the estimate moved into the map frame by the "
            "mapper's scan matching (map_odom), `zenav run`'s default ekf+map. \"ended\": reached goal, "
            "collision, timeout, stopped off goal (arrived by the estimate, ground truth not within "
            "goal_reached_m) or a crash; end x, y: ground truth where the run ended.", "",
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
