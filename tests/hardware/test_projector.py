"""The SDL2 projector window, headless (SDL's dummy video driver, which has no vsync) and
on a fake desktop with a scaled display (tests/hardware/fake_sdl.py), the exposure against
the refresh period, and the virtual projector."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.errors import HardwareError
from probescan.hardware.projector import (
    Projector,
    SDLProjector,
    VirtualProjector,
    check_exposure,
)
from probescan.hardware.virtual_clock import VirtualClock

pytest.importorskip("sdl2", reason="pysdl2 is not installed (the projector extra)")
from fake_sdl import FakeSDL  # noqa: E402  (needs sdl2's structures)


@pytest.fixture
def dummy_video(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("PYSDL2_DLL_PATH", "")  # the bundled SDL2 (pysdl2-dll)


def test_sdl_window_is_full_screen_and_uploads_the_pattern(dummy_video):
    with SDLProjector(0, require_vsync=False) as proj:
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
    with SDLProjector(0, require_vsync=False) as proj:
        with pytest.raises(HardwareError, match=r"shows 1024x768 uint8 .* got uint8 \(10, 10\)"):
            proj.show(np.zeros((10, 10), np.uint8))
        with pytest.raises(HardwareError, match="uint16"):
            proj.show(np.zeros((768, 1024), np.uint16))
    with pytest.raises(HardwareError, match=r"no display 3 \(1 display\(s\)"):
        SDLProjector(3, require_vsync=False)
    SDLProjector(0, require_vsync=False).close()  # SDL comes back after a failed open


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


def test_a_scaled_desktop_gets_full_resolution_or_is_refused():
    hidpi = (3840, 2160, 1.5, 60)  # a 4K projector on a desktop scaled to 150 %
    sdl = FakeSDL([(1920, 1080, 1.0, 60), hidpi])
    proj = SDLProjector(1, sdl=sdl)
    assert proj.size == (3840, 2160) and proj.vsync  # pixels, not the 2560x1440 bounds
    assert proj.refresh_period_s == pytest.approx(1 / 60)
    assert sdl.hints[sdl.SDL_HINT_WINDOWS_DPI_AWARENESS] == b"permonitorv2"
    assert sdl.windows[-1].flags & sdl.SDL_WINDOW_ALLOW_HIGHDPI
    proj.show(np.zeros((2160, 3840), np.uint8))
    proj.close()
    # where the platform resamples anyway, the stripes would be lost: refused
    with pytest.raises(HardwareError, match=r"renders 2560x1440 pixels on a 3840x2160 display "
                       r"\(desktop scale 150%\).*scale to 100 %"):  # fmt: skip
        SDLProjector(1, sdl=FakeSDL([(1920, 1080, 1.0, 60), hidpi], honours_highdpi=False))


def test_a_renderer_without_vsync_is_refused():
    with pytest.raises(HardwareError, match="does not wait for the vertical blank"):
        SDLProjector(0, sdl=FakeSDL([(1280, 800, 1.0, 120)], vsync=False))
    proj = SDLProjector(0, sdl=FakeSDL([(1280, 800, 1.0, 120)], vsync=False),
                        require_vsync=False)  # fmt: skip
    assert not proj.vsync and proj.size == (1280, 800)


def test_exposures_are_whole_refresh_periods():
    period = 1 / 60
    for exposure in (period, 2 * period, 3 * period + 20e-6):
        check_exposure(exposure, period)
    check_exposure(0.010, None)  # unknown refresh: not checked
    with pytest.raises(HardwareError, match=r"10.000 ms is 0.60 refresh periods of 16.667 ms.*"
                       r"\(16.667 or 33.333 ms\)"):  # fmt: skip
        check_exposure(0.010, period)
    with pytest.raises(HardwareError, match="1.50 refresh periods"):
        check_exposure(1.5 * period, period)


def test_capture_sequence_refuses_an_exposure_across_refreshes():
    from probescan.app.acquire import capture_sequence

    clock = VirtualClock()
    proj = VirtualProjector((4, 1), clock=clock.now, refresh_period_s=1 / 60)
    with pytest.raises(HardwareError, match="whole periods"):
        capture_sequence(proj, None, [np.zeros((1, 4), np.uint8)], 0.05, 0.010,
                         clock=clock.now, sleep=clock.sleep)  # fmt: skip
    assert proj.shown == []  # refused before anything was shown
