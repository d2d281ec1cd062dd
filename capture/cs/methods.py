"""The capture methods ``cs-romp`` and ``cs-precomputed`` (plan/observe interface).

``cs-romp`` — compressive dual photography with the modified ROMP (seed 002,
Fig. 5(a)): ``patterns`` Bernoulli ±1 patterns, each shown as a positive and a
negative image (``2 · patterns`` frames), then per camera pixel ``it`` ROMP
iterations adding up to ``b`` columns each.

``cs-precomputed`` — precomputed compressive sensing (Fig. 5(b)): first the
multiline images (``(Hp/w + Wp/w) / z`` frames), then the Bernoulli pairs; the
multiline images give each camera pixel an initial support, the least squares on
it is the pre-optimisation, and one ROMP cycle with a small ``b`` refines it.

Both plans store only what they need while frames arrive (the ± difference of each
Bernoulli pair and the channel mean of each multiline image) and do the recovery
in :meth:`result`, distributed over row blocks (see :mod:`capture.cs.batched`).
The Bernoulli seed is part of the settings, so it is stored with the capture's
settings and in every transport's ``meta["bernoulli"]``.

Noise: when ``threshold`` is None, :func:`capture.plan.capture` fills it in as
``threshold_sigmas · σ`` of the rig's measured noise. The multiline images are
binarised against it, and a row stops growing its support once its residual is
at the noise level of ``m`` ± differences (see ``CSRompPlan._stop_norm``).
"""

from __future__ import annotations

import contextlib
import math
import warnings
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import ConfigError, SamplingWarning
from reflectance6d.executors import open_executor
from reflectance6d.transport import Transport

from ..plan import Method, Plan, register_method
from .batched import RecoveredRows, SolverSpec, executor_spec, recover_rows
from .multiline import strip_responses
from .patterns import BernoulliEnsemble, MultilineLayout

__all__ = [
    "CSRompSettings",
    "CSPrecomputedSettings",
    "CSRomp",
    "CSPrecomputed",
    "identification_cap",
    "known_support_cap",
]


def identification_cap(m: int) -> int:
    """Most non-zeros a row may get by identification from ``m`` measurements: ``m // 2``.

    A K-sparse solution of ``m`` generic measurements is unique only when ``2K ≤ m``
    (the spark bound); beyond it the least squares can fit the measurements with
    wrong columns, so supports are capped there.
    """
    return max(1, m // 2)


def known_support_cap(m: int) -> int:
    """Most non-zeros on a support known in advance (multiline): ``m − max(4, m // 8)``.

    The least squares then stays overdetermined by a margin, which keeps its noise
    gain bounded (a random ±1 matrix of ``m`` rows and ``K`` columns has condition
    number about ``(1 + sqrt(K/m)) / (1 − sqrt(K/m))``).
    """
    return max(1, m - max(4, m // 8))


@dataclass(frozen=True)
class _Common:
    patterns: int = 128
    seed: int = 0
    nonnegative: bool = False
    threshold: float | None = None
    threshold_sigmas: float = 3.0
    drop_tol: float = 1e-2
    executor: str = "auto"
    workers: int = 0
    block_rows: int = 4096
    batch_rows: int = 128
    progress: bool = False


@dataclass(frozen=True)
class CSRompSettings(_Common):
    """Settings of ``cs-romp``.

    patterns : Bernoulli ±1 patterns (frames = 2 · patterns)
    seed : seed of the Bernoulli patterns (stored with the capture)
    b : columns identified per iteration; iterations : ROMP iterations ``it``
    nonnegative : constrain the transport to be ≥ 0
    threshold : noise threshold in linear units (None = threshold_sigmas · rig σ)
    drop_tol : relative remainder below which a new column counts as collinear
    executor : "auto" (serial for one block of rows, else ``processes:workers``) or a
        :mod:`reflectance6d.executors` spec ("serial", "threads:N", "processes:N",
        "dask-local:N", "dask:tcp://HOST:PORT"); workers : processes for "auto" (0 = cores)
    block_rows : camera rows per task; batch_rows : rows per vectorised batch
    progress : show a progress line while recovering
    """

    b: int = 10
    iterations: int = 5


@dataclass(frozen=True)
class CSPrecomputedSettings(_Common):
    """Settings of ``cs-precomputed`` (the seed: 64 multiline images, w = 2, z = 2, b = 5).

    patterns : Bernoulli ±1 patterns after the multiline images (frames = 2 · patterns)
    line_width : strip width ``w`` (projector pixels); lines_at_once : ``z``
    assign : how the lit pixels of a multiline image are split between its strips,
        "kmeans" (the seed) or "candidates" (every strip, resolved by least squares)
    relative_threshold : binarisation relative to each pixel's peak strip response
    max_initial : most initial non-zeros per row (the seed: 50)
    b : columns added by the ROMP cycle; cycles : ROMP cycles (the seed: 1)
    plausibility : redo rows whose ℓ1 norm exceeds 1.5 × their floodlit response (the
        sum of the horizontal multiline images) with at most ``patterns // 2``
        non-zeros: a wrong initial support that nearly fills the patterns' degrees of
        freedom otherwise amplifies errors (not in the seed)
    Other fields as in :class:`CSRompSettings`.
    """

    patterns: int = 64
    line_width: int = 2
    lines_at_once: int = 2
    assign: str = "kmeans"
    relative_threshold: float = 0.1
    max_initial: int = 50
    b: int = 5
    cycles: int = 1
    plausibility: bool = True


class _CSPlan(Plan):
    """Shared plan: optional multiline images, then Bernoulli ± pairs."""

    method_name = "cs"

    def __init__(self, projector_shape, camera_shapes, channels, settings, executor: Executor | None):
        super().__init__(projector_shape, camera_shapes, channels)
        s = settings
        if s.patterns < 1:
            raise ConfigError(f"patterns={s.patterns} must be >= 1")
        if s.threshold_sigmas <= 0:
            raise ConfigError(f"threshold_sigmas={s.threshold_sigmas} must be positive")
        if s.threshold is not None and s.threshold < 0:
            raise ConfigError(f"threshold={s.threshold} must be >= 0 (or None for the rig's noise)")
        self.settings = s
        self._executor = executor
        self.ensemble = BernoulliEnsemble(int(s.seed), int(s.patterns), self.projector_shape)
        self.layout = self._layout()
        self._n_multi = 0 if self.layout is None else self.layout.frames
        self._total = self._n_multi + self.ensemble.frames
        self._next = 0
        n_cams = [h * w for h, w in self.camera_shapes]
        self._multi = [np.zeros((self._n_multi, n), np.float32) for n in n_cams]
        self._y = [np.zeros((n, s.patterns, channels), np.float32) for n in n_cams]
        self._positive: list[np.ndarray] | None = None
        self.warnings: list[str] = []
        # the solver settings, and any warning about too few patterns, before any frame
        self.spec = self._spec()

    def _layout(self) -> MultilineLayout | None:
        return None

    # -- ask / observe -------------------------------------------------------------
    @property
    def frames_total(self) -> int:
        return self._total

    def next_pattern(self):
        if self._next >= self._total:
            return None
        if self._next < self._n_multi:
            return self.layout.image(self._next)
        return self.ensemble.image(self._next - self._n_multi)

    def observe(self, frames):
        if self._next >= self._total:
            raise ConfigError(f"observe() called after all {self._total} frames were observed")
        f = self._next
        if f < self._n_multi:
            for k, fr in enumerate(frames):
                self._multi[k][f] = np.asarray(fr, np.float32).reshape(-1, self.channels).mean(axis=1)
        else:
            pattern, negative = divmod(f - self._n_multi, 2)
            flat = [np.asarray(fr, np.float32).reshape(-1, self.channels) for fr in frames]
            if not negative:
                self._positive = flat
            else:
                for k, fr in enumerate(flat):
                    self._y[k][:, pattern, :] = self._positive[k] - fr
                self._positive = None
        self._next += 1
        self.frames_observed += 1

    # -- result --------------------------------------------------------------------
    def _sigma(self) -> float:
        s = self.settings
        return 0.0 if s.threshold is None else float(s.threshold) / float(s.threshold_sigmas)

    def _spec(self) -> SolverSpec:
        raise NotImplementedError

    def _warn(self, msg: str) -> None:
        self.warnings.append(msg)
        warnings.warn(msg, SamplingWarning, stacklevel=3)

    def _recover(self, k: int, spec: SolverSpec, executor) -> RecoveredRows:
        s = self.settings
        return recover_rows(
            self._y[k], self.ensemble, spec, executor=executor, block_rows=s.block_rows,
            progress=s.progress, label=f"{self.method_name} camera {k}", **self._multiline_inputs(k),
        )

    def _multiline_inputs(self, k: int) -> dict:
        return {}

    def result(self):
        if self._next < self._total:
            raise ConfigError(f"result() called after {self._next} of {self._total} frames")
        spec = self.spec
        s = self.settings
        if self._executor is not None:
            ctx = contextlib.nullcontext(self._executor)
        else:  # one executor for every camera (one pool start for a mirror array's views)
            n_blocks = sum(-(-h * w // s.block_rows) for h, w in self.camera_shapes)
            ctx = open_executor(executor_spec(s.executor, s.workers, n_blocks), preload=["capture.cs.batched"])
        out = []
        with ctx as ex:
            for k, shape in enumerate(self.camera_shapes):
                rec = self._recover(k, spec, ex)
                meta = self._meta(spec, rec)
                if rec.hit_cap.mean() > 0.01:
                    self._warn(
                        f"{int(rec.hit_cap.sum())} of {rec.hit_cap.size} rows of camera {k} reached the support cap "
                        f"of {spec.cap} non-zeros with the residual above the noise level: their reflectance "
                        f"functions need more than {s.patterns} patterns (or a larger b/iterations)"
                    )
                meta["warnings"] = list(self.warnings)
                out.append(Transport.flat(rec.matrix, shape, self.projector_shape, meta))
        return out

    def _meta(self, spec: SolverSpec, rec: RecoveredRows) -> dict:
        rel = np.divide(rec.residual, rec.norm, out=np.zeros_like(rec.residual), where=rec.norm > 0)
        nnz = np.diff(rec.matrix.indptr)
        return {
            "method": self.method_name,
            "bernoulli": self.ensemble.metadata(),
            "frames": int(self._total),
            "solver": {
                "algorithm": spec.algorithm, "b": spec.b, "iterations": spec.iterations, "cap": spec.cap,
                "nonnegative": spec.nonnegative, "stop_norm": spec.stop_norm, "drop_tol": spec.drop_tol,
            },
            "rows_hit_cap": int(rec.hit_cap.sum()),
            "relative_residual_median": float(np.median(rel)) if rel.size else 0.0,
            "relative_residual_p99": float(np.percentile(rel, 99)) if rel.size else 0.0,
            "nnz_per_row_max": int(nnz.max(initial=0)),
            "nnz_per_row_mean": float(nnz.mean()) if nnz.size else 0.0,
            "recovery": dict(rec.diagnostics),
        }


class CSRompPlan(_CSPlan):
    method_name = "cs-romp"

    def _spec(self) -> SolverSpec:
        s = self.settings
        if s.b < 1 or s.iterations < 1:
            raise ConfigError(f"cs-romp needs b >= 1 and iterations >= 1, got b={s.b}, iterations={s.iterations}")
        wanted = s.b * s.iterations
        cap = min(wanted, identification_cap(s.patterns))
        if cap < wanted:
            self._warn(
                f"{s.patterns} Bernoulli patterns cannot identify b·iterations = {wanted} non-zeros per row "
                f"(at most {identification_cap(s.patterns)} = patterns // 2 are identifiable): supports are "
                f"capped at {cap}; use at least {2 * wanted} patterns for {wanted} non-zeros"
            )
        return SolverSpec(
            algorithm="romp", b=s.b, iterations=s.iterations, max_support=cap,
            stop_norm=self._stop_norm(), drop_tol=s.drop_tol, nonnegative=s.nonnegative, batch_rows=s.batch_rows,
        )

    def _stop_norm(self) -> float:
        """Residual norm of pure noise: ``σ_d · sqrt(m + k · sqrt(2 m))``.

        A ± difference has noise ``σ_d = sqrt(2) σ``; the squared norm of ``m`` such
        values is ``σ_d² χ²_m`` (mean ``m``, standard deviation ``sqrt(2 m)``), so a
        residual below this bound (``k = threshold_sigmas``) is indistinguishable
        from noise and the row stops growing (the discrepancy principle).
        """
        m = float(self.settings.patterns)
        k = float(self.settings.threshold_sigmas)
        return math.sqrt(2.0) * self._sigma() * math.sqrt(m + k * math.sqrt(2.0 * m))


class CSPrecomputedPlan(CSRompPlan):
    method_name = "cs-precomputed"

    def _layout(self) -> MultilineLayout:
        s = self.settings
        return MultilineLayout(self.projector_shape, width=int(s.line_width), lines=int(s.lines_at_once))

    def _spec(self) -> SolverSpec:
        s = self.settings
        if s.b < 0 or s.cycles < 0 or s.max_initial < 0:
            raise ConfigError(f"cs-precomputed needs b, cycles, max_initial >= 0, got {s.b}, {s.cycles}, {s.max_initial}")
        wanted = s.max_initial + s.b * s.cycles
        cap = min(wanted, known_support_cap(s.patterns))
        if cap < wanted:
            self._warn(
                f"{s.patterns} Bernoulli patterns cannot resolve max_initial + b·cycles = {wanted} non-zeros "
                f"per row (at most {known_support_cap(s.patterns)} on a known support): supports are capped "
                f"at {cap}; use at least {wanted + max(4, wanted // 7)} patterns"
            )
        return SolverSpec(
            algorithm="precomputed", b=s.b, iterations=s.cycles, max_support=cap,
            max_initial=min(s.max_initial, cap), stop_norm=self._stop_norm(), drop_tol=s.drop_tol,
            nonnegative=s.nonnegative, batch_rows=s.batch_rows,
            fallback_cap=min(cap, identification_cap(s.patterns)) if s.plausibility else 0,
        )

    def _multiline_inputs(self, k: int) -> dict:
        s = self.settings
        nh = self.layout.n_images[0]
        thr = 0.0 if s.threshold is None else float(s.threshold)
        rng = np.random.default_rng(s.seed)
        hv = [
            strip_responses(
                imgs, self.layout, d, self.camera_shapes[k], threshold=thr,
                relative_threshold=s.relative_threshold, assign=s.assign, rng=rng,
            )
            for d, imgs in ((0, self._multi[k][:nh]), (1, self._multi[k][nh:]))
        ]
        flood = self._multi[k][:nh].astype(np.float64).sum(axis=0)  # every projector row lit once
        return {"h": hv[0], "v": hv[1], "layout": self.layout, "flood": flood}

    def _meta(self, spec, rec):
        meta = super()._meta(spec, rec)
        meta["multiline"] = self.layout.metadata() | {"assign": self.settings.assign}
        meta["initial_support_mean"] = float(rec.initial_size.mean()) if rec.initial_size.size else 0.0
        return meta


class _CSMethod(Method):
    def __init__(self, *, executor: Executor | None = None) -> None:
        """executor : an Executor (e.g. a Dask client's ``get_executor()``) used instead
        of the one named in the settings."""
        self.executor = executor


@register_method
class CSRomp(_CSMethod):
    name = "cs-romp"
    Settings = CSRompSettings

    def plan(self, projector_shape, camera_shapes, *, channels=1, settings=None):
        return CSRompPlan(projector_shape, camera_shapes, channels, settings or CSRompSettings(), self.executor)


@register_method
class CSPrecomputed(_CSMethod):
    name = "cs-precomputed"
    Settings = CSPrecomputedSettings

    def plan(self, projector_shape, camera_shapes, *, channels=1, settings=None):
        return CSPrecomputedPlan(projector_shape, camera_shapes, channels, settings or CSPrecomputedSettings(), self.executor)
