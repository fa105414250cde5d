"""The report's matplotlib figures, each returned as PNG bytes (Agg backend, no display).

convergence_figure  AP3D vs forced iteration count K, one line per backend
confusion_figure    3x3 direction confusion matrices (rows = target, columns = predicted)
depth_error_figure  median |d - d*| / d* per GT-distance bin, one panel per sub-dataset
per_category_figure AP3D per category, detector vs refined
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DIRECTIONS = ("closer", "ok", "farther")


def png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def convergence_figure(backends: dict[str, list[dict]], paper: list[tuple[int, float]] | None = None) -> bytes:
    """backends: name -> [{K, AP3D}]."""
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    for name, curve in backends.items():
        ks = [c["K"] for c in curve]
        ax.plot(ks, [np.nan if c["AP3D"] is None else c["AP3D"] for c in curve], marker="o", label=name)
    ax.set_xlabel("forced refinement steps K (K = 0: the detector)")
    ax.set_ylabel("AP3D (Omni3D protocol)")
    ax.set_xticks(sorted({c["K"] for curve in backends.values() for c in curve}))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Convergence: AP3D after exactly K steps", fontsize=10)
    return png(fig)


def confusion_figure(panels: dict[str, list[list[int]]]) -> bytes:
    """panels: title -> 3x3 counts (rows = target direction, columns = predicted)."""
    n = max(len(panels), 1)
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.axis("off")
    for ax, (title, conf) in zip(axes.flat, panels.items()):
        m = np.asarray(conf, dtype=float)
        rows = m / np.maximum(m.sum(axis=1, keepdims=True), 1)
        ax.imshow(rows, cmap="Blues", vmin=0, vmax=1)
        for i in range(3):
            for j in range(3):
                ax.text(
                    j,
                    i,
                    f"{int(m[i, j])}\n{100 * rows[i, j]:.0f}%",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white" if rows[i, j] > 0.6 else "black",
                )
        ax.set_xticks(range(3), DIRECTIONS, fontsize=7)
        ax.set_yticks(range(3), DIRECTIONS, fontsize=7)
        ax.set_xlabel("predicted", fontsize=8)
        ax.set_ylabel("target", fontsize=8)
        ax.set_title(title, fontsize=7)
    fig.tight_layout()
    return png(fig)


def depth_error_figure(variants: dict[str, dict[str, list[dict]]]) -> bytes:
    """variants: name -> {dataset: [{lo, hi, n, err}]}; one panel per dataset."""
    datasets = sorted({d for v in variants.values() for d in v})
    fig, axes = plt.subplots(1, max(len(datasets), 1), figsize=(4.0 * max(len(datasets), 1), 3.2), squeeze=False)
    for ax, ds in zip(axes[0], datasets):
        width = 0.8 / max(len(variants), 1)
        for k, (name, per_ds) in enumerate(variants.items()):
            bins = per_ds.get(ds, [])
            x = np.arange(len(bins)) + k * width
            ax.bar(x, [np.nan if b["err"] is None else b["err"] for b in bins], width, label=name)
        labels = [
            f"{b['lo']:g}-{b['hi']:g}" if b["hi"] is not None else f">{b['lo']:g}"
            for b in next(iter(variants.values())).get(ds, [])
        ]
        ax.set_xticks(np.arange(len(labels)) + 0.4 - width / 2, labels, fontsize=7)
        ax.set_xlabel("GT depth (m)", fontsize=8)
        ax.set_ylabel("median |d - d*| / d*", fontsize=8)
        ax.set_title(ds, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3), fontsize=7, bbox_to_anchor=(0.5, -0.12))
    return png(fig)


def per_category_figure(
    before: dict[str, float | None], after: dict[str, dict[str, float | None]], order: list[str]
) -> bytes:
    """AP3D per category (order), the detector and each refined variant."""
    fig, ax = plt.subplots(figsize=(max(6.0, 0.32 * len(order) + 2), 3.4))
    series = {"detector": before, **after}
    width = 0.8 / len(series)
    for k, (name, ap) in enumerate(series.items()):
        ax.bar(
            np.arange(len(order)) + k * width,
            [np.nan if ap.get(c) is None else ap[c] for c in order],
            width,
            label=name,
        )
    ax.set_xticks(np.arange(len(order)) + 0.4 - width / 2, order, rotation=70, ha="right", fontsize=7)
    ax.set_ylabel("AP3D", fontsize=8)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    ax.set_title("Per-category AP3D (test)", fontsize=10)
    return png(fig)


__all__ = ["confusion_figure", "convergence_figure", "depth_error_figure", "per_category_figure"]


def ceilings_figure(rows: dict[str, dict], labels: dict[str, str]) -> bytes:
    """Test AP3D of each ceiling row (metrics/ceilings.json test.rows), per sub-dataset and overall."""
    names = [k for k in labels if k in rows]
    datasets = list(rows[names[0]]["per_dataset"]) + ["overall"]
    fig, ax = plt.subplots(figsize=(7.5, 3.4))
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(datasets))
    for j, k in enumerate(names):
        vals = [rows[k]["per_dataset"].get(d) for d in datasets[:-1]] + [rows[k]["AP3D"]]
        ax.bar(
            x + (j - (len(names) - 1) / 2) * width, [np.nan if v is None else v for v in vals], width, label=labels[k]
        )
    ax.set_xticks(x, datasets)
    ax.set_ylabel("test AP3D")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title("What depth-only refinement of the detector's boxes could reach", fontsize=10)
    return png(fig)
