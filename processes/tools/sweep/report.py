"""report.md (the cells' tables) and report.html (the same, with the distributions plotted: the
key figures per seed, one series per cell, and box plots per drive mode), self-contained: the
figures are embedded PNG."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

from zenav.processes.tools.sweep.aggregate import FIGURES

PLOTTED = ("path_reference_dev_max_m", "localization_rms_pos_err_m", "map_iou", "completion_time_s")
TABLE_FIGURES = ("path_reference_dev_max_m", "path_tracking_dev_max_m", "localization_max_pos_err_m",
                 "localization_rms_pos_err_m", "scans_matched_share", "scans_rejected_share",
                 "scans_inserted_share", "ekf_nees_mean", "map_iou", "map_boundary_coverage",
                 "min_clearance_m", "completion_time_s")


def _f(v) -> str:
    if v is None:
        return "-"
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def tables_md(result: dict) -> list[str]:
    """Per cell a line of its success rate and collisions, then a table of the figures."""
    lines = []
    for name, cell in result["cells"].items():
        lines += [f"### {name}", "",
                  f"runs {cell['runs']} (finished {cell['finished']}), success rate "
                  f"{100 * cell['success_rate']:.0f} %, collisions {cell['collisions']}"
                  + (f", failed: {', '.join(cell['failed_runs'])}" if cell["failed_runs"] else ""), "",
                  "| figure | mean | median | p95 | worst | worst run |", "|---|---|---|---|---|---|"]
        for fig in TABLE_FIGURES:
            s = cell["figures"][fig]
            lines.append(f"| {fig} | {_f(s['mean'])} | {_f(s['median'])} | {_f(s['p95'])} | "
                         f"{_f(s['worst'])} | {s['worst_run'] or '-'} |")
        lines.append("")
    return lines


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    return base64.b64encode(buf.getvalue()).decode()


def plots(result: dict) -> list[tuple[str, str]]:
    """(title, base64 PNG): per-seed scatter and per-mode box plots of the PLOTTED figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [r for r in result["runs"] if r.get("figures")]
    out = []
    fig, axes = plt.subplots(1, len(PLOTTED), figsize=(4.2 * len(PLOTTED), 3.4))
    for ax, name in zip(axes, PLOTTED):
        for cell in result["cells"]:
            pts = [(r["seed"], r["figures"][name]) for r in runs
                   if r["cell"] == cell and r["figures"].get(name) is not None]
            if pts:
                ax.scatter(*zip(*pts), s=18, label=cell)
        ax.set(xlabel="seed", title=name)
    axes[0].legend(fontsize=7)
    out.append(("per seed", _png(fig)))
    plt.close(fig)
    modes = list(dict.fromkeys(r["mode"] for r in runs))
    fig, axes = plt.subplots(1, len(PLOTTED), figsize=(4.2 * len(PLOTTED), 3.4))
    for ax, name in zip(axes, PLOTTED):
        data = [[r["figures"][name] for r in runs if r["mode"] == m and r["figures"].get(name) is not None]
                for m in modes]
        keep = [(m, d) for m, d in zip(modes, data) if d]
        if keep:
            ax.boxplot([d for _, d in keep], tick_labels=[m for m, _ in keep])
        ax.set(title=name)
        ax.tick_params(axis="x", labelrotation=30)
    out.append(("per drive mode", _png(fig)))
    plt.close(fig)
    return out


def write_report(result: dict, out: Path) -> None:
    head = [f"# zenav sweep: {result['total_runs']} runs in {len(result['cells'])} cells", "",
            (f"executor: {result['executor']['kind']}, {result['executor'].get('jobs')} runs at once; "
             f"wall {result['wall_s']:.0f} s; failed runs {result['failed_runs']}"), ""]
    defs = ["## Figures", ""] + [f"- `{k}`: {d} ({b} is better)" for k, (_, b, d) in FIGURES.items()]
    md = head + ["## Cells", ""] + tables_md(result) + defs
    (out / "report.md").write_text("\n".join(md) + "\n")
    body = "".join(f"<h3>{html.escape(t)}</h3><img src='data:image/png;base64,{p}'/>" for t, p in plots(result))
    (out / "report.html").write_text(
        "<!doctype html><html><head><meta charset='utf-8'><title>zenav sweep</title>"
        "<style>body{font-family:sans-serif;max-width:1400px;margin:auto}img{max-width:100%}"
        "pre{white-space:pre-wrap}</style></head><body>"
        f"{body}<pre>{html.escape(chr(10).join(md))}</pre></body></html>\n")
