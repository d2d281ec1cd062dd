"""Full-screen, pixel-exact projector output through pygame-ce (SDL2).

Why pygame-ce: it is actively maintained, its PyPI wheels bundle SDL2 (no system
libraries), and SDL2 gives exactly what a projector output needs — a borderless
*desktop* full-screen window on a chosen monitor (no video-mode switch), a renderer
whose ``present`` is synchronised with the display refresh (vsync), textures that are
copied 1:1 when their size equals the destination rectangle, and no colour
management (SDL applies no ICC profile or gamma ramp). GLFW/pyglet would need an
OpenGL textured-quad path written by hand for the same result.

"On screen" guarantee: with ``vsync=True`` SDL's ``present`` swaps at a vertical
blank; presenting the same frame ``confirm_swaps`` more times blocks until the
first swap has reached scan-out (a swap cannot complete before the previous one
has), so ``show`` returns once the frame is being displayed by the graphics card.
What happens after the cable (projector input lag, DLP colour wheels, camera
buffering) is measured by :func:`rig.devices.sync.measure_latency` and waited out by
:class:`rig.devices.sync.SyncedProjector`.

Pixel values: a pattern in [0, 1] is shown as 8-bit drive codes ``round(255·v)``
(:func:`pattern_to_codes`). Drive codes are not irradiance: a projector's response
(gamma) is measured and inverted by :mod:`rig.devices.radiometry`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import ConfigError, DeviceError

from ..interfaces import Projector, validate_pattern

__all__ = ["DisplaySettings", "DisplayProjector", "pattern_to_codes", "list_displays"]

#: SDL video drivers that draw into memory, not onto a screen
_NO_SCREEN_DRIVERS = {"dummy", "offscreen", "evdev"}

#: SDL_WINDOWPOS_UNDEFINED_DISPLAY(i) = this | i: "anywhere on display i"
_SDL_WINDOWPOS_UNDEFINED_MASK = 0x1FFF0000


@dataclass(frozen=True)
class DisplaySettings:
    """display : SDL display (monitor) index, 0 = primary; see :func:`list_displays`
    x11_display : X display name such as ":99"; exported as ``$DISPLAY`` before SDL
        starts (None = inherit the environment)
    shape : expected (H, W) pixels of that monitor; a mismatch is an error (catches a
        projector running at a scaled or wrong resolution). None = accept any
    region : (x, y, w, h) pixels of the monitor that patterns fill; the rest stays
        black. None = the whole monitor. The projector's ``shape`` is then (h, w)
    channels : 1 (grey patterns on all three primaries) or 3 (RGB patterns)
    vsync : synchronise presents with the refresh
    confirm_swaps : extra presents of the same frame after the first, so that ``show``
        returns only after the first swap happened (see module docstring)
    renderer : SDL render driver name ("opengl", "opengles2", "direct3d", "metal",
        "software"), None = SDL's first hardware-accelerated choice
    verify_first_frame : read the first frame back from the renderer and fail if any
        pixel differs from the requested codes (scaling or colour conversion)
    title : window title
    """

    display: int = 0
    x11_display: str | None = None
    shape: tuple[int, int] | None = None
    region: tuple[int, int, int, int] | None = None
    channels: int = 1
    vsync: bool = True
    confirm_swaps: int = 1
    renderer: str | None = None
    verify_first_frame: bool = True
    title: str = "reflectance6d projector"

    def __post_init__(self):
        if int(self.display) < 0:
            raise ConfigError(f"display={self.display!r} must be a display index >= 0")
        if self.channels not in (1, 3):
            raise ConfigError(f"display channels={self.channels!r}; expected 1 or 3")
        if self.confirm_swaps < 0:
            raise ConfigError(f"confirm_swaps={self.confirm_swaps!r} must be >= 0")
        if self.shape is not None:
            if len(self.shape) != 2 or min(self.shape) < 1:
                raise ConfigError(f"display shape={self.shape!r}; expected [H, W] of positive pixels")
            object.__setattr__(self, "shape", tuple(int(v) for v in self.shape))
        if self.region is not None:
            if len(self.region) != 4 or self.region[0] < 0 or self.region[1] < 0 or min(self.region[2:]) < 1:
                raise ConfigError(f"display region={self.region!r}; expected [x, y, w, h] with x, y >= 0 and w, h >= 1")
            object.__setattr__(self, "region", tuple(int(v) for v in self.region))


def pattern_to_codes(pattern: np.ndarray) -> np.ndarray:
    """(H, W, C) float in [0, 1] → (H, W, 3) uint8 drive codes ``round(255·v)``.

    A one-channel pattern drives all three primaries alike.
    """
    p = np.asarray(pattern, np.float32)
    if p.ndim == 2:
        p = p[:, :, None]
    codes = np.rint(np.clip(p, 0.0, 1.0) * 255.0).astype(np.uint8)
    if codes.shape[2] == 1:
        codes = np.repeat(codes, 3, axis=2)
    return np.ascontiguousarray(codes)


def _import_pygame():
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
        from pygame._sdl2 import video
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise DeviceError(
            "the display projector needs pygame-ce: install the 'display' extra "
            "(uv sync --extra display, or pip install 'reflectance6d[display]')"
        ) from exc
    return pygame, video


def _sdl_hints() -> None:
    # SDL reads hints from the environment when the video subsystem starts.
    os.environ.setdefault("SDL_VIDEO_MINIMIZE_ON_FOCUS_LOSS", "0")  # stay up when another monitor gets focus
    os.environ.setdefault("SDL_VIDEO_X11_NET_WM_BYPASS_COMPOSITOR", "1")  # no compositor in the path
    os.environ.setdefault("SDL_WINDOWS_DPI_AWARENESS", "permonitorv2")  # real pixels on Windows HiDPI
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")


def list_displays(*, x11_display: str | None = None) -> list[dict]:
    """The monitors SDL sees: ``[{"index": i, "width": W, "height": H}, ...]``."""
    if x11_display:
        os.environ["DISPLAY"] = x11_display
    pygame, _ = _import_pygame()
    _sdl_hints()
    was_init = pygame.display.get_init()
    pygame.display.init()
    try:
        return [{"index": i, "width": w, "height": h} for i, (w, h) in enumerate(pygame.display.get_desktop_sizes())]
    finally:
        if not was_init:
            pygame.display.quit()


class DisplayProjector(Projector):
    """A projector driven as a monitor: one borderless full-screen window.

    ``shape`` is (H, W) of the region patterns fill (the whole monitor by default).
    ``show(pattern)`` returns once the frame is on screen (see module docstring);
    ``last_shown_s`` is the ``time.monotonic()`` at which it returned. Pressing Escape
    in the window or closing it makes the next ``show`` raise DeviceError.
    """

    _open_count = 0  # SDL's video subsystem is per process: one projector window at a time

    def __init__(self, settings: DisplaySettings | None = None, **options) -> None:
        self._closed = True
        if settings is None:
            settings = DisplaySettings(**options)
        elif options:
            raise ConfigError(f"give either settings or options, not both (got {sorted(options)})")
        if DisplayProjector._open_count:
            raise DeviceError("a DisplayProjector is already open in this process; close it first (one per process)")
        self.settings = settings
        if settings.x11_display:
            os.environ["DISPLAY"] = settings.x11_display
        _sdl_hints()
        pygame, video = _import_pygame()
        self._pg, self._video = pygame, video
        try:
            pygame.display.init()
        except pygame.error as exc:
            raise DeviceError(f"SDL could not open the display (DISPLAY={os.environ.get('DISPLAY')!r}): {exc}") from exc
        self._closed = False
        DisplayProjector._open_count += 1
        driver = pygame.display.get_driver()
        if driver in _NO_SCREEN_DRIVERS:
            self.close()
            raise DeviceError(
                f"SDL fell back to its {driver!r} video driver, which shows nothing: no display reachable "
                f"(DISPLAY={os.environ.get('DISPLAY')!r}, WAYLAND_DISPLAY={os.environ.get('WAYLAND_DISPLAY')!r})"
            )
        sizes = pygame.display.get_desktop_sizes()
        if settings.display >= len(sizes):
            self.close()
            raise ConfigError(f"display={settings.display} but SDL sees {len(sizes)} display(s): {sizes} (W, H)")
        width, height = sizes[settings.display]
        self.screen_shape = (int(height), int(width))
        if settings.shape is not None and settings.shape != self.screen_shape:
            self.close()
            raise ConfigError(
                f"display {settings.display} runs at {width}×{height} (W×H) but the rig config expects "
                f"shape {list(settings.shape)} (H, W); set the projector to its native resolution or fix 'shape'"
            )
        if settings.region is not None:
            x, y, w, h = settings.region
            if x + w > width or y + h > height:
                self.close()
                raise ConfigError(f"region {list(settings.region)} (x, y, w, h) exceeds display {settings.display} of {width}×{height}")
            self._rect = (x, y, w, h)
        else:
            self._rect = (0, 0, width, height)
        pos = _SDL_WINDOWPOS_UNDEFINED_MASK | settings.display
        try:
            self._window = pygame.Window(settings.title, size=(width, height), position=(pos, pos), borderless=True)
            self._window.set_fullscreen(desktop=True)
            self._renderer = video.Renderer(self._window, index=self._driver_index(settings.renderer), vsync=settings.vsync)
        except pygame.error as exc:
            self.close()
            raise DeviceError(f"could not open a full-screen window on display {settings.display}: {exc}") from exc
        pygame.mouse.set_visible(False)
        out = self._renderer.get_viewport()
        if (out.width, out.height) != (width, height) or tuple(self._window.size) != (width, height):
            size = tuple(self._window.size)
            self.close()
            raise DeviceError(
                f"the full-screen window is {size[0]}×{size[1]} with a {out.width}×{out.height} drawable, not the "
                f"display's {width}×{height}: the desktop scales windows (HiDPI); patterns would not be pixel-exact"
            )
        self._texture = video.Texture(self._renderer, (self._rect[2], self._rect[3]), streaming=True)
        self._renderer.draw_color = (0, 0, 0, 255)
        self._frames = 0
        self.last_shown_s: float | None = None
        self.current_codes = np.zeros(self.shape + (3,), np.uint8)
        self.show(np.zeros(self.shape, np.float32))

    def _driver_index(self, name: str | None) -> int:
        if name is None:
            return -1
        names = [d.name for d in self._video.get_drivers()]
        if name not in names:
            raise ConfigError(f"renderer={name!r} is not available; SDL offers {names}")
        return names.index(name)

    @property
    def shape(self) -> tuple[int, int]:
        return (self._rect[3], self._rect[2])

    @property
    def channels(self) -> int:
        return self.settings.channels

    def _pump(self) -> None:
        pg = self._pg
        for ev in pg.event.get():
            if ev.type == pg.QUIT or (ev.type == pg.KEYDOWN and ev.key == pg.K_ESCAPE):
                raise DeviceError("the projector window was closed (Escape or window manager); capture stopped")

    def _draw(self) -> None:
        self._renderer.clear()
        x, y, w, h = self._rect
        self._texture.draw(dstrect=(x, y, w, h))

    def show(self, pattern: np.ndarray) -> None:
        """Show ``pattern`` (H, W[, C]) in [0, 1]; return once the frame is on screen."""
        if self._closed:
            raise DeviceError("DisplayProjector is closed")
        p = validate_pattern(pattern, self.shape, self.channels)
        codes = pattern_to_codes(p)
        self._pump()
        h, w = self.shape
        surf = self._pg.image.frombuffer(codes.tobytes(), (w, h), "RGB")
        self._texture.update(surf)
        self._draw()
        if self._frames == 0 and self.settings.verify_first_frame:
            self._verify(codes)
        self._renderer.present()
        for _ in range(self.settings.confirm_swaps):
            self._draw()
            self._renderer.present()
        self.current_codes = codes
        self._frames += 1
        self.last_shown_s = time.monotonic()

    def _verify(self, codes: np.ndarray) -> None:
        """Read the drawn frame back before presenting it; fail if it is not 1:1."""
        x, y, w, h = self._rect
        surf = self._renderer.to_surface()
        back = self._pg.surfarray.pixels3d(surf).transpose(1, 0, 2)[y : y + h, x : x + w]
        if back.shape != codes.shape or not np.array_equal(back, codes):
            bad = int(np.sum(np.any(back != codes, axis=2))) if back.shape == codes.shape else -1
            raise DeviceError(
                f"the renderer does not draw patterns 1:1 ({bad} of {w * h} pixels differ on read-back); "
                "try renderer: software, or check display scaling"
            )

    def close(self) -> None:
        if getattr(self, "_closed", True):
            return
        self._closed = True
        DisplayProjector._open_count -= 1
        for name in ("_texture", "_renderer"):
            if hasattr(self, name):
                delattr(self, name)
        if hasattr(self, "_window"):
            self._window.destroy()
        self._pg.display.quit()
