"""Projector–camera synchronisation: latency, stale and dropped frames.

Three things go wrong between ``projector.show`` and ``camera.capture`` on real rigs:

1. **latency**: the projector shows a frame some time after the graphics card sent it
   (input lag, frame interpolation, DLP processing) and the camera delivers frames
   some time after exposing them (USB buffering). :func:`measure_latency` flashes
   black/white patterns and times their arrival in captured frames;
   :class:`SyncedProjector` waits that long after every *changed* pattern.
2. **stale frames**: a frame that still shows the previous pattern (latency spike,
   a frame queued in the camera's buffer) or one of the few before it.
   :class:`SyncedCamera` compares the first frame after a pattern change with the
   frames of the last ``stale_history`` patterns at the same exposure (those that
   showed a different pattern); while it agrees with one of them within the
   camera's noise it re-acquires, up to
   ``stale_timeout_s`` after the change, and then accepts (the pattern change may
   really not be visible to this camera — e.g. a projector pixel outside its view).
   Frames whose timestamp says they were exposed before the pattern was on screen,
   or that repeat the previous frame's id, are re-acquired too.
3. **dropped frames**: a capture that times out is retried ``capture_retries`` times.

The wrappers are plain :class:`rig.interfaces.Projector` / :class:`Camera` objects, so a
:class:`rig.device_rig.DeviceRig` built from them is synchronised without change::

    state = SyncState(SyncSettings(latency_s=measure_latency(proj, cam).latency_s))
    rig = DeviceRig(SyncedProjector(proj, state), [SyncedCamera(cam, state)], ...)

The camera noise used by the comparison is measured on the fly from repeated
captures of one pattern (the black frames every DeviceRig takes first): the robust
std of the difference of two such frames, in DN; until then, a robust estimate from
the spatial gradient of the difference being judged stands in for it.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from reflectance6d.errors import ConfigError, DeviceError, DeviceTimeoutError

from ..interfaces import Camera, CameraWrapper, Projector, validate_pattern

__all__ = [
    "SyncSettings",
    "SyncStats",
    "SyncState",
    "SyncedProjector",
    "SyncedCamera",
    "LatencyResult",
    "measure_latency",
    "frames_differ",
]


@dataclass(frozen=True)
class SyncSettings:
    """latency_s : display-to-capture latency waited after every changed pattern (s)
    settle_s : extra margin added to the latency (s)
    stale_check : compare the first frame after a change with the frames of the
        ``stale_history`` previous patterns
    stale_history : how many previous patterns a stale frame may still show
    stale_timeout_s : how long after the change a frame that still looks like the
        previous pattern is re-acquired before it is accepted as genuinely unchanged (s)
    poll_s : pause between re-acquisitions (s)
    noise_sigmas : a pixel has changed when it differs by more than this many
        frame-difference noise stds ...
    min_change_dn : ... and by more than this many DN (quantisation, noise floor)
    min_changed_pixels : a frame has changed when at least this many pixels have
    capture_retries : re-tries of a capture that timed out (dropped frame)
    """

    latency_s: float = 0.0
    settle_s: float = 0.0
    stale_check: bool = True
    stale_history: int = 4
    stale_timeout_s: float = 0.5
    poll_s: float = 0.0
    noise_sigmas: float = 6.0
    min_change_dn: float = 1.5
    min_changed_pixels: int = 1
    capture_retries: int = 2

    def __post_init__(self):
        for name in ("latency_s", "settle_s", "stale_timeout_s", "poll_s", "min_change_dn"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"sync.{name}={v!r} must be a finite number >= 0")
        if self.noise_sigmas <= 0:
            raise ConfigError(f"sync.noise_sigmas={self.noise_sigmas!r} must be positive")
        if self.stale_history < 1:
            raise ConfigError(f"sync.stale_history={self.stale_history!r} must be >= 1")
        if self.min_changed_pixels < 1 or self.capture_retries < 0:
            raise ConfigError(
                f"sync.min_changed_pixels={self.min_changed_pixels!r} must be >= 1 and "
                f"sync.capture_retries={self.capture_retries!r} >= 0"
            )


@dataclass
class SyncStats:
    """Counters of one run (plain data for capture metadata).

    patterns : changed patterns shown
    stale_frames : captures rejected because they still showed the previous pattern
    stale_patterns : patterns that needed at least one such re-acquisition
    unchanged_accepted : patterns whose frame matched the previous one until the timeout
    early_frames : captures rejected by timestamp (exposed before the pattern was up)
    duplicate_frames : captures rejected because they repeated the previous frame id
    dropped_frames : captures that timed out and were retried
    wait_s : total time spent waiting for latency
    """

    patterns: int = 0
    stale_frames: int = 0
    stale_patterns: int = 0
    unchanged_accepted: int = 0
    early_frames: int = 0
    duplicate_frames: int = 0
    dropped_frames: int = 0
    wait_s: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class SyncState:
    """Shared by one SyncedProjector and its SyncedCameras."""

    settings: SyncSettings = field(default_factory=SyncSettings)
    stats: SyncStats = field(default_factory=SyncStats)
    generation: int = 0
    shown_s: float = float("-inf")
    pattern_keys: dict = field(default_factory=dict)  # generation -> digest of its pattern (recent ones)

    @property
    def ready_s(self) -> float:
        """Monotonic time from which a capture shows the current pattern."""
        return self.shown_s + self.settings.latency_s + self.settings.settle_s


class SyncedProjector(Projector):
    """Shows a pattern, then waits out the latency; a repeated pattern costs nothing."""

    def __init__(self, projector: Projector, state: SyncState) -> None:
        self.projector = projector
        self.state = state
        self._last: np.ndarray | None = None

    @property
    def shape(self):
        return self.projector.shape

    @property
    def channels(self):
        return self.projector.channels

    def show(self, pattern: np.ndarray) -> None:
        p = validate_pattern(pattern, self.shape, self.channels)
        if self._last is not None and np.array_equal(p, self._last):
            return
        self.projector.show(p)
        st = self.state
        st.shown_s = getattr(self.projector, "last_shown_s", None) or time.monotonic()
        st.generation += 1
        st.pattern_keys[st.generation] = hashlib.blake2b(p.tobytes(), digest_size=16).digest()
        for g in [g for g in st.pattern_keys if g < st.generation - 64]:
            del st.pattern_keys[g]
        st.stats.patterns += 1
        self._last = p.copy()
        wait = st.ready_s - time.monotonic()
        if wait > 0:
            time.sleep(wait)
            st.stats.wait_s += wait

    def close(self) -> None:
        self.projector.close()


def frames_differ(a: np.ndarray, b: np.ndarray, *, threshold_dn: float, min_pixels: int = 1) -> bool:
    """True when at least ``min_pixels`` pixels of (H, W, C) frames differ by > threshold_dn."""
    d = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))
    if d.ndim == 3:
        d = d.max(axis=2)
    return int(np.count_nonzero(d > threshold_dn)) >= min_pixels


class SyncedCamera(CameraWrapper):
    """Re-acquires frames that are stale, early, duplicated or dropped (module docstring)."""

    def __init__(self, camera: Camera, state: SyncState) -> None:
        super().__init__(camera)
        self.state = state
        self._refs: dict[float, list[tuple[int, np.ndarray]]] = {}  # exposure -> [(generation, frame)], oldest first
        self._noise: dict[float, float] = {}  # exposure -> std of a frame difference (DN)
        self._settled = -1
        self._last_id = None

    # -- capture ----------------------------------------------------------------------
    def _raw(self) -> np.ndarray:
        for attempt in range(self.state.settings.capture_retries + 1):
            try:
                return self.camera.capture()
            except DeviceTimeoutError:
                if attempt == self.state.settings.capture_retries:
                    raise
                self.state.stats.dropped_frames += 1
        raise AssertionError("unreachable")  # pragma: no cover

    def _fresh(self, deadline: float) -> np.ndarray:
        """A frame that is neither early (by timestamp) nor a repeat (by frame id)."""
        st = self.state
        while True:
            f = self._raw()
            t = getattr(self.camera, "last_frame_time_s", None)
            fid = getattr(self.camera, "last_frame_id", None)
            if t is not None and t < st.ready_s:
                st.stats.early_frames += 1
            elif fid is not None and fid == self._last_id:
                st.stats.duplicate_frames += 1
            else:
                self._last_id = fid
                return f
            if time.monotonic() > deadline:
                raise DeviceTimeoutError(
                    f"camera {type(self.camera).__name__} gave no frame exposed after the pattern change "
                    f"within {st.settings.stale_timeout_s} s (early or repeated frames); check its timestamps/buffering"
                )

    def _unchanged(self, frame: np.ndarray, ref: np.ndarray, exposure: float) -> bool:
        """True when ``frame`` equals ``ref`` within the noise.

        The noise is the frame-difference std measured on two captures of one pattern,
        or, until such a pair has been seen, estimated from this very difference image:
        the robust spread (MAD) of its horizontal neighbour differences / √2. A pattern
        change makes the difference piecewise smooth (zero gradient away from the edges
        of lit areas), so the estimate follows the noise, not the size of the change.
        """
        s = self.state.settings
        sigma = self._noise.get(exposure)
        if sigma is None:
            d = np.asarray(frame, np.float64) - ref
            g = np.diff(d, axis=1) if d.shape[1] > 1 else np.diff(d, axis=0)
            sigma = float(1.4826 * np.median(np.abs(g)) / np.sqrt(2)) if g.size else 0.0
        thr = max(s.min_change_dn, s.noise_sigmas * sigma)
        return not frames_differ(frame, ref, threshold_dn=thr, min_pixels=s.min_changed_pixels)

    def capture(self) -> np.ndarray:
        st = self.state
        s = st.settings
        deadline = max(st.ready_s, time.monotonic()) + s.stale_timeout_s
        f = self._fresh(deadline)
        gen = st.generation
        exp = float(self.camera.exposure_s)
        refs = self._refs.setdefault(exp, [])
        if refs and refs[-1][0] == gen and exp not in self._noise:
            # two frames of one pattern: measure the frame-difference noise once
            # (bit-identical frames are one frame delivered twice, not a noise sample)
            d = (np.asarray(f, np.float64) - refs[-1][1]).ravel()
            d = d[np.isfinite(d)]
            if d.size and np.any(d != 0):
                self._noise[exp] = float(1.4826 * np.median(np.abs(d - np.median(d))))
        # a frame may legitimately match an earlier pattern's frame if it is the same pattern
        key = st.pattern_keys.get(gen)
        older = [r for g, r in refs if g < gen and (key is None or st.pattern_keys.get(g) != key)]
        if s.stale_check and self._settled != gen and older:
            rejected = 0

            def stale(frame):
                return any(self._unchanged(frame, r, exp) for r in older)

            while stale(f):
                if time.monotonic() >= deadline:
                    st.stats.unchanged_accepted += 1
                    rejected = 0
                    break
                rejected += 1
                if s.poll_s:
                    time.sleep(s.poll_s)
                f = self._fresh(deadline + s.stale_timeout_s)
            if rejected:
                st.stats.stale_frames += rejected
                st.stats.stale_patterns += 1
        if s.stale_check:
            self._settled = gen
        if refs and refs[-1][0] == gen:
            refs[-1] = (gen, np.array(f, copy=True))
        else:
            refs.append((gen, np.array(f, copy=True)))
            del refs[: max(0, len(refs) - s.stale_history - 1)]
        return f


# ----------------------------------------------------------------------------- latency


@dataclass(frozen=True)
class LatencyResult:
    """latency_s : recommended wait (the largest measured arrival time, s)
    samples_s : arrival time of every flash: first capture start that shows it minus
        the time ``show`` returned (an upper bound of the true latency)
    capture_period_s : median time between polls (the measurement's resolution)
    low_level, high_level : mean raw value of the camera under the two flash patterns
    """

    latency_s: float
    samples_s: tuple[float, ...]
    capture_period_s: float
    low_level: float
    high_level: float

    def to_dict(self) -> dict:
        return {**asdict(self), "samples_s": list(self.samples_s)}


def _stable_level(camera: Camera, *, window_s: float, timeout_s: float, tol_fraction: float = 0.02) -> float:
    """Mean raw value once every capture of the last ``window_s`` seconds agrees."""
    t_start = time.monotonic()
    hist: list[tuple[float, float]] = []
    while True:
        now = time.monotonic()
        hist.append((now, float(np.mean(camera.capture()))))
        recent = [v for t, v in hist if t >= now - window_s]
        if now - t_start >= window_s and len(recent) >= 2:
            if max(recent) - min(recent) <= tol_fraction * max(abs(max(recent)), 1.0):
                return float(np.mean(recent))
        if now - t_start > timeout_s:
            raise DeviceTimeoutError(
                f"camera level did not settle within {timeout_s} s (levels of the last {window_s} s: "
                f"{min(recent):.2f}..{max(recent):.2f} DN); is the scene or the light flickering?"
            )


def measure_latency(
    projector: Projector,
    camera: Camera,
    *,
    flashes: int = 6,
    timeout_s: float = 3.0,
    settle_s: float = 1.0,
    low: float = 0.0,
    high: float = 1.0,
    min_contrast_dn: float = 5.0,
) -> LatencyResult:
    """Flash uniform ``low``/``high`` patterns and time their arrival in the camera.

    The camera should see a good part of the projected area; its mean raw value is
    the signal. Each flash's arrival is the start of the first capture whose mean
    has crossed the midpoint between the two settled levels. The two levels are read
    after ``settle_s`` seconds of agreeing captures, so ``settle_s`` must exceed the
    largest latency expected. Raises DeviceError if
    the camera sees less than ``min_contrast_dn`` between the levels, and
    DeviceTimeoutError if a flash does not arrive within ``timeout_s``.
    """
    if flashes < 1:
        raise ConfigError(f"flashes={flashes} must be >= 1")
    shape, ch = projector.shape, projector.channels
    pats = {lvl: np.full(tuple(shape) + (ch,), lvl, np.float32) for lvl in (low, high)}
    projector.show(pats[low])
    lo = _stable_level(camera, window_s=settle_s, timeout_s=timeout_s + settle_s)
    projector.show(pats[high])
    hi = _stable_level(camera, window_s=settle_s, timeout_s=timeout_s + settle_s)
    if abs(hi - lo) < min_contrast_dn:
        raise DeviceError(
            f"the camera barely sees the projector: mean level {lo:.2f} DN at pattern {low} and {hi:.2f} DN at "
            f"{high} (< {min_contrast_dn} DN apart); aim the camera at the projected area or raise the exposure"
        )
    mid = 0.5 * (lo + hi)
    samples, periods = [], []
    state_high = True
    for _ in range(flashes):
        target_high = not state_high
        projector.show(pats[high if target_high else low])
        t_show = getattr(projector, "last_shown_s", None) or time.monotonic()
        prev = None
        while True:
            t0 = time.monotonic()
            level = float(np.mean(camera.capture()))
            t_cap = getattr(camera, "last_frame_time_s", None) or t0
            if prev is not None:
                periods.append(t_cap - prev)
            prev = t_cap
            if (level > mid) == target_high:
                samples.append(max(0.0, t_cap - t_show))
                break
            if time.monotonic() - t_show > timeout_s:
                raise DeviceTimeoutError(f"flash to {'high' if target_high else 'low'} did not reach the camera within {timeout_s} s")
        state_high = target_high
    period = float(np.median(periods)) if periods else 0.0
    return LatencyResult(float(max(samples)), tuple(samples), period, lo, hi)
