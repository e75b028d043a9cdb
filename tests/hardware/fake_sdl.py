"""SDL2 as a desktop with a projector presents it, for tests of :class:`SDLProjector`:
the functions it calls, with pysdl2's own structures and constants.

- Display bounds are in logical coordinates (pixels divided by the desktop's scale); the
  display mode is in pixels, with its refresh rate.
- A window's renderer draws at full resolution only when the process is DPI-aware
  (``SDL_HINT_WINDOWS_DPI_AWARENESS`` set before the video subsystem starts) or the
  window asks for it (``SDL_WINDOW_ALLOW_HIGHDPI``) and the platform ``honours_highdpi``;
  otherwise at the logical size, resampled by the compositor.
- The renderer waits for the vertical blank when asked and the driver can (``vsync``).
"""

from __future__ import annotations

from types import SimpleNamespace

import sdl2


def _deref(ref):
    return ref._obj  # what ctypes.byref points to


class FakeSDL:
    """Displays of ``(pixel_width, pixel_height, scale, refresh_hz)``."""

    def __init__(self, displays, *, honours_highdpi=True, vsync=True):
        self.displays = list(displays)
        self.honours_highdpi, self.vsync_available = honours_highdpi, vsync
        self.hints: dict[bytes, bytes] = {}
        self.video = False
        self.windows: list[SimpleNamespace] = []
        prefixes = ("SDL_HINT_", "SDL_WINDOW_", "SDL_RENDERER_", "SDL_INIT_", "SDL_PIXELFORMAT_",
                    "SDL_TEXTUREACCESS_", "SDL_DISABLE")  # fmt: skip
        for name in dir(sdl2):
            if name.startswith(prefixes):
                setattr(self, name, getattr(sdl2, name))
        self.SDL_Rect, self.SDL_DisplayMode = sdl2.SDL_Rect, sdl2.SDL_DisplayMode
        self.SDL_RendererInfo = sdl2.SDL_RendererInfo

    # ------------------------------------------------------------------ set-up
    def SDL_SetHint(self, name, value):
        if not self.video:
            self.hints[name] = value
        return True

    def SDL_InitSubSystem(self, flags):
        self.video = True
        return 0

    def SDL_QuitSubSystem(self, flags):
        self.video = False

    def SDL_GetError(self):
        return b"fake SDL"

    def SDL_GetNumVideoDisplays(self):
        return len(self.displays)

    def _x(self, index):
        return sum(round(w / s) for w, _, s, _ in self.displays[:index])

    def SDL_GetDisplayBounds(self, index, ref):
        w, h, scale, _ = self.displays[index]
        r = _deref(ref)
        r.x, r.y, r.w, r.h = self._x(index), 0, round(w / scale), round(h / scale)
        return 0

    def SDL_GetCurrentDisplayMode(self, index, ref):
        w, h, _, hz = self.displays[index]
        m = _deref(ref)
        m.w, m.h, m.refresh_rate = w, h, hz
        return 0

    # ------------------------------------------------------------------ window, renderer
    def SDL_CreateWindow(self, title, x, y, w, h, flags):
        (index,) = [i for i in range(len(self.displays)) if self._x(i) == x]
        window = SimpleNamespace(display=index, w=w, h=h, flags=flags)
        self.windows.append(window)
        return window

    def SDL_CreateRenderer(self, window, index, flags):
        vsync = bool(flags & sdl2.SDL_RENDERER_PRESENTVSYNC) and self.vsync_available
        return SimpleNamespace(window=window, vsync=vsync)

    def SDL_GetRendererInfo(self, renderer, ref):
        info = _deref(ref)
        info.name = b"fake"
        info.flags = sdl2.SDL_RENDERER_ACCELERATED | (
            sdl2.SDL_RENDERER_PRESENTVSYNC if renderer.vsync else 0
        )
        return 0

    def SDL_GetRendererOutputSize(self, renderer, w_ref, h_ref):
        window = renderer.window
        pw, ph, _, _ = self.displays[window.display]
        aware = self.hints.get(sdl2.SDL_HINT_WINDOWS_DPI_AWARENESS) is not None or (
            window.flags & sdl2.SDL_WINDOW_ALLOW_HIGHDPI
        )
        full = aware and self.honours_highdpi
        _deref(w_ref).value, _deref(h_ref).value = (pw, ph) if full else (window.w, window.h)
        return 0

    def SDL_CreateTexture(self, renderer, fmt, access, w, h):
        return SimpleNamespace(w=w, h=h)

    def SDL_ShowCursor(self, toggle):
        return 0

    def SDL_UpdateTexture(self, texture, rect, pixels, pitch):
        return 0

    def SDL_RenderClear(self, renderer):
        return 0

    def SDL_RenderCopy(self, renderer, texture, src, dst):
        return 0

    def SDL_RenderPresent(self, renderer):
        pass

    def SDL_PumpEvents(self):
        pass

    def SDL_DestroyTexture(self, texture):
        pass

    def SDL_DestroyRenderer(self, renderer):
        pass

    def SDL_DestroyWindow(self, window):
        pass

