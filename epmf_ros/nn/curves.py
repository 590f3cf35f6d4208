"""A training run's history: `metrics.jsonl` (one JSON line per epoch) and `curves.png` drawn from it."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

EVERY_S = 30.0  # curves.png at most this often while a run goes on


def read_history(path: Path, before_epoch: int) -> list[dict]:
    """The rows of the epochs before `before_epoch` (a resumed run drops those it will redo)."""
    if not path.is_file():
        return []
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return [row for row in rows if row["epoch"] < before_epoch]


def write_history(history: list[dict], path: Path) -> None:
    path.write_text("".join(json.dumps(row) + "\n" for row in history))


def plot_curves(history: list[dict], path: Path) -> None:
    """Training loss, validation mIoU and learning rate per epoch, side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [row["epoch"] + 1 for row in history]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    axes[0].plot(epochs, [row["train"]["task"] for row in history], marker="o", label="Eq. (17) sum")
    axes[0].plot(epochs, [row["train"]["lidar_focal"] for row in history], marker=".", label="LiDAR focal")
    axes[0].set_title("training loss")
    axes[0].legend()
    if any(row.get("val_miou") is not None for row in history):
        miou = [row.get("val_miou") for row in history]
        axes[1].plot(epochs, [float("nan") if v is None else 100 * v for v in miou], marker="o")
    axes[1].set_title("validation mIoU (%)")
    axes[2].plot(epochs, [row["lr"] for row in history], marker=".")
    axes[2].set_title("learning rate (end of epoch)")
    for ax in axes:
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


@dataclass
class Curves:
    """A run's curves.png, drawn at most every EVERY_S seconds while the run goes on and at its end: a
    drawing takes about 0.3 s, a quarter of an epoch of a few frames (nothing beside an epoch of minutes).
    An interrupted run's curves may lag its metrics.jsonl by that much."""

    path: Path
    drawn: int = 0  # history rows in the file
    at: float = field(default_factory=time.perf_counter)  # when it was drawn

    def update(self, history: list[dict], final: bool = False) -> None:
        if len(history) == self.drawn or (not final and time.perf_counter() - self.at < EVERY_S):
            return
        plot_curves(history, self.path)
        self.drawn, self.at = len(history), time.perf_counter()
