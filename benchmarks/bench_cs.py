"""Compressive-sensing benchmark: error versus patterns, and recovery time at the seed's scale.

    python3 -m uv run --group bench python benchmarks/bench_cs.py [--part accuracy|timing|all] [--quick]

(the ``bench`` group brings the peer solvers, scikit-learn and SPAMS; without it the
peers are skipped and said so). Prints, measured on this machine:

1. **Error versus number of Bernoulli patterns** (64 … 1024) on reference scenes at a
   128×128 projector, for conventional ROMP (b = 10, it = 5 and b = 3, it = 3) and
   precomputed compressive sensing (64 multiline images + the patterns, b = 5, one
   cycle; strips assigned by the seed's k-means and by the "ranked" variant). The
   frames are acquired once through the simulated rig (multiline + 1024 ± pairs) and
   replayed into one plan per configuration, like a capture journal: Bernoulli
   ensembles are nested, so the first m pairs are exactly an m-pattern capture.
   Errors: relative RMS of primal relighting over 8 random patterns
   (``capture.scoring.primal_error``), of the floodlit dual image (box synthesis),
   and of the matrix (Frobenius). Writes a plot next to docs/benchmarks/cs.md.
2. **Recovery time at the seed's scale** (Table I): 480×640 camera, 128×128 projector,
   128 patterns, at most 50 non-zeros per row, on this machine's cores, for
   conventional ROMP (b = 10, it = 5) and precomputed CS (64 multiline + 128, b = 5);
   and, on a subset of the same rows, the peer solvers SPAMS ``omp`` (float64, L = 50)
   and scikit-learn ``orthogonal_mp`` (50 non-zeros), extrapolated to all rows.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from capture.cs.batched import SolverSpec, recover_rows  # noqa: E402
from capture.cs.multiline import strip_responses  # noqa: E402
from capture.cs.patterns import BernoulliEnsemble, MultilineLayout  # noqa: E402
from capture.cs.synthetic import synthetic_transport  # noqa: E402
from capture.plan import get_method  # noqa: E402
from capture.scoring import dual_error, primal_error  # noqa: E402
from reflectance6d.errors import SamplingWarning  # noqa: E402

PROJECTOR = (128, 128)
COUNTS = (64, 128, 256, 512, 1024)
CONFIGS = (
    ("conventional b=10 it=5", "cs-romp", dict(b=10, iterations=5)),
    ("conventional b=3 it=3", "cs-romp", dict(b=3, iterations=3)),
    ("precomputed kmeans b=5", "cs-precomputed", dict(b=5, assign="kmeans")),
    ("precomputed ranked b=5", "cs-precomputed", dict(b=5, assign="ranked")),
)


def load() -> str:
    return "load average " + " ".join(f"{v:.1f}" for v in os.getloadavg()) + f" on {os.cpu_count()} cores"


# --------------------------------------------------------------------------- part 1


def matrix_error(est, truth) -> float:
    a = est.levels[0].matrix
    b = truth.levels[0].matrix
    num = den = 0.0
    for k in range(b.channels):
        d = a.channel(k).astype(np.float64) - b.channel(k).astype(np.float64)
        num += float(d.multiply(d).sum())
        bb = b.channel(k).astype(np.float64)
        den += float(bb.multiply(bb).sum())
    return float(np.sqrt(num / den))


def record(rig, layout: MultilineLayout, ensemble: BernoulliEnsemble):
    """Acquire the multiline images and every ± pair once."""
    multi = [rig.acquire(layout.image(f)) for f in range(layout.frames)]
    bern = [rig.acquire(ensemble.image(f)) for f in range(ensemble.frames)]
    return multi, bern


def replay(method_name, settings, rig, multi, bern):
    method = get_method(method_name)
    s = method.settings_from_dict(settings)
    if getattr(s, "threshold", None) is None and max(rig.noise_sigma()) > 0:
        s = method.settings_from_dict(settings | {"threshold": 3.0 * max(rig.noise_sigma())})
    plan = method.plan(rig.projector_shape, rig.camera_shapes, channels=rig.channels, settings=s)
    frames = (multi if method_name == "cs-precomputed" else []) + bern[: 2 * s.patterns]
    for f in frames:
        plan.next_pattern()
        plan.observe(f)
    assert plan.next_pattern() is None
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SamplingWarning)
        out = plan.result()
    return out[0], time.perf_counter() - t0, len(frames), len(caught)


def accuracy(quick: bool) -> list[dict]:
    from rig.sim.build import build_rig
    from rig.sim.scene import load_scene

    scenes = [("bottle", (96, 128)), ("cylinder", (96, 128)), ("box", (48, 64))]
    counts = COUNTS
    if quick:
        scenes, counts = [("bottle", (48, 64))], (64, 128)
    layout = MultilineLayout(PROJECTOR, width=2, lines=2)
    rows = []
    print(f"\n## 1. Error versus Bernoulli patterns (projector {PROJECTOR[0]}x{PROJECTOR[1]}; {load()})\n")
    for name, cam in scenes:
        t0 = time.perf_counter()
        rig = build_rig(load_scene(name, projector=PROJECTOR, camera=cam))
        truth = rig.ground_truth()[0]
        nnz = np.diff(truth.levels[0].matrix.indptr)
        ensemble = BernoulliEnsemble(0, max(counts), PROJECTOR)
        multi, bern = record(rig, layout, ensemble)
        print(
            f"### {name}: camera {cam[0]}x{cam[1]}, {rig.channels} channel(s), effects {', '.join(rig.effects)}; "
            f"true non-zeros per lit row median {int(np.median(nnz[nnz > 0]))}, max {int(nnz.max())}; "
            f"noise sigma {max(rig.noise_sigma()):.3g}; scene + {layout.frames + ensemble.frames} frames "
            f"in {time.perf_counter() - t0:.0f} s\n"
        )
        print("| method | Bernoulli | frames | primal err | dual err | matrix err | nnz/row | compute s | warnings |")
        print("|---|---|---|---|---|---|---|---|---|")
        for label, method, extra in CONFIGS:
            for m in counts:
                est, dt, frames, n_warn = replay(method, extra | {"patterns": m, "executor": "auto", "block_rows": 2048}, rig, multi, bern)
                r = dict(
                    scene=name, method=label, patterns=m, frames=frames,
                    primal=primal_error(est, truth), dual=dual_error(est, truth), matrix=matrix_error(est, truth),
                    nnz=est.meta["nnz_per_row_mean"], compute=dt, warnings=n_warn,
                )
                rows.append(r)
                print(
                    f"| {label} | {m} | {frames} | {r['primal']:.4f} | {r['dual']:.4f} | {r['matrix']:.4f} | "
                    f"{r['nnz']:.1f} | {dt:.1f} | {n_warn} |", flush=True,
                )
        print()
    fig9(rows)
    plot(rows)
    return rows


def fig9(rows: list[dict]) -> None:
    """The seed's Fig. 9 claim: precomputed 64 + 64 images against conventional 128."""
    print("### Fig. 9 check: precomputed with 64 multiline + 64 Bernoulli (128 frames of patterns) "
          "against conventional with 128 Bernoulli (256 frames)\n")
    print("| scene | precomputed (kmeans / ranked) 64+64 primal err | conventional b=10 it=5 128 | conventional b=3 it=3 128 |")
    print("|---|---|---|---|")
    for scene in dict.fromkeys(r["scene"] for r in rows):
        def get(method, m):
            for r in rows:
                if r["scene"] == scene and r["method"] == method and r["patterns"] == m:
                    return r["primal"]
            return float("nan")

        print(
            f"| {scene} | {get('precomputed kmeans b=5', 64):.4f} / {get('precomputed ranked b=5', 64):.4f} | "
            f"{get('conventional b=10 it=5', 128):.4f} | {get('conventional b=3 it=3', 128):.4f} |"
        )
    print()


def plot(rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    fig, axes = plt.subplots(1, len(scenes), figsize=(5 * len(scenes), 4), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        for label, _, _ in CONFIGS:
            pts = [(r["patterns"], r["primal"]) for r in rows if r["scene"] == scene and r["method"] == label]
            if pts:
                x, y = zip(*pts)
                ax.plot(x, y, marker="o", label=label)
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("Bernoulli patterns (each = 2 frames; precomputed adds 64 multiline)")
        ax.set_ylabel("primal relighting error (relative RMS)")
        ax.set_title(scene)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    out = ROOT / "docs" / "benchmarks" / "cs_error_vs_patterns.png"
    tmp = out.with_name(out.stem + ".partial.png")
    fig.savefig(tmp, dpi=90)
    os.replace(tmp, out)
    print(f"plot written to {out.relative_to(ROOT)}\n")


# --------------------------------------------------------------------------- part 2


def seed_scale_problem(camera, patterns, rng=0):
    """A transport with ≤ 50 non-zeros per row, its Bernoulli measurements and multiline images."""
    truth = synthetic_transport(camera, PROJECTOR, footprint=5, sigma=1.2, extra=20, extra_scale=0.02, zero_fraction=0.1, rng=rng)
    m = truth.levels[0].matrix.channel(0).astype(np.float64).tocsr()
    ens = BernoulliEnsemble(1, patterns, PROJECTOR)
    y = np.asarray(m @ ens.signs().T.astype(np.float64), np.float32)  # (rows, patterns) = c⁺ − c⁻
    layout = MultilineLayout(PROJECTOR, width=2, lines=2)
    imgs = np.stack([m @ layout.image(f).ravel().astype(np.float64) for f in range(layout.frames)]).astype(np.float32)
    return truth, m, ens, y, layout, imgs


def timing(quick: bool, workers: int, ours: bool = True, peers: bool = True) -> None:
    camera = (120, 160) if quick else (480, 640)
    patterns = 128
    t0 = time.perf_counter()
    truth, m, ens, y, layout, imgs = seed_scale_problem(camera, patterns)
    n_rows = y.shape[0]
    nnz = np.diff(m.indptr)
    print(
        f"\n## 2. Recovery time at the seed's scale: camera {camera[0]}x{camera[1]} ({n_rows} rows), projector "
        f"{PROJECTOR[0]}x{PROJECTOR[1]}, {patterns} patterns, true non-zeros per row <= {int(nnz.max())} "
        f"(median {int(np.median(nnz))}); problem built in {time.perf_counter() - t0:.0f} s; {load()}\n"
    )
    results = []

    def err_rows(rec_matrix, rows) -> float:
        a = rec_matrix[rows].toarray()
        b = m[rows].toarray()
        return float(np.linalg.norm(a - b) / np.linalg.norm(b))

    sub = np.arange(0, n_rows, max(1, n_rows // 2048))[:2048]

    if ours:
        timing_ours(y, ens, layout, imgs, m, camera, patterns, workers, sub, results, err_rows)
    if peers:
        timing_peers(y, ens, m, patterns, workers, sub, results)
    print(f"\n| solver | wall time, all rows | minutes | CPU s / {workers} cores (min) | matrix error (sample) |")
    print("|---|---|---|---|---|")
    for label, t, cpu, e in results:
        c = "—" if cpu is None else f"{cpu / workers / 60:.2f}"
        print(f"| {label} | {t:.0f} s | {t / 60:.2f} | {c} | {e:.4f} |")
    print("\nSeed's Table I at 128 patterns: proposed 5.36 min (GPU), conventional ROMP 18.22 min (GPU), "
          "212.9 min (multithreaded CPU).")


def timing_ours(y, ens, layout, imgs, m, camera, patterns, workers, sub, results, err_rows) -> None:
    n_rows = y.shape[0]
    spec = SolverSpec(algorithm="romp", b=10, iterations=5, max_support=50)
    t0 = time.perf_counter()
    rec = recover_rows(y, ens, spec, executor=f"processes:{workers}", workers=workers, block_rows=4096)
    dt = time.perf_counter() - t0
    mat = rec.matrix.channel(0).tocsr()
    cpu = rec.diagnostics["worker_cpu_s"]
    results.append(("this project, conventional ROMP b=10 it=5 (float32 correlations, float64 QR)", dt, cpu, err_rows(mat, sub)))
    print(f"- conventional ROMP b=10 it=5, all {n_rows} rows, {workers} processes: wall {dt:.1f} s = {dt / 60:.2f} min, "
          f"worker CPU {cpu:.0f} s (/ {workers} cores = {cpu / workers / 60:.2f} min); "
          f"matrix error on a {sub.size}-row sample {results[-1][3]:.4f}", flush=True)

    t0 = time.perf_counter()
    nh = layout.n_images[0]
    h = strip_responses(imgs[:nh], layout, 0, camera, assign="kmeans", rng=0)
    v = strip_responses(imgs[nh:], layout, 1, camera, assign="kmeans", rng=0)
    t_strips = time.perf_counter() - t0
    flood = imgs[:nh].astype(np.float64).sum(axis=0)
    spec = SolverSpec(algorithm="precomputed", b=5, iterations=1, max_initial=50, max_support=55,
                      fallback_cap=patterns // 2)  # as cs-precomputed's defaults, plausibility check on
    rec = recover_rows(y, ens, spec, h=h, v=v, layout=layout, flood=flood, executor=f"processes:{workers}",
                       workers=workers, block_rows=4096)
    dt = time.perf_counter() - t0
    mat = rec.matrix.channel(0).tocsr()
    cpu = rec.diagnostics["worker_cpu_s"] + t_strips
    results.append(("this project, precomputed CS (64 multiline + 128, b=5)", dt, cpu, err_rows(mat, sub)))
    print(f"- precomputed CS 64 multiline + {patterns} Bernoulli, b=5, all rows: wall {dt:.1f} s = {dt / 60:.2f} min "
          f"(strip assignment {t_strips:.1f} s in the main process), worker CPU + strips {cpu:.0f} s "
          f"(/ {workers} cores = {cpu / workers / 60:.2f} min); {rec.diagnostics['fallback_rows']} rows redone by the "
          f"plausibility check; matrix error on the sample {results[-1][3]:.4f}", flush=True)


def timing_peers(y, ens, m, patterns, workers, sub, results) -> None:
    n_rows = y.shape[0]
    phi = ens.signs().astype(np.float64)
    ysub = y[sub].astype(np.float64)
    # ours on the same subset, at the same moment (same machine load as the peers)
    from reflectance6d.executors import open_executor

    spec = SolverSpec(algorithm="romp", b=10, iterations=5, max_support=50)
    with open_executor(f"processes:{workers}", preload=["capture.cs.batched"]) as ex:
        recover_rows(y[: 8 * workers], ens, spec, executor=ex, block_rows=8)  # start the pool, warm the caches
        t0 = time.perf_counter()
        rec = recover_rows(y[sub], ens, spec, executor=ex, block_rows=-(-sub.size // workers))
        dt = time.perf_counter() - t0
    est = rec.matrix.channel(0).toarray()
    e = float(np.linalg.norm(est - m[sub].toarray()) / np.linalg.norm(m[sub].toarray()))
    total = dt / sub.size * n_rows
    results.append((f"this project, conventional ROMP b=10 it=5, {workers} processes ({sub.size}-row subset, extrapolated)", total, rec.diagnostics["worker_cpu_s"] / sub.size * n_rows, e))
    print(f"- this project on the same {sub.size}-row subset, {workers} processes (pool started before): {dt:.1f} s -> "
          f"{total:.0f} s = {total / 60:.1f} min extrapolated; matrix error {e:.4f}", flush=True)
    try:
        import spams

        d = np.asfortranarray(phi / np.sqrt(patterns))
        times = {}
        for k in (256, sub.size):
            x = np.asfortranarray(ysub[:k].T)
            t0 = time.perf_counter()
            a = spams.omp(x, d, L=50, numThreads=workers)
            times[k] = time.perf_counter() - t0
        per_row = (times[sub.size] - times[256]) / (sub.size - 256)
        fixed = max(0.0, times[256] - 256 * per_row)
        est = a.toarray().T / np.sqrt(patterns)
        total = fixed + per_row * n_rows
        e = float(np.linalg.norm(est - m[sub].toarray()) / np.linalg.norm(m[sub].toarray()))
        results.append((f"SPAMS omp float64 L=50 numThreads={workers} (extrapolated)", total, None, e))
        print(f"- SPAMS omp float64 L=50, numThreads={workers}: {times[256]:.1f} s for 256 rows, {times[sub.size]:.1f} s for "
              f"{sub.size} rows -> fixed {fixed:.1f} s (Gram matrix) + {per_row * 1e3:.2f} ms/row -> {total:.0f} s = "
              f"{total / 60:.1f} min extrapolated to {n_rows} rows; matrix error {results[-1][3]:.4f}", flush=True)
    except ImportError:
        print("- SPAMS not installed (run with `uv run --group bench`): skipped")
    try:
        from sklearn.linear_model import orthogonal_mp
        from threadpoolctl import threadpool_limits

        k = 64
        with threadpool_limits(limits=workers), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            coef = orthogonal_mp(phi, ysub[:k].T, n_nonzero_coefs=50, precompute=False)
            dt = time.perf_counter() - t0
        total = dt / k * n_rows
        e = float(np.linalg.norm(coef.T - m[sub[:k]].toarray()) / np.linalg.norm(m[sub[:k]].toarray()))
        results.append((f"scikit-learn orthogonal_mp 50 non-zeros, {workers} BLAS threads (extrapolated)", total, None, e))
        print(f"- scikit-learn orthogonal_mp (precompute=False; the Gram variant needs a 2 GiB Gram matrix and was "
              f"slower per row here), {workers} BLAS threads: {dt:.1f} s for {k} rows -> {total:.0f} s = {total / 3600:.1f} h "
              f"extrapolated; matrix error {e:.4f}", flush=True)
    except ImportError:
        print("- scikit-learn not installed (run with `uv run --group bench`): skipped")



def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("accuracy", "timing", "peers", "all"), default="all",
                    help="peers: the timing problem with the peer solvers only")
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    print(f"# bench_cs ({'quick' if args.quick else 'full'}), {load()}")
    if args.part in ("accuracy", "all"):
        accuracy(args.quick)
    if args.part in ("timing", "all"):
        timing(args.quick, args.workers)
    if args.part == "peers":
        timing(args.quick, args.workers, ours=False)


if __name__ == "__main__":
    main()
