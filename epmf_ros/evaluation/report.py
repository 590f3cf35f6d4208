"""The evaluation report: report.json, report.md, per_distance.png and confusion.png from accumulators.

IoU and mIoU are in percent, like the paper's tables. A class's IoU is listed where it occurs in the
ground truth counted (the run, or the bin), so every mIoU is the mean of the `iou` values beside it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from epmf_ros.core.metrics import SCORE_DEFINITIONS, MetricsAccumulator, bin_bounds, scored_iou

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _percent(value: float) -> float | None:
    return None if math.isnan(value) else 100.0 * value


def _scores(confusion: np.ndarray, class_names: tuple[str, ...], score: str = "ours") -> dict:
    iou, classes = scored_iou(confusion, score)
    counted = confusion.sum() > 0 and classes.size > 0
    return {
        "points": int(confusion.sum()),
        "miou": _percent(float(iou[classes].mean()) if counted else float("nan")),
        "iou": {class_names[c]: 100.0 * float(iou[c]) for c in classes},
    }


def model_summary(acc: MetricsAccumulator, class_names: tuple[str, ...], score: str = "ours") -> dict:
    """One model's "overall" and "bins" entries of report.json."""
    if len(class_names) != acc.n_classes:
        raise ValueError(f"{len(class_names)} class names for {acc.n_classes} classes")
    bins = []
    for (lo, hi), confusion, share in zip(bin_bounds(acc.edges), acc.confusion, acc.shares, strict=True):
        scores = _scores(confusion, class_names, score)
        bins.append({"range_m": [lo, hi], "points": scores["points"], "share": float(share),
                     "miou": scores["miou"], "iou": scores["iou"]})
    return {"overall": _scores(acc.overall, class_names, score), "bins": bins}


def build_report(accumulators: dict[str, MetricsAccumulator], class_names: tuple[str, ...],
                 score: str = "ours") -> dict:
    """The report.json tree; every model was evaluated on the same frames, scored by `score` (SCORES)."""
    frames = {acc.frames for acc in accumulators.values()}
    if len(frames) != 1:
        raise ValueError(f"models were evaluated on different frame counts: {sorted(frames)}")
    return {
        "frames": frames.pop(),
        "score": score,
        "score_definition": SCORE_DEFINITIONS[score],
        "classes": list(class_names),
        "models": {name: model_summary(acc, class_names, score) for name, acc in accumulators.items()},
    }


def bin_label(range_m: list) -> str:
    lo, hi = range_m
    return f"{lo:g}+" if hi is None else f"{lo:g}-{hi:g}"


def _cell(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def distance_table(report: dict) -> str:
    """mIoU (%) per distance bin, one row per model, and each bin's share of the points (plain text), under
    a line naming the score (ours or the authors'), since the two differ by several points."""
    models = report["models"]
    first = next(iter(models.values()))
    labels = [bin_label(b["range_m"]) for b in first["bins"]]
    name_width = max(12, *(len(name) for name in models))
    header = f"{'mIoU (%)':<{name_width}} " + " ".join(f"{label:>7}" for label in labels) + f" {'all':>7}"
    score = report.get("score", "ours")
    lines = [f"score: {score} ({SCORE_DEFINITIONS[score]})", header]
    for name, summary in models.items():
        cells = " ".join(f"{_cell(b['miou']):>7}" for b in summary["bins"])
        lines.append(f"{name:<{name_width}} {cells} {_cell(summary['overall']['miou']):>7}")
    shares = " ".join(f"{100 * b['share']:>7.1f}" for b in first["bins"])
    lines.append(f"{'points (%)':<{name_width}} {shares} {100.0:>7.1f}")
    return "\n".join(lines)


def _md_row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def markdown(report: dict, class_names: tuple[str, ...], sources: list[str]) -> str:
    """report.md: the paper's two tables, per-class IoU over the run and mIoU per distance bin."""
    models = report["models"]
    first = next(iter(models.values()))
    seen = [name for name in class_names[1:] if any(name in m["overall"]["iou"] for m in models.values())]
    lines = [
        "# Evaluation report",
        "",
        f"{report['frames']} frames from: " + ", ".join(f"`{s}`" for s in sources) + ".",
        "",
        "IoU and mIoU are in percent. Only points inside at least one camera's view are scored (the "
        "paper's front-view protocol: a fusion network labels no other point). Ground truth 0 (unlabeled) "
        "is ignored. Under the default score a point in view the model leaves unlabelled counts as a miss "
        "and mIoU averages the classes present in the ground truth counted (the whole run for the first "
        "table, the bin for the second); the score line below says which was used. Distance is the range "
        "from the LiDAR origin; '-' marks a class or bin without ground truth.",
        "",
        f"Score: **{report.get('score', 'ours')}** ({SCORE_DEFINITIONS[report.get('score', 'ours')]}).",
        "",
        "## Per-class IoU (%)",
        "",
        _md_row(["model", *seen, "mIoU"]),
        _md_row(["---"] * (len(seen) + 2)),
    ]
    for name, summary in models.items():
        iou = summary["overall"]["iou"]
        lines.append(_md_row([name, *(_cell(iou.get(c)) for c in seen), _cell(summary["overall"]["miou"])]))
    labels = [bin_label(b["range_m"]) + " m" for b in first["bins"]]
    lines += [
        "",
        "## mIoU (%) per distance",
        "",
        _md_row(["model", *labels, "all"]),
        _md_row(["---"] * (len(labels) + 2)),
    ]
    for name, summary in models.items():
        lines.append(_md_row([name, *(_cell(b["miou"]) for b in summary["bins"]),
                              _cell(summary["overall"]["miou"])]))
    lines.append(_md_row(["points (%)", *(f"{100 * b['share']:.1f}" for b in first["bins"]), "100.0"]))
    lines.append(_md_row(["classes", *(str(len(b["iou"])) for b in first["bins"]),
                          str(len(first["overall"]["iou"]))]))
    lines += ["", "![mIoU against distance](per_distance.png)", "", "![confusion](confusion.png)", ""]
    return "\n".join(lines)


def plot_per_distance(report: dict, path: Path) -> None:
    """mIoU against distance, one curve per model, over bars of each bin's share of the points."""
    from matplotlib.figure import Figure  # no pyplot: no GUI backend, no global figure state

    models = report["models"]
    first = next(iter(models.values()))
    labels = [bin_label(b["range_m"]) for b in first["bins"]]
    x = np.arange(len(labels))
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    share_ax = ax.twinx()
    share_ax.bar(x, [100 * b["share"] for b in first["bins"]], color="0.88", width=0.6)
    share_ax.set_ylabel("points (%)")
    ax.set_zorder(share_ax.get_zorder() + 1)
    ax.patch.set_visible(False)
    for name, summary in models.items():
        y = [np.nan if b["miou"] is None else b["miou"] for b in summary["bins"]]
        ax.plot(x, y, marker="o", label=name)
    ax.set_xticks(x, labels)
    ax.set_xlabel("distance (m)")
    ax.set_ylabel("mIoU (%)")
    ax.set_ylim(0, 105)
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def confusion_panel(
    confusion: np.ndarray, class_names: tuple[str, ...]
) -> tuple[np.ma.MaskedArray, list[str]]:
    """The rows of one panel: each ground-truth class (unlabelled left out) as fractions of its points, and
    its tick label. A class absent from the ground truth has no fractions at all: its row is masked and its
    label says so, where a zero row would look like a class that is there and never predicted right."""
    counts = confusion[1:].astype(np.float64)
    totals = counts.sum(axis=1, keepdims=True)
    fractions = np.divide(counts, totals, out=np.zeros_like(counts), where=totals > 0)
    absent = np.broadcast_to(totals == 0, fractions.shape)
    labels = [name if total else f"{name} (absent)" for name, total in zip(class_names[1:], totals[:, 0],
                                                                            strict=True)]
    return np.ma.masked_array(fractions, mask=absent), labels


def plot_confusion(
    accumulators: dict[str, MetricsAccumulator], class_names: tuple[str, ...], path: Path
) -> None:
    """confusion.png: confusion_figure, written."""
    confusion_figure(accumulators, class_names).savefig(path, dpi=110)


def confusion_figure(accumulators: dict[str, MetricsAccumulator], class_names: tuple[str, ...]) -> Figure:
    """Row-normalised overall confusion (recall per ground-truth class), one panel per model; the rows of
    classes absent from the ground truth in light grey. The title goes on two lines over its own panel, as
    wide as the panel, so it never runs under the colour bar or into the next panel's title."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = len(accumulators)
    fig = Figure(figsize=(7 * n, 7), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, n, squeeze=False)
    colours = matplotlib.colormaps["viridis"].with_extremes(bad="lightgrey")
    for ax, (name, acc) in zip(axes[0], accumulators.items(), strict=True):
        values, rows = confusion_panel(acc.overall, class_names)
        image = ax.imshow(values, vmin=0, vmax=1, cmap=colours)
        ax.set_title(f"{name}\nfraction of each ground-truth class (grey: absent)", fontsize=9, wrap=True)
        ax.set_xticks(range(len(class_names)), class_names, rotation=90, fontsize=7)
        ax.set_yticks(range(len(rows)), rows, fontsize=7)
        ax.set_xlabel("predicted")
        ax.set_ylabel("ground truth")
        fig.colorbar(image, ax=ax, fraction=0.046)
    return fig


def write_report(
    directory: Path,
    accumulators: dict[str, MetricsAccumulator],
    class_names: tuple[str, ...],
    sources: list[str],
    score: str = "ours",
    not_scored: Sequence = (),
) -> dict:
    """Write the report folder; returns the report.json tree. `not_scored`: the frames seen and not scored
    (evaluation.sources.NotScored: reason, stamp_ns, source), listed in both files."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    report = build_report(accumulators, class_names, score)
    report["not_scored"] = [{"stamp_s": frame.stamp_ns / 1e9, "source": frame.source, "reason": frame.reason}
                            for frame in sorted(not_scored, key=lambda f: (f.source, f.stamp_ns))]
    (directory / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (directory / "report.md").write_text(markdown(report, class_names, sources) + _not_scored_md(report))
    plot_per_distance(report, directory / "per_distance.png")
    plot_confusion(accumulators, class_names, directory / "confusion.png")
    return report


def _not_scored_md(report: dict) -> str:
    """report.md's list of the frames seen and not scored, by stamp."""
    if not report["not_scored"]:
        return ""
    lines = ["", "## Frames not scored", "", _md_row(["stamp (s)", "source", "why"]), _md_row(["---"] * 3)]
    lines += [_md_row([f"{f['stamp_s']:.6f}", f["source"], f["reason"]]) for f in report["not_scored"]]
    return "\n".join(lines) + "\n"


def write_per_frame(directory: Path, rows: list, worst: int = 5) -> None:
    """`--per-frame`: per_frame.csv, and report.md gains the per-frame table and the `worst` frames by
    mIoU of each predictor. Rows are epmf_ros.evaluation.evaluate.FrameRow (name, stamp_ns, source, points,
    miou)."""
    directory = Path(directory)
    lines = ["model,stamp_ns,source,points,miou_percent"]
    lines += [f"{r.name},{r.stamp_ns},{r.source},{r.points},{_percent(r.miou)}" for r in rows]
    (directory / "per_frame.csv").write_text("\n".join(lines) + "\n")
    md = []
    for name in dict.fromkeys(r.name for r in rows):
        mine = [r for r in rows if r.name == name]
        scored = sorted((r for r in mine if not np.isnan(r.miou)), key=lambda r: r.miou)
        md += [f"\n## {name}: the {min(worst, len(scored))} worst frames\n",
               _md_row(["stamp (s)", "source", "points", "mIoU"]), _md_row(["---"] * 4)]
        md += [_md_row([f"{r.stamp_ns / 1e9:.6f}", r.source, str(r.points), _cell(_percent(r.miou))])
               for r in scored[:worst]]
        md += [f"\n## {name}: per frame\n", _md_row(["stamp (s)", "source", "points", "mIoU"]),
               _md_row(["---"] * 4)]
        md += [_md_row([f"{r.stamp_ns / 1e9:.6f}", r.source, str(r.points), _cell(_percent(r.miou))])
               for r in mine]
    with open(directory / "report.md", "a") as report:
        report.write("\n".join(md) + "\n")
