"""The report's figures (matplotlib, Agg backend, PNG):

- :func:`plot_pareto` — error versus total time (capture at 1.5 s per HDR frame +
  compute) of one scene, one panel per error measure, each method's Pareto front drawn;
- :func:`plot_pareto_overview` — the primal error panel of every scene in one figure;
- :func:`plot_frames_vs_resolution` — frames versus projector pixels on a log axis (the
  seed's Fig. 9), with the conflict-free count 4·log4(pq) + 1 and brute force p·q;
- :func:`plot_relit_strip` — the area-light relit image of the ground truth next to each
  method's best capture, with the magnified absolute error below.

Every function writes its PNG atomically and returns the path.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from .pareto import pareto_front
from .sweep import conflict_free_frames

__all__ = ["plot_pareto", "plot_pareto_overview", "plot_frames_vs_resolution", "plot_relit_strip", "METHOD_STYLE"]

#: colour and marker of each method (others get the default cycle)
METHOD_STYLE = {
    "brute-force": ("#444444", "s"),
    "fixed-block": ("#1f77b4", "D"),
    "adaptive-pixel": ("#ff7f0e", "v"),
    "adaptive-hierarchical": ("#d62728", "o"),
    "cs-romp": ("#2ca02c", "^"),
    "cs-precomputed": ("#9467bd", "P"),
}

_MEASURES = (("primal", "primal relighting"), ("dual", "floodlit dual"), ("area", "area-light dual"))


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _style(method: str, k: int):
    if method in METHOD_STYLE:
        return METHOD_STYLE[method]
    cyc = ["#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]
    return cyc[k % len(cyc)], "x"


def _save(fig, path: Path) -> Path:
    path = Path(path)
    tmp = path.with_name(path.name + ".partial.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    os.replace(tmp, path)
    _plt().close(fig)
    return path


def _methods(records) -> list[str]:
    out: list[str] = []
    for r in records:
        if r.method not in out:
            out.append(r.method)
    return out


def _plain_minor_ticks(ax) -> None:
    """Log axes ticked at 1, 2, 5 × 10^k with plain labels (no overlapping minor labels)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter, NullLocator

    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_locator(NullLocator())
        axis.set_minor_formatter(NullFormatter())


def _pareto_panel(ax, records, measure: str, title: str, *, legend: bool) -> None:
    ok = [r for r in records if r.ok and math.isfinite(getattr(r, measure)) and getattr(r, measure) > 0]
    for k, m in enumerate(_methods(records)):
        pts = [r for r in ok if r.method == m]
        if not pts:
            continue
        colour, marker = _style(m, k)
        x = [r.total_s for r in pts]
        y = [getattr(r, measure) for r in pts]
        ax.scatter(x, y, color=colour, marker=marker, s=28, label=m, zorder=3)
        front = pareto_front(x, y)
        if len(front) > 1:
            ax.plot([x[i] for i in front], [y[i] for i in front], color=colour, lw=1.2, zorder=2, drawstyle="steps-post")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _plain_minor_ticks(ax)
    ax.set_xlabel("total time (s): frames × 1.5 s + compute")
    ax.set_ylabel(f"relative RMS error, {title}")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    if legend and ok:
        ax.legend(fontsize=7, loc="best")


def plot_pareto(path, scene: str, records: Sequence) -> Path:
    """Error versus total time of one scene's records (three panels)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for k, (ax, (measure, title)) in enumerate(zip(axes, _MEASURES)):
        _pareto_panel(ax, records, measure, title, legend=(k == 0))
    fig.suptitle(f"{scene}: error versus time; lines join each method's Pareto front")
    return _save(fig, path)


def plot_pareto_overview(path, records_by_scene: dict[str, Sequence]) -> Path:
    """The primal-error panel of every scene."""
    plt = _plt()
    n = max(len(records_by_scene), 1)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.8 * rows), squeeze=False)
    for k, (scene, recs) in enumerate(records_by_scene.items()):
        ax = axes[k // cols][k % cols]
        _pareto_panel(ax, recs, "primal", "primal relighting", legend=(k == 0))
        ax.set_title(scene)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle("primal relighting error versus total time, every scene")
    fig.tight_layout()
    return _save(fig, path)


def plot_frames_vs_resolution(path, points: Sequence) -> Path:
    """Frames versus projector pixels (log x); left log-log with brute force, right
    linear frames like the seed's Fig. 9."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4))
    ok = [p for p in points if p.status == "ok"]
    scenes: list[str] = []
    for p in ok:
        if p.scene not in scenes:
            scenes.append(p.scene)
    lines = ["-", "--", ":", "-."]
    pix = sorted({p.resolution**2 for p in ok}) or [64]
    for ax, logy in zip(axes, (True, False)):
        for si, s in enumerate(scenes):
            for k, m in enumerate(_methods([p for p in ok if p.scene == s])):
                if m == "brute-force" and not logy:
                    continue
                pts = sorted((p for p in ok if p.scene == s and p.method == m), key=lambda p: p.resolution)
                colour, marker = _style(m, k)
                ax.plot([p.resolution**2 for p in pts], [p.frames for p in pts], lines[si % len(lines)],
                        color=colour, marker=marker, label=f"{m} ({s})")
        xs = np.geomspace(pix[0], pix[-1], 50)
        ax.plot(xs, [conflict_free_frames(x) for x in xs], color="k", lw=0.8, ls=(0, (2, 2)), label="4·log4(pq) + 1")
        if logy:
            ax.plot(xs, xs, color="0.6", lw=0.8, label="p·q (brute force)")
            ax.set_yscale("log")
        ax.set_xscale("log")
        ax.set_xlabel("projector pixels p·q")
        ax.set_ylabel("frames")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_title("frames (log), brute force included")
    axes[1].set_title("frames (linear) as in the seed's Fig. 9")
    return _save(fig, path)


def _display(img: np.ndarray, scale: float) -> np.ndarray:
    a = np.asarray(img, np.float64)
    a = np.clip(np.where(np.isfinite(a), a, 0.0) / scale, 0.0, 1.0) ** (1 / 2.2)
    return a[:, :, 0] if a.shape[2] == 1 else a


def plot_relit_strip(path, scene: str, truth: np.ndarray, items: Sequence[tuple[str, np.ndarray, float]], *,
                     error_gain: float = 4.0) -> Path:
    """Truth and each (title, image, error) relit image, tone-mapped alike (the truth's
    99.5th percentile maps to white, gamma 2.2); below each, |image − truth| × error_gain."""
    plt = _plt()
    n = 1 + len(items)
    fig, axes = plt.subplots(2, n, figsize=(2.3 * n, 4.9), squeeze=False)
    pos = truth[truth > 0]
    scale = float(np.percentile(pos, 99.5)) if pos.size else 1.0
    scale = scale if scale > 0 else 1.0
    gray = truth.shape[2] == 1
    cmap = "gray" if gray else None
    axes[0][0].imshow(_display(truth, scale), cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
    axes[0][0].set_title("ground truth", fontsize=8)
    axes[1][0].imshow(np.zeros(truth.shape[:2]), cmap="gray", vmin=0, vmax=1)
    axes[1][0].set_title(f"|error| × {error_gain:g}", fontsize=8)
    for k, (title, img, err) in enumerate(items, start=1):
        axes[0][k].imshow(_display(img, scale), cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
        axes[0][k].set_title(f"{title}\nerror {100 * err:.2g} %", fontsize=7)
        diff = np.abs(np.asarray(img, np.float64) - truth) * error_gain
        axes[1][k].imshow(_display(diff, scale), cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{scene}: area-light relit dual image, ground truth and each method's best capture", fontsize=9)
    return _save(fig, path)
