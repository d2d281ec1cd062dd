"""In-memory devices: a projector with a known response, cameras with known sensors.

They implement the same interfaces as the real backends (and pass the same contract
test suite), with every radiometric property known exactly so that the calibration
code can be scored against the truth:

- :class:`FakeProjector` — drive values are quantised to ``bits`` like a display, then
  emitted as ``black + (1 − black) · drive**gamma`` (relative irradiance, 1 = white).
  ``covered()`` emulates a lens cap (nothing emitted) for ambient measurements.
- :class:`FakeCamera` — raw DN ``= response(E · t · gain_dn) + dark`` with optional
  Poisson/read noise, quantised to ``bits`` and clipped at saturation; ``E`` comes from
  a ``light()`` callback (irradiance, (H, W, C)). ``response`` defaults to the identity
  (a linear sensor); a tone curve makes a non-linear camera.
- :class:`LaggedCamera` — wraps any camera: a background thread captures continuously
  and ``capture`` returns the frame captured ``lag_s`` earlier, like a camera with a
  pipeline delay or frame queue; a per-call ``lag_for_call`` makes latency spikes that
  deliver stale frames.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
from typing import Callable

import numpy as np

from reflectance6d.errors import ConfigError, DeviceError, DeviceTimeoutError

from ..interfaces import Camera, Projector, validate_pattern
from .base import DeviceCamera, check_exposure_s

__all__ = ["FakeProjector", "FakeCamera", "LaggedCamera", "gamma_response", "srgb_response"]


def gamma_response(gamma: float, full_scale: float) -> Callable[[np.ndarray], np.ndarray]:
    """Tone curve ``DN = full_scale · (x / full_scale) ** (1 / gamma)`` for x in DN."""

    def f(x: np.ndarray) -> np.ndarray:
        return full_scale * np.clip(x / full_scale, 0.0, None) ** (1.0 / gamma)

    return f


def srgb_response(full_scale: float) -> Callable[[np.ndarray], np.ndarray]:
    """The sRGB encoding curve (linear toe, 1/2.4 power) scaled to ``full_scale`` DN."""

    def f(x: np.ndarray) -> np.ndarray:
        u = np.clip(x / full_scale, 0.0, None)
        return full_scale * np.where(u <= 0.0031308, 12.92 * u, 1.055 * u ** (1 / 2.4) - 0.055)

    return f


class FakeProjector(Projector):
    """shape : (H, W); gamma, black_level : the emitted-light model; bits : drive depth."""

    def __init__(self, shape, channels: int = 1, *, gamma: float = 1.0, black_level: float = 0.0, bits: int | None = 8):
        if not 0.0 <= black_level < 1.0:
            raise ConfigError(f"black_level={black_level} must be within [0, 1)")
        if gamma <= 0:
            raise ConfigError(f"gamma={gamma} must be positive")
        self._shape = tuple(int(v) for v in shape)
        self._channels = int(channels)
        self.gamma = float(gamma)
        self.black_level = float(black_level)
        self.bits = bits
        self.drive = np.zeros(self._shape + (self._channels,), np.float32)
        self.shown = 0
        self.last_shown_s: float | None = None
        self._covered = False

    @property
    def shape(self):
        return self._shape

    @property
    def channels(self):
        return self._channels

    def show(self, pattern):
        p = validate_pattern(pattern, self._shape, self._channels)
        if self.bits is not None:
            levels = 2**self.bits - 1
            p = np.rint(p * levels) / levels
        self.drive = p.astype(np.float32)
        self.shown += 1
        self.last_shown_s = time.monotonic()

    def emitted(self) -> np.ndarray:
        """(H, W, C) relative irradiance leaving the lens (0 while covered)."""
        if self._covered:
            return np.zeros_like(self.drive)
        return self.black_level + (1.0 - self.black_level) * self.drive.astype(np.float64) ** self.gamma

    @contextlib.contextmanager
    def covered(self):
        """Emulate a lens cap: nothing is emitted inside the block."""
        self._covered = True
        try:
            yield
        finally:
            self._covered = False


class FakeCamera(DeviceCamera):
    """A camera whose irradiance comes from ``light()`` (see module docstring).

    shape, channels : frame size; light : () -> (H, W, C) irradiance
    gain_dn : DN per unit irradiance per second before the response
    response : DN → DN tone curve (None = linear); bits : ADC depth (None = float, no clip)
    dark_dn, read_noise_dn, electrons_per_dn : sensor offsets and noise
    rng : numpy Generator for the noise
    """

    def __init__(
        self,
        shape,
        channels: int = 1,
        *,
        light: Callable[[], np.ndarray] | None = None,
        gain_dn: float = 1000.0,
        response: Callable[[np.ndarray], np.ndarray] | None = None,
        bits: int | None = 12,
        dark_dn: float = 0.0,
        read_noise_dn: float = 0.0,
        electrons_per_dn: float | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        super().__init__()
        self._shape = tuple(int(v) for v in shape)
        self._channels = int(channels)
        self._light = light or (lambda: np.ones(self._shape + (self._channels,)))
        self.gain_dn = float(gain_dn)
        self.response = response
        self.bits = bits
        self.dark_dn = float(dark_dn)
        self.read_noise_dn = float(read_noise_dn)
        self.electrons_per_dn = electrons_per_dn
        self._rng = rng or np.random.default_rng(0)
        self._exposure = 0.01
        self._frames = 0
        self.fail_next = 0  # the next N captures raise DeviceTimeoutError (dropped frames)
        linear = response is None
        self._report("exposure", "set", "simulated exposure time")
        self._report("gain", "set", f"fixed gain {gain_dn} DN per unit irradiance per second")
        self._report("auto_exposure", "set", "off")
        self._report("white_balance", "set", "off")
        self._report("gamma", "set" if linear else "unsupported",
                     "linear sensor" if linear else "the simulated camera applies a tone curve that cannot be switched off")

    @property
    def shape(self):
        return self._shape

    @property
    def channels(self):
        return self._channels

    @property
    def saturation_dn(self):
        return float(2**self.bits - 1) if self.bits else float("inf")

    @property
    def exposure_s(self):
        return self._exposure

    def set_exposure(self, seconds):
        self._check_open()
        self._exposure = check_exposure_s(seconds)

    def capture(self):
        self._check_open()
        if self.fail_next > 0:
            self.fail_next -= 1
            raise DeviceTimeoutError("FakeCamera: frame not delivered within its timeout (injected)")
        t0 = time.monotonic()
        e = np.asarray(self._light(), np.float64)
        if e.shape != self._shape + (self._channels,):
            raise DeviceError(f"light() returned shape {e.shape}, expected {self._shape + (self._channels,)}")
        x = np.maximum(e, 0.0) * self._exposure * self.gain_dn
        if self.electrons_per_dn is not None:
            x = self._rng.poisson(x * self.electrons_per_dn) / self.electrons_per_dn
        if self.read_noise_dn > 0:
            x = x + self._rng.normal(0.0, self.read_noise_dn, x.shape)
        if self.response is not None:
            x = self.response(x)
        x = x + self.dark_dn
        if self.bits is not None:
            x = np.clip(np.rint(x), 0, self.saturation_dn)
        self._frames += 1
        self.last_frame_time_s = t0
        self.last_frame_id = self._frames
        return x.astype(np.float32)


class LaggedCamera(DeviceCamera):
    """Delivers what ``camera`` saw ``lag_s`` seconds before each capture call.

    A background thread captures from ``camera`` every ``period_s`` seconds into a
    ring buffer; ``capture()`` waits until a frame grabbed after ``now − lag`` exists
    and returns the latest frame grabbed at or before ``now − lag`` (right after
    start-up, when the buffer is shorter than the lag, the oldest frame). ``lag_for_call(k)`` (k = 0, 1, ... counts capture calls)
    overrides the lag per call to make spikes. Timestamps are the call times (like
    a webcam, whose frames carry only the host's read time), so only image content
    reveals staleness.
    """

    def __init__(self, camera: Camera, lag_s: float, *, lag_for_call: Callable[[int], float] | None = None,
                 period_s: float = 0.004, history_s: float = 3.0) -> None:
        super().__init__()
        if lag_s < 0 or period_s <= 0:
            raise ConfigError(f"lag_s={lag_s} must be >= 0 and period_s={period_s} > 0")
        self.camera = camera
        self.lag_s = float(lag_s)
        self.lag_for_call = lag_for_call
        self.period_s = float(period_s)
        self._buf: collections.deque = collections.deque(maxlen=max(8, int(history_s / period_s)))
        self._cond = threading.Condition()
        self._calls = 0
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._controls = dict(getattr(camera, "controls", {}))
        self._thread = threading.Thread(target=self._run, name="LaggedCamera", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                t = time.monotonic()
                f = self.camera.capture()
                with self._cond:
                    self._buf.append((t, float(self.camera.exposure_s), f))
                    self._cond.notify_all()
                rest = self.period_s - (time.monotonic() - t)
                if rest > 0:
                    self._stop.wait(rest)
        except BaseException as exc:  # noqa: BLE001 - handed to the capturing thread
            with self._cond:
                self._error = exc
                self._cond.notify_all()

    @property
    def shape(self):
        return self.camera.shape

    @property
    def channels(self):
        return self.camera.channels

    @property
    def saturation_dn(self):
        return self.camera.saturation_dn

    @property
    def exposure_s(self):
        return self.camera.exposure_s

    def set_exposure(self, seconds):
        self.camera.set_exposure(seconds)

    def capture(self):
        self._check_open()
        call = self._calls
        self._calls += 1
        lag = self.lag_s if self.lag_for_call is None else float(self.lag_for_call(call))
        now = time.monotonic()
        cutoff = now - lag
        exp = float(self.camera.exposure_s)
        deadline = now + lag + 2.0
        with self._cond:
            while True:
                if self._error is not None:
                    raise DeviceError(f"LaggedCamera's grabber failed: {self._error}") from self._error
                same = [(t, f) for t, e, f in self._buf if e == exp]
                ok = [(t, f) for t, f in same if t <= cutoff]
                newer = [(t, f) for t, f in same if t > cutoff]
                if newer:
                    # the frame seen lag_s ago; right after start-up, the oldest there is
                    t, f = ok[-1] if ok else newer[0]
                    break
                if time.monotonic() > deadline:
                    raise DeviceTimeoutError(f"LaggedCamera: no frame from {lag:.3f} s ago at exposure {exp} s")
                self._cond.wait(0.05)
        self.last_frame_time_s = now
        self.last_frame_id = call
        return np.array(f, copy=True)

    def close(self):
        if not self._closed:
            self._stop.set()
            self._thread.join(timeout=2.0)
            self.camera.close()
        super().close()
