"""Field-store benchmark: bytes per entry, write/load time, relight time vs bandwidth bound.

    .venv/bin/python benchmarks/bench_store.py            # the full-size field of the issue
    .venv/bin/python benchmarks/bench_store.py --quick    # small smoke run

Data: synthetic RGB transports with locality (reflectance6d.store_synthetic): 480×640
camera, 768×1024 projector, ~50 entries per camera pixel (a 3×3 direct blur plus an
indirect tail within 48 projector pixels), float32 values. Two base views are
generated; the 16 positions are made from them by rolling the projector image down by
k rows (indices + k·Wp modulo the projector size) and scaling the values by
(1 + 0.01 k), so every position has its own arrays in memory and on disk.

Prints, for the field store (pcodec, float16 values unless noted):
- bytes on disk per stored entry (the seed stored three float32: 12 B);
- write time (durable: fsync before the commit marker) and load time per position;
- the dual relight ``p'' = Σ_k T_kᵀ c''_k`` over all positions (float64 accumulation)
  in memory (1 and 2 threads) and straight from the store, and the primal;
- the memory-bandwidth bound of the in-memory dual, for each of its two products:
  bytes the product must touch divided by the measured copy bandwidth (numpy copy of
  512 MB, read + written bytes per second, with 1 and 2 threads; the bound for 2
  threads uses the better of the two, since a second thread never lowers what the
  machine can move). ``rows`` (scatter over camera rows of the CSR as loaded):
  indices 4 B + values 6 B per entry, row pointer and light (8 + 24 B) per camera
  pixel, the float64 RGB output read and written once per position (48 B per
  projector pixel). ``columns`` (gather over the packed transposes,
  reflectance6d.relight_packed): 8 B per entry and one 8 B header per column and
  segment (the streams as built also hold the pad records that round each segment up
  to 4 and a short zero tail; those are not counted, so padding cannot flatter the
  ratio; the product walks the headers and reads the column offsets only where a task
  starts, so they are not counted either), the float32 4-lane light (16 B per camera
  pixel) and the output's read and write per projector pixel and position (48 B);
- next to each, the time of a read-only pass over the bytes its entries occupy (the
  floor of any product that reads every entry once, at this machine's read
  bandwidth, which is lower than its copy bandwidth counted in both directions);
- for the columns, the kernels alone: what the call around them (lights, tasks,
  output) adds is the difference;
- the primal over the CSR, then over packed rows (``MemorySource.build_packed_rows``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from reflectance6d import relight  # noqa: E402
from reflectance6d.relight_tasks import MemorySource  # noqa: E402
from reflectance6d.store import FieldStore, ViewKey  # noqa: E402
from reflectance6d.store_synthetic import synthetic_transport  # noqa: E402
from reflectance6d.transport import SparseTransport, Transport  # noqa: E402


def derived_view(base: Transport, k: int) -> Transport:
    m = base.levels[0].matrix
    n_proj = base.n_projector
    wp = base.projector_shape[1]
    idx = ((m.indices.astype(np.int64) + k * wp) % n_proj).astype(np.int32)
    data = (m.data * np.float32(1.0 + 0.01 * k)).astype(np.float32)
    return Transport.flat(SparseTransport(m.shape, m.indptr.copy(), idx, data), base.camera_shape, base.projector_shape)


def copy_bandwidth(n_threads: int, nbytes: int = 512 * 2**20, repeats: int = 5) -> float:
    """Bytes read + written per second by numpy copies of ``nbytes`` split over threads."""
    a = np.random.default_rng(0).random(nbytes // 8)
    b = np.empty_like(a)
    np.copyto(b, a)
    parts = np.array_split(np.arange(a.size), n_threads)
    bounds = [(int(p[0]), int(p[-1]) + 1) for p in parts]

    def work(lo, hi):
        np.copyto(b[lo:hi], a[lo:hi])

    return 2 * a.nbytes / best_threaded(work, bounds, repeats)


def best_threaded(work, args: list[tuple], repeats: int) -> float:
    """Best wall time (s) of running ``work(*a)`` for every ``a`` in ``args``, one thread each."""
    best = np.inf
    for _ in range(repeats):
        ts = [threading.Thread(target=work, args=a) for a in args]
        t0 = time.perf_counter()
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        best = min(best, time.perf_counter() - t0)
    return best


@numba.njit(nogil=True, cache=True)
def _headers(offsets, stream):  # pragma: no cover - compiled
    """Segment headers in a packed stream (one or more per column)."""
    n = 0
    for j in range(offsets.shape[0] - 1):
        w = offsets[j]
        while True:
            h = stream[w]
            n += 1
            w += 1 + np.int64((h >> np.uint64(32)) & np.uint64(0x7FFFFFFF))
            if (h >> np.uint64(63)) == 0:
                break
    return n


def essential_stream_bytes(form, nnz: int) -> int:
    """8 B per entry and per segment header of a packed form: its stream without the
    pad records and the tail."""
    return 8 * (nnz + int(_headers(form.offsets, form.stream)))


@numba.njit(nogil=True, cache=True)
def _sum_words(words):  # pragma: no cover - compiled
    s = np.uint64(0)
    for i in range(words.shape[0]):
        s += words[i]
    return s


def read_bandwidth(arrays, n_threads: int, repeats: int = 3) -> float:
    """Bytes per second of one read-only pass over ``arrays`` (summed as uint64 words,
    which the compiler vectorises), split over threads: the floor of any product
    that reads each entry once."""
    words = [np.ascontiguousarray(a).reshape(-1).view(np.uint8)[: a.nbytes // 8 * 8].view(np.uint64) for a in arrays]
    parts = [[np.array_split(w, n_threads)[t] for w in words] for t in range(n_threads)]
    _sum_words(words[0][:8])

    def work(ws):
        for w in ws:
            _sum_words(w)

    return sum(w.nbytes for w in words) / best_threaded(work, [(p,) for p in parts], repeats)


def kernels_alone(mem, lights, n_threads: int, repeats: int = 7) -> float:
    """Best wall time (s) of the column products alone over every view and level: the
    lights prepared beforehand, each thread taking its share of every view's columns
    into one output per grid and thread, no executor, no planning."""
    items = []
    for k in mem.keys():
        for li in range(len(mem.view(k).levels)):
            form = mem.columns(k, li)
            x, factor = form.light(lights[k].reshape(form.n_camera, -1))
            items.append((form, x, factor * mem.scale(k, li)))
    parts = []
    for t in range(n_threads):
        outs, part = {}, []
        for form, x, scale in items:
            j0, j1 = form.n_cols * t // n_threads, form.n_cols * (t + 1) // n_threads
            out = outs.setdefault(form.n_cols, np.zeros((j1 - j0, mem.channels)))
            part.append((form, x, scale, j0, j1, out))
        parts.append((part,))

    def work(part):
        for form, x, scale, j0, j1, out in part:
            form.dual_into(x, out, j0, j1, scale=scale)

    return best_threaded(work, parts, repeats)


def timed(fn, repeats: int = 3):
    """(best wall time in s over ``repeats`` calls, the last call's result)."""
    best, _median, out = timed_spread(fn, repeats)
    return best, out


def timed_spread(fn, repeats: int):
    """(best, median wall time in s over ``repeats`` calls, the last call's result)."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times)), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small field (120×160 camera, 192×256 projector, 4 positions)")
    ap.add_argument("--positions", type=int, default=None)
    ap.add_argument("--dir", type=Path, default=None, help="where to write the field (default: a temp dir)")
    ap.add_argument("--keep", action="store_true", help="keep the field on disk")
    args = ap.parse_args(argv)
    cam, proj, n_pos = ((120, 160), (192, 256), 4) if args.quick else ((480, 640), (768, 1024), 16)
    n_pos = args.positions or n_pos
    work = Path(tempfile.mkdtemp(prefix="bench_store_", dir=args.dir))
    print(f"# bench_store: {n_pos} positions, camera {cam[0]}x{cam[1]}, projector {proj[0]}x{proj[1]}, "
          f"~50 entries/pixel, RGB; {os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.1f}")
    try:
        t0 = time.perf_counter()
        bases = [synthetic_transport(cam, proj, nnz_per_pixel=50, rng=b) for b in range(2)]
        views = [bases[k % 2] if k < 2 else derived_view(bases[k % 2], k) for k in range(n_pos)]
        nnz = [v.nnz for v in views]
        print(f"generated in {time.perf_counter() - t0:.1f} s; entries per position {np.mean(nnz) / 1e6:.2f} M "
              f"({np.mean(nnz) / (cam[0] * cam[1]):.1f} per camera pixel)")

        # ---- bytes per entry, per codec/precision (one position each)
        print("\n## bytes on disk per stored entry (one position; seed: 3 x float32 = 12 B)")
        for dtype, comp in [("float16", "pcodec"), ("float16", "blosc"), ("float32", "pcodec")]:
            s = FieldStore.create(work / f"size_{dtype}_{comp}.r6d", projector_shape=proj, channels=3,
                                  value_dtype=dtype, compression=comp)
            t_w, _ = timed(lambda: s.write_position(0, views[0], replace=True), repeats=1)
            b = s.nbytes(0)
            print(f"{dtype:8s} {comp:7s}: {b / nnz[0]:5.2f} B/entry ({b / 1e6:6.1f} MB), {12 * nnz[0] / b:4.2f}x "
                  f"smaller than 12 B; write {t_w:.2f} s")
            shutil.rmtree(s.path)

        # ---- the field: write and load per position
        print(f"\n## write / load per position (float16, pcodec, durable), {n_pos} positions")
        store = FieldStore.create(work / "field.r6d", projector_shape=proj, channels=3, value_dtype="float16")
        w_times = []
        for k, v in enumerate(views):
            t = time.perf_counter()
            store.write_position(k, v, capture={"synthetic": True})
            w_times.append(time.perf_counter() - t)
        total_b = store.nbytes()
        print(f"write: median {np.median(w_times):.2f} s, max {np.max(w_times):.2f} s per position; field "
              f"{total_b / 1e9:.2f} GB, {total_b / sum(nnz):.2f} B/entry")
        r_times = [timed(lambda k=k: store.read_view(k), repeats=1)[0] for k in range(min(n_pos, 4))]
        print(f"load as Transport (float32 values): median {np.median(r_times):.2f} s per position")
        t_load, mem = timed(lambda: MemorySource.from_store(store), repeats=1)
        csr_bytes = mem.nbytes
        print(f"load raw for relighting (float16 kept, {os.cpu_count()} threads): {t_load / n_pos:.2f} s per position, "
              f"{csr_bytes / 1e9:.2f} GB in memory")
        t_tr, _ = timed(lambda: mem.build_transposed(), repeats=1)
        forms = [mem.columns(k, li) for k in mem.keys() for li in range(len(mem.view(k).levels))]
        packed_bytes = sum(f.nbytes for f in forms)
        print(f"packed transposes for the gathering dual ({os.cpu_count()} threads): {t_tr / n_pos:.2f} s per position, "
              f"+{(mem.nbytes - csr_bytes) / 1e9:.2f} GB ({packed_bytes / sum(nnz):.2f} B per entry)")
        del views, bases

        # ---- relight
        rng = np.random.default_rng(0)
        keys = store.keys()
        lights = {k: rng.uniform(0, 1, cam + (3,)) for k in keys}
        n_cam = cam[0] * cam[1]
        n_proj = proj[0] * proj[1]
        # bytes each product must move at least once per relight (see the docstring)
        touched_rows = sum(nnz) * (4 + 6) + n_pos * n_cam * (8 + 24) + n_pos * n_proj * 3 * 8 * 2
        streams = [f.stream for f in forms]
        form_nnz = [int(lv.block_ptr[-1]) for k in mem.keys() for lv in mem.view(k).levels]
        essential = sum(essential_stream_bytes(f, n) for f, n in zip(forms, form_nnz))
        touched_cols = essential + n_pos * n_proj * 3 * 8 * 2 + n_pos * n_cam * 16
        bw1, bw2_measured = copy_bandwidth(1), copy_bandwidth(2)
        bw2 = max(bw1, bw2_measured)
        csr_entries = [a for lvs in mem._views.values() for (_g, *arrs, _s) in lvs for a in arrs[1:3]]
        print(f"\n## dual relight of {n_pos} positions (float64 accumulation)")
        print(f"copy bandwidth {bw1 / 1e9:.1f} GB/s (1 thread), {bw2_measured / 1e9:.1f} GB/s (2 threads), read + "
              f"written bytes; the 2-thread bound uses {bw2 / 1e9:.1f} GB/s")
        print(f"packed streams: {sum(st.nbytes for st in streams) / 1e9:.2f} GB as built, {essential / 1e9:.2f} GB "
              f"of entries and headers (what the bound counts)")
        relight.dual(mem, {keys[0]: lights[keys[0]]})  # compile / warm
        ref = None
        for product, touched, entries, what in [("columns", touched_cols, streams, "packed streams"),
                                                 ("rows", touched_rows, csr_entries, "CSR indices + values")]:
            entry_bytes = sum(a.nbytes for a in entries)
            rd1, rd2 = read_bandwidth(entries, 1), read_bandwidth(entries, 2)
            print(f"{product}: bytes touched {touched / 1e9:.2f} GB; bandwidth bound {touched / bw1:.3f} s (1 thread), "
                  f"{touched / bw2:.3f} s (2 threads)")
            print(f"  read-only pass over the {entry_bytes / 1e9:.2f} GB of {what} (no arithmetic): "
                  f"{entry_bytes / rd1:.3f} s = {rd1 / 1e9:.1f} GB/s (1 thread), {entry_bytes / rd2:.3f} s = "
                  f"{rd2 / 1e9:.1f} GB/s (2 threads)")
            for spec, bw in [("serial", bw1), ("threads:2", bw2)]:
                t, t_med, img = timed_spread(
                    lambda spec=spec, product=product: relight.dual(mem, lights, executor=spec, product=product), 7)
                ref = img if ref is None else ref
                print(f"  in memory, {product}, {spec:10s}: {t:.3f} s = {t / (touched / bw):.2f}x the bound "
                      f"(median of 7 {t_med:.3f} s; {sum(nnz) / t / 1e6:.0f} M entries/s); max rel diff vs first "
                      f"{np.abs(img - ref).max() / np.abs(ref).max():.1e}")
            if product == "columns":
                k1, k2 = kernels_alone(mem, lights, 1), kernels_alone(mem, lights, 2)
                print(f"  the kernels alone (lights prepared, no executor): {k1:.3f} s = {k1 / (touched / bw1):.2f}x "
                      f"(1 thread), {k2:.3f} s = {k2 / (touched / bw2):.2f}x (2 threads)")
        for spec in ["threads:2", "processes:2"]:
            relight.dual(store, {keys[0]: lights[keys[0]]}, executor=spec)  # warm workers/caches
            t, img = timed(lambda spec=spec: relight.dual(store, lights, executor=spec), repeats=1)
            print(f"from the store, {spec:11s}: {t:.2f} s ({t / n_pos:.2f} s per position, decode included); "
                  f"max rel diff {np.abs(img - ref).max() / np.abs(ref).max():.1e}")
        pattern = rng.uniform(0, 1, proj + (3,))
        t, primal_ref = timed(lambda: relight.primal(mem, pattern, executor="threads:2"))
        print(f"primal of {n_pos} positions in memory, threads:2: {t:.3f} s")
        held = mem.nbytes
        t_pack, _ = timed(lambda: mem.build_packed_rows(), repeats=1)
        t, got = timed(lambda: relight.primal(mem, pattern, executor="threads:2"))
        diff = max(np.abs(got[k] - primal_ref[k]).max() / np.abs(primal_ref[k]).max() for k in got)
        print(f"  over packed rows: {t:.3f} s (packing {t_pack / n_pos:.2f} s per position, "
              f"+{(mem.nbytes - held) / 1e9:.2f} GB); max rel diff {diff:.1e}")
        t, _ = timed(lambda: relight.area_light(mem, executor="threads:2"))
        print(f"area light over all {n_pos} positions in memory, threads:2: {t:.3f} s")
        if args.keep:
            print(f"\nfield kept at {store.path}")
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
