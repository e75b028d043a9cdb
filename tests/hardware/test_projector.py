"""The SDL2 projector window, headless (SDL's dummy video driver), and the virtual one."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.errors import HardwareError
from probescan.hardware.projector import Projector, SDLProjector, VirtualProjector
from probescan.hardware.virtual_clock import VirtualClock

pytest.importorskip("sdl2", reason="pysdl2 is not installed (the projector extra)")


@pytest.fixture
def dummy_video(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("PYSDL2_DLL_PATH", "")  # the bundled SDL2 (pysdl2-dll)


def test_sdl_window_is_full_screen_and_uploads_the_pattern(dummy_video):
    with SDLProjector(0) as proj:
        assert isinstance(proj, Projector)
        w, h = proj.size
        assert proj.window_size == (w, h) and (w, h) == (1024, 768)  # the dummy display
        x = np.arange(w)
        stripes = np.tile(((x // 8) % 2 * 255).astype(np.uint8), (h, 1))
        proj.show(stripes)
        rgb = proj.read_back()
        assert proj.uploads == 1
        for c in range(3):
            np.testing.assert_array_equal(rgb[:, :, c], stripes)
        colour = np.zeros((h, w, 3), np.uint8)
        colour[..., 0] = 200  # red
        proj.show(colour)
        np.testing.assert_array_equal(proj.read_back()[100, 100], [200, 0, 0])


def test_sdl_projector_refuses_wrong_sizes_and_missing_displays(dummy_video):
    with SDLProjector(0) as proj:
        with pytest.raises(HardwareError, match=r"shows 1024x768 uint8 .* got uint8 \(10, 10\)"):
            proj.show(np.zeros((10, 10), np.uint8))
        with pytest.raises(HardwareError, match="uint16"):
            proj.show(np.zeros((768, 1024), np.uint16))
    with pytest.raises(HardwareError, match=r"no display 3 \(1 display\(s\)"):
        SDLProjector(3)
    SDLProjector(0).close()  # SDL comes back after a failed open


def test_virtual_projector_latency():
    clock = VirtualClock()
    proj = VirtualProjector((4, 2), clock=clock.now, latency_s=0.05)
    a, b = np.zeros((2, 4), np.uint8), np.full((2, 4), 255, np.uint8)
    proj.show(a)
    clock.sleep(0.1)
    proj.show(b)
    assert proj.image_at(0.04) is None
    assert proj.image_at(0.12) is proj.shown[0][1]  # b is not on the wall yet
    assert int(proj.image_at(0.16)[0, 0]) == 255
    a[:] = 7  # the projector kept its own copy
    assert int(proj.image_at(0.06)[0, 0]) == 0
