"""Calibration reports: numbers as JSON and Markdown, and PNG plots people look at.

Plots (matplotlib, Agg backend):

- residuals: per camera, the residual vectors drawn over the image (scaled), their
  histogram, and the RMS of each view;
- uncertainty: per camera, ``mrcal.projection_uncertainty`` (worst-direction standard
  deviation, pixels, at infinity) over the imager.

``write_report(dir, title, summary, figures)`` writes ``report.json`` (the summary,
plain data) and ``report.md`` (the summary as tables plus the figures).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["plot_residuals", "plot_uncertainty", "uncertainty_grid", "plot_points_residuals", "write_report", "json_ready"]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    tmp = path.with_name(path.stem + ".partial.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)
    _plt().close(fig)
    return path


def plot_residuals(
    path: str | os.PathLike,
    observations: np.ndarray,
    residuals: np.ndarray,
    imagersize,
    *,
    title: str,
    view_names: Sequence[str] | None = None,
) -> Path:
    """PNG of reprojection residuals of one camera.

    observations (N, H, W, 3) and residuals (N, H, W, 2) pixels (NaN = not used).
    """
    plt = _plt()
    obs = np.asarray(observations).reshape(len(observations), -1, 3)
    res = np.asarray(residuals).reshape(len(residuals), -1, 2)
    ok = np.all(np.isfinite(res), axis=-1)
    xy, r = obs[..., :2][ok], res[ok]
    mag = np.linalg.norm(r, axis=-1)
    rms = float(np.sqrt(np.mean(mag**2) / 2)) if mag.size else float("nan")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    ax = axes[0]
    w, h = (int(v) for v in imagersize)
    scale = 0.05 * w / max(float(np.percentile(mag, 95)) if mag.size else 1.0, 1e-9)
    ax.quiver(xy[:, 0], xy[:, 1], r[:, 0] * scale, r[:, 1] * scale, mag, angles="xy", scale_units="xy", scale=1, cmap="viridis", width=0.002)
    ax.set_xlim(0, w - 1)
    ax.set_ylim(h - 1, 0)
    ax.set_aspect("equal")
    ax.set_title(f"residual vectors (×{scale:.0f})")
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    ax = axes[1]
    if r.size:
        ax.hist(r.ravel(), bins=60, color="tab:blue", alpha=0.8)
    ax.set_title(f"residual components: RMS {rms:.3f} px")
    ax.set_xlabel("px")
    ax = axes[2]
    per = [float(np.sqrt(np.nanmean(np.sum(v[np.all(np.isfinite(v), -1)] ** 2, -1) / 2))) if np.isfinite(v).any() else np.nan for v in res]
    ax.bar(np.arange(len(per)), per, color="tab:orange")
    ax.set_title("RMS per view (px)")
    ax.set_xlabel("view")
    if view_names is not None and len(view_names) <= 30:
        ax.set_xticks(np.arange(len(per)), list(view_names), rotation=90, fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, Path(path))


def uncertainty_grid(model, *, step_px: int | None = None, distance_m: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Worst-direction projection uncertainty (pixels) on a grid over the imager.

    Returns x (nx,), y (ny,) pixel coordinates and the uncertainty (ny, nx). At infinity
    unless ``distance_m`` is given. The model must carry its optimisation inputs.
    """
    import mrcal

    w, h = (int(v) for v in model.imagersize())
    step = step_px or max(8, int(max(w, h) / 40))
    xs = np.linspace(0, w - 1, max(2, w // step + 1))
    ys = np.linspace(0, h - 1, max(2, h // step + 1))
    q = np.stack(np.meshgrid(xs, ys), axis=-1)
    lens, intr = model.intrinsics()
    v = mrcal.unproject(np.ascontiguousarray(q), lens, intr, normalize=True)
    if distance_m is None:
        u = mrcal.projection_uncertainty(v, model, atinfinity=True, what="worstdirection-stdev")
    else:
        u = mrcal.projection_uncertainty(v * distance_m, model, what="worstdirection-stdev")
    return xs, ys, np.asarray(u)


def plot_uncertainty(path: str | os.PathLike, model, *, title: str, distance_m: float | None = None, observations: np.ndarray | None = None) -> tuple[Path, dict]:
    """PNG of the projection uncertainty map; returns the path and summary numbers (px)."""
    plt = _plt()
    xs, ys, u = uncertainty_grid(model, distance_m=distance_m)
    fig, ax = plt.subplots(figsize=(7.5, 6))
    vmax = float(np.nanpercentile(u, 98))
    im = ax.imshow(u, extent=(xs[0], xs[-1], ys[-1], ys[0]), cmap="magma", vmin=0, vmax=vmax, aspect="equal")
    cs = ax.contour(xs, ys, u, levels=np.linspace(0, vmax, 7)[1:], colors="w", linewidths=0.6)
    ax.clabel(cs, fmt="%.2f", fontsize=7)
    if observations is not None:
        o = np.asarray(observations).reshape(-1, 3)
        o = o[o[:, 2] > 0]
        ax.plot(o[:, 0], o[:, 1], ".", color="cyan", markersize=1.5, alpha=0.5, label="observed corners")
    fig.colorbar(im, ax=ax, label="worst-direction stdev (px)")
    where = "at infinity" if distance_m is None else f"at {distance_m:g} m"
    ax.set_title(f"{title}: projection uncertainty {where}")
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    fig.tight_layout()
    cy, cx = u.shape[0] // 2, u.shape[1] // 2
    summary = {"center_px": float(u[cy, cx]), "median_px": float(np.median(u)), "max_px": float(np.max(u)), "where": where}
    return _save(fig, Path(path)), summary


def plot_points_residuals(path: str | os.PathLike, groups: dict[str, np.ndarray], *, title: str) -> Path:
    """PNG: per group (e.g. a mirror, a station) the RMS of residuals (N, 2) px, plus a histogram."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    names = list(groups)
    rms = [float(np.sqrt(np.mean(np.sum(np.asarray(groups[n]) ** 2, -1) / 2))) if len(groups[n]) else np.nan for n in names]
    axes[0].bar(np.arange(len(names)), rms, color="tab:orange")
    axes[0].set_xticks(np.arange(len(names)), names, rotation=90 if len(names) > 8 else 0, fontsize=7)
    axes[0].set_title("RMS residual per group (px)")
    allr = np.concatenate([np.asarray(groups[n]).reshape(-1, 2) for n in names]) if names else np.zeros((0, 2))
    if allr.size:
        axes[1].hist(allr.ravel(), bins=60, color="tab:blue", alpha=0.8)
    tot = float(np.sqrt(np.mean(np.sum(allr**2, -1) / 2))) if allr.size else float("nan")
    axes[1].set_title(f"residual components: RMS {tot:.3f} px")
    axes[1].set_xlabel("px")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, Path(path))


def json_ready(x):
    """Plain JSON types from numpy scalars/arrays, tuples and paths (recursively)."""
    if isinstance(x, dict):
        return {str(k): json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_ready(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_ready(x.tolist())
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def _md_value(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list) and v and all(isinstance(e, (int, float)) for e in v) and len(v) <= 16:
        return "[" + ", ".join(_md_value(e) for e in v) + "]"
    return str(v)


def write_report(out_dir: str | os.PathLike, title: str, summary: dict, figures: Sequence[str | os.PathLike] = ()) -> Path:
    """Write ``report.json`` and ``report.md`` into ``out_dir``; returns the Markdown path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = json_ready(summary)
    tmp = out / "report.json.partial"
    tmp.write_text(json.dumps({"title": title, **data}, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, out / "report.json")
    lines = [f"# {title}", ""]

    def emit(d, depth):
        rows = [(k, v) for k, v in d.items() if not isinstance(v, dict)]
        if rows:
            lines.extend(["| quantity | value |", "|---|---|"])
            lines.extend(f"| {k} | {_md_value(v)} |" for k, v in rows)
            lines.append("")
        for k, v in d.items():
            if isinstance(v, dict):
                lines.extend([f"{'#' * min(depth + 1, 6)} {k}", ""])
                emit(v, depth + 1)

    emit(data, 1)
    for f in figures:
        p = Path(f)
        rel = os.path.relpath(p, out)
        lines.extend([f"![{p.stem}]({rel})", ""])
    tmp = out / "report.md.partial"
    tmp.write_text("\n".join(lines), encoding="utf-8")
    os.replace(tmp, out / "report.md")
    return out / "report.md"
