"""The projector behind one Protocol: an SDL2 full-screen window, or the virtual rig's.

A projector is a second display: :class:`SDLProjector` opens a borderless full-screen
window on it (pysdl2 with its bundled SDL2, ``pip install 'probescan[projector]'``,
imported only when a window is opened) and shows each pattern pixel for pixel, never
scaled (scaling would blur the fringes): a pattern must have the display's size. Present
waits for the vertical blank where the driver allows (vsync), so the time a pattern
appears is the next refresh plus the projector's own latency (DLP projectors buffer one
or two frames: measure it, see ``docs/session.md``).

:class:`VirtualProjector` records what it is shown on a clock and tells the virtual
cameras what is on the wall at any time, with a display latency, so that the pacing of a
capture (:func:`probescan.app.acquire.capture_sequence`) is tested for real.
"""

from __future__ import annotations

import ctypes
import math
import time
from typing import Any, Protocol, runtime_checkable

import numpy as np

from probescan.errors import HardwareError
from probescan.hardware.camera import Clock


@runtime_checkable
class Projector(Protocol):
    """Shows one image at a time until told otherwise.

    Attributes
    ----------
    size : tuple of int
        (width, height) in projector pixels; every image shown has this size.
    """

    size: tuple[int, int]

    def show(self, image: np.ndarray) -> None: ...

    def close(self) -> None: ...


def _check_image(image: np.ndarray, size: tuple[int, int], name: str) -> np.ndarray:
    image = np.asarray(image)
    w, h = size
    if (
        image.dtype != np.uint8
        or image.ndim not in (2, 3)
        or image.shape[:2] != (h, w)
        or (image.ndim == 3 and image.shape[2] != 3)
    ):
        raise HardwareError(
            f"projector {name}: shows {w}x{h} uint8 grey or RGB images, got "
            f"{image.dtype} {image.shape} (render the patterns at the projector's size)"
        )
    return image


def _sdl() -> Any:
    try:
        import sdl2
    except ImportError:
        raise HardwareError(
            "the projector window needs pysdl2: pip install 'probescan[projector]'"
        ) from None
    return sdl2


class SDLProjector:
    """A borderless full-screen window on one display, showing 8-bit images 1:1.

    What a real desktop does, and what is checked here:

    - SDL gives display bounds in logical coordinates: on a scaled (HiDPI) desktop a
      window of those bounds is drawn at the scale and resampled, which destroys
      one-pixel stripes. The process declares itself DPI-aware
      (``SDL_HINT_WINDOWS_DPI_AWARENESS``), the window asks for full resolution
      (``SDL_WINDOW_ALLOW_HIGHDPI``), and the renderer's output size in pixels must be
      the display mode's: otherwise the projector is refused, naming the scale.
      :attr:`size` is that size in pixels (what patterns must have).
    - Present must wait for the vertical blank: a renderer without vsync tears patterns
      across a refresh, and is refused unless ``require_vsync=False`` (a headless test).
    - :attr:`refresh_period_s` is the display mode's refresh period: a DLP projector makes
      grey levels by mirror modulation within each refresh, so exposures must be whole
      multiples of it (:func:`check_exposure`).

    Parameters
    ----------
    display : int
        SDL's display index (0 the primary; the projector is usually 1).
    title : str
    require_vsync : bool
        Refuse a renderer that does not synchronise with the vertical blank.
    sdl : module, optional
        The SDL2 binding (default pysdl2's ``sdl2``; tests pass a fake).

    Raises
    ------
    HardwareError
        pysdl2 missing, no such display, a scaled desktop, no vsync, or the window cannot
        be made (the message has SDL's reason; headless machines need
        ``SDL_VIDEODRIVER=dummy``).
    """

    def __init__(
        self,
        display: int = 0,
        *,
        title: str = "probescan projector",
        require_vsync: bool = True,
        sdl: Any = None,
    ):
        sdl2 = self._sdl = sdl if sdl is not None else _sdl()
        self.display = int(display)
        self.name = f"display {self.display}"
        # before the video subsystem starts: pixels, not the desktop's scaled points
        sdl2.SDL_SetHint(sdl2.SDL_HINT_WINDOWS_DPI_AWARENESS, b"permonitorv2")
        sdl2.SDL_SetHint(sdl2.SDL_HINT_VIDEO_HIGHDPI_DISABLED, b"0")
        if sdl2.SDL_InitSubSystem(sdl2.SDL_INIT_VIDEO) != 0:
            raise HardwareError(f"projector: cannot start SDL video ({self._error()})")
        self._video = True
        self._window = self._renderer = self._texture = None
        try:
            n = sdl2.SDL_GetNumVideoDisplays()
            if not 0 <= self.display < n:
                raise HardwareError(
                    f"projector: no display {self.display} ({n} display(s): 0..{n - 1}; is the "
                    "projector connected and the desktop extended to it?)"
                )
            rect = sdl2.SDL_Rect()
            sdl2.SDL_GetDisplayBounds(self.display, ctypes.byref(rect))
            mode = sdl2.SDL_DisplayMode()
            if sdl2.SDL_GetCurrentDisplayMode(self.display, ctypes.byref(mode)) != 0:
                raise HardwareError(f"projector: no display mode ({self._error()})")
            self.refresh_period_s = 1.0 / mode.refresh_rate if mode.refresh_rate > 0 else None
            flags = (
                sdl2.SDL_WINDOW_BORDERLESS
                | sdl2.SDL_WINDOW_FULLSCREEN_DESKTOP
                | sdl2.SDL_WINDOW_ALLOW_HIGHDPI
            )
            self._window = sdl2.SDL_CreateWindow(
                title.encode(), rect.x, rect.y, rect.w, rect.h, flags
            )
            if not self._window:
                raise HardwareError(f"projector: cannot open a window ({self._error()})")
            accel = sdl2.SDL_RENDERER_ACCELERATED | sdl2.SDL_RENDERER_PRESENTVSYNC
            self._renderer = sdl2.SDL_CreateRenderer(self._window, -1, accel) or (
                sdl2.SDL_CreateRenderer(self._window, -1, sdl2.SDL_RENDERER_SOFTWARE)
            )
            if not self._renderer:
                raise HardwareError(f"projector: no renderer ({self._error()})")
            info = sdl2.SDL_RendererInfo()
            sdl2.SDL_GetRendererInfo(self._renderer, ctypes.byref(info))
            self.vsync = bool(info.flags & sdl2.SDL_RENDERER_PRESENTVSYNC)
            if require_vsync and not self.vsync:
                name = info.name.decode(errors="replace") if info.name else "?"
                raise HardwareError(
                    f"projector {self.name}: the renderer ({name}) does not wait for the "
                    "vertical blank: patterns would tear across a refresh (enable vsync in "
                    "the graphics driver; a remote or virtual display has none)"
                )
            w, h = ctypes.c_int(), ctypes.c_int()
            sdl2.SDL_GetRendererOutputSize(self._renderer, ctypes.byref(w), ctypes.byref(h))
            self.size = (int(w.value), int(h.value))
            if self.size != (int(mode.w), int(mode.h)):
                scale = mode.w / rect.w if rect.w else float("nan")
                raise HardwareError(
                    f"projector {self.name}: the window renders {self.size[0]}x{self.size[1]} "
                    f"pixels on a {mode.w}x{mode.h} display (desktop scale {scale:.0%}): "
                    "patterns would be resampled and fine stripes lost; set this display's "
                    "scale to 100 % in the desktop settings"
                )
            self._texture = sdl2.SDL_CreateTexture(
                self._renderer,
                sdl2.SDL_PIXELFORMAT_RGB24,
                sdl2.SDL_TEXTUREACCESS_STREAMING,
                *self.size,
            )
            if not self._texture:
                raise HardwareError(f"projector: cannot make a texture ({self._error()})")
            sdl2.SDL_ShowCursor(sdl2.SDL_DISABLE)
        except BaseException:
            self.close()
            raise
        self.uploads = 0

    def _error(self) -> str:
        return self._sdl.SDL_GetError().decode(errors="replace") or "no reason given"

    @property
    def window_size(self) -> tuple[int, int]:
        """The window's size as SDL has it (the display's, when full screen)."""
        w, h = ctypes.c_int(), ctypes.c_int()
        self._sdl.SDL_GetWindowSize(self._window, ctypes.byref(w), ctypes.byref(h))
        return (w.value, h.value)

    def show(self, image: np.ndarray) -> None:
        """Upload ``image`` (H, W) or (H, W, 3) uint8 at the display's size and present it.

        Raises
        ------
        HardwareError
            Wrong size or type, or SDL refused the upload.
        """
        if self._texture is None:
            raise HardwareError(f"projector {self.name}: show after close")
        image = _check_image(image, self.size, self.name)
        rgb = np.ascontiguousarray(
            np.repeat(image[:, :, None], 3, axis=2) if image.ndim == 2 else image
        )
        sdl2 = self._sdl
        pitch = 3 * self.size[0]
        if (
            sdl2.SDL_UpdateTexture(self._texture, None, rgb.ctypes.data_as(ctypes.c_void_p), pitch)
            != 0
        ):
            raise HardwareError(f"projector {self.name}: texture upload failed ({self._error()})")
        self.uploads += 1
        sdl2.SDL_RenderClear(self._renderer)
        sdl2.SDL_RenderCopy(self._renderer, self._texture, None, None)
        sdl2.SDL_RenderPresent(self._renderer)
        sdl2.SDL_PumpEvents()  # keeps the window responsive to the desktop

    def read_back(self) -> np.ndarray:
        """What the renderer holds now, (H, W, 3) uint8 RGB (a check that the upload ran)."""
        w, h = self.size
        out = np.empty((h, w, 3), np.uint8)
        sdl2 = self._sdl
        sdl2.SDL_RenderCopy(self._renderer, self._texture, None, None)
        if sdl2.SDL_RenderReadPixels(self._renderer, None, sdl2.SDL_PIXELFORMAT_RGB24,
                                     out.ctypes.data_as(ctypes.c_void_p), 3 * w) != 0:  # fmt: skip
            raise HardwareError(f"projector {self.name}: cannot read back ({self._error()})")
        return out

    def close(self) -> None:
        sdl2 = self._sdl
        if self._texture:
            sdl2.SDL_DestroyTexture(self._texture)
        if self._renderer:
            sdl2.SDL_DestroyRenderer(self._renderer)
        if self._window:
            sdl2.SDL_DestroyWindow(self._window)
        self._texture = self._renderer = self._window = None
        if self._video:
            self._video = False
            sdl2.SDL_QuitSubSystem(sdl2.SDL_INIT_VIDEO)

    def __enter__(self) -> SDLProjector:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def check_exposure(exposure_s: float, refresh_period_s: float | None, name: str = "") -> None:
    """Refuse an exposure that is not a whole number of the projector's refresh periods.

    A DLP projector makes each grey level by switching its mirrors many times within one
    refresh: an exposure that ends part-way through a refresh catches a part of that
    sequence, and the phase-shifted fringes band. Whole multiples within 1 % (or 50 us)
    pass; ``refresh_period_s`` None (unknown) passes.

    Raises
    ------
    HardwareError
        Naming the nearest whole multiples.
    """
    if refresh_period_s is None or refresh_period_s <= 0:
        return
    n = exposure_s / refresh_period_s
    k = max(1, round(n))
    if abs(n - k) * refresh_period_s <= max(0.01 * refresh_period_s, 50e-6) and n >= 0.99:
        return
    lo, hi = max(1, math.floor(n)), max(1, math.floor(n)) + 1
    raise HardwareError(
        f"projector {name}: an exposure of {exposure_s * 1e3:.3f} ms is {n:.2f} refresh periods "
        f"of {refresh_period_s * 1e3:.3f} ms; a DLP projector needs whole periods "
        f"({lo * refresh_period_s * 1e3:.3f} or {hi * refresh_period_s * 1e3:.3f} ms), or the "
        "fringes band"
    )


class VirtualProjector:
    """The virtual rig's projector: remembers what it showed, and when.

    Parameters
    ----------
    size : tuple of int
        (width, height), projector pixels.
    clock : callable
        The clock ``show`` is timed on (the virtual cameras' clock).
    latency_s : float, s
        Time from ``show`` until the image is on the wall.
    refresh_period_s : float, s, optional
        The display's refresh period (exposures must be whole multiples of it:
        :func:`check_exposure`); None: not checked.
    """

    def __init__(
        self,
        size: tuple[int, int],
        *,
        clock: Clock = time.monotonic,
        latency_s: float = 0.0,
        refresh_period_s: float | None = None,
    ):
        self.size = (int(size[0]), int(size[1]))
        self.name = "virtual"
        self.latency_s = float(latency_s)
        self.refresh_period_s = refresh_period_s
        self._clock = clock
        self.shown: list[tuple[float, np.ndarray]] = []
        self.closed = False

    def show(self, image: np.ndarray) -> None:
        if self.closed:
            raise HardwareError("projector virtual: show after close")
        image = _check_image(image, self.size, self.name)
        self.shown.append((self._clock(), image.copy()))

    def image_at(self, time_s: float) -> np.ndarray | None:
        """The image on the wall at ``time_s`` (None before the first one arrives)."""
        on = [img for t, img in self.shown if t + self.latency_s <= time_s]
        return on[-1] if on else None

    def on_during(self, start_s: float, end_s: float) -> list[tuple[np.ndarray, float]]:
        """The images on the wall during ``[start_s, end_s]`` (a camera's exposure), each
        with the fraction of the interval it was on (the fractions sum to less than 1
        when nothing was on for part of it). ``end_s == start_s``: the image at that time.
        """
        if end_s <= start_s:
            image = self.image_at(end_s)
            return [] if image is None else [(image, 1.0)]
        on = [(t + self.latency_s, img) for t, img in self.shown]
        parts = []
        for k, (t_on, img) in enumerate(on):
            t_off = on[k + 1][0] if k + 1 < len(on) else np.inf
            overlap = min(t_off, end_s) - max(t_on, start_s)
            if overlap > 0:
                parts.append((img, overlap / (end_s - start_s)))
        return parts

    def close(self) -> None:
        self.closed = True
