"""GenICam (GigE Vision, USB3 Vision) cameras through harvesters and a GenTL producer.

harvesters is an optional dependency (``pip install probescan[genicam]``), imported only
when a camera is opened. It needs the camera maker's GenTL producer, a ``.cti`` file
(Basler pylon, FLIR Spinnaker, Allied Vision Vimba, Baumer GAPI, or the vendor-neutral
mvIMPACT Acquire); its path is the argument.

What real producers and cameras do, and what this module does about it:

- **One producer per process.** Both cameras of a rig are opened through one
  ``Harvester`` per ``.cti`` (shared, reference-counted here): several producers refuse
  to be loaded twice.
- **Chosen by serial number.** The producer's device list comes in no stable order, so
  ``index`` may swap left and right against the calibration; ``serial=`` does not (an
  index is accepted and logged with the serial it picked).
- **Trigger modes.** ``trigger="software"``: the host fires ``TriggerSoftware`` on both
  cameras when the button's press arrives (the radio button has no wire to the cameras);
  ``"hardware"``: both trigger inputs (``trigger_line``, ``Line0``) wired to one pulse;
  ``"free"``: free run. ``TriggerSelector=FrameStart`` with ``TriggerMode``,
  ``TriggerSource`` (``Software`` or the line) and ``TriggerActivation=RisingEdge``.
- **Frame numbers.** harvesters silently re-queues an incomplete buffer (lost packets),
  so a host-side counter shifts by one and mispairs every later pair. A frame's ``seq``
  is the device's own frame id (``Buffer.frame_id``), its ``timestamp_s`` the camera's
  clock (``Buffer.timestamp_ns``): pairs of hardware-triggered cameras are equal ids, a
  dropped frame leaves a gap. :meth:`GenICamCamera.drop_stale` empties the queue of
  frames taken before a software trigger.
- **Node names differ** between vendors and SFNC versions (``ExposureTime`` /
  ``ExposureTimeAbs``): the first present is used, and a camera with none is an error
  naming them.
- **Pixel format** is set explicitly (``Mono8`` by default, ``Mono10``/``Mono12``/
  ``Mono16``); 10-, 12- and 14-bit data are scaled to the full 16-bit range (a 12-bit
  maximum of 4095 becomes 65520), so thresholds in 8-bit grey levels keep their meaning;
  a Bayer format is refused unless ``bayer="convert"`` (then converted to grey), colour
  formats are refused.
- **Every library error** (genicam's exception types) is a
  :class:`~probescan.errors.HardwareError` naming the camera and the step.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from probescan.errors import HardwareError
from probescan.hardware.camera import CameraTimeoutError, Frame

_log = logging.getLogger(__name__)

TRIGGER_MODES = ("software", "hardware", "free")
BAYER_MODES = ("refuse", "convert")

EXPOSURE_NODES = ("ExposureTime", "ExposureTimeAbs")
"""Exposure in microseconds: the SFNC name, then the older one (Basler GigE, SFNC 1.x)."""

MONO_BITS = {"Mono8": 8, "Mono10": 10, "Mono10p": 10, "Mono10Packed": 10, "Mono12": 12,
             "Mono12p": 12, "Mono12Packed": 12, "Mono14": 14, "Mono16": 16}  # fmt: skip
"""Grey pixel formats (PFNC names) and their bits per pixel."""

_BAYER_TO_GREY = {"BayerRG": "COLOR_BayerBG2GRAY", "BayerBG": "COLOR_BayerRG2GRAY",
                  "BayerGR": "COLOR_BayerGB2GRAY", "BayerGB": "COLOR_BayerGR2GRAY"}  # fmt: skip
"""PFNC Bayer names (the first row's colours) to OpenCV's codes (named after the second
row's second and third pixels)."""

_FLUSH_TIMEOUT_S = 0.001


def _harvester() -> Any:
    try:
        from harvesters.core import Harvester
    except ImportError:
        raise HardwareError(
            "GenICam cameras need harvesters: pip install 'probescan[genicam]'"
        ) from None
    return Harvester()


class _quiet_harvesters:
    """harvesters logs a failed load with its traceback on stderr: silenced meanwhile."""

    _names = ("harvesters", "harvesters.core")

    def __enter__(self) -> None:
        self._levels = [(lg, lg.level) for lg in map(logging.getLogger, self._names)]
        for lg, _ in self._levels:
            lg.setLevel(logging.CRITICAL + 1)

    def __exit__(self, *exc) -> None:
        for lg, level in self._levels:
            lg.setLevel(level)


class _SharedHarvester:
    """One Harvester per (producer, factory), shared by the cameras that use it."""

    _lock = threading.Lock()
    _open: dict[tuple[str, Any], _SharedHarvester] = {}

    def __init__(self, key: tuple[str, Any], h: Any):
        self.key, self.h, self.users = key, h, 0

    @classmethod
    def acquire(cls, cti: Path, factory: Callable[[], Any], name: str) -> _SharedHarvester:
        key = (str(cti.resolve()), factory)
        with cls._lock:
            shared = cls._open.get(key)
            if shared is None:
                h = factory()
                try:
                    with _quiet_harvesters():  # the error is ours to word, in one line
                        h.add_file(str(cti), check_existence=True, check_validity=True)
                        h.update()
                except Exception as exc:  # genicam's own exception types, OSError
                    _reset_quietly(h)
                    raise HardwareError(
                        f"camera {name!r}: {cti} is not a loadable GenTL producer "
                        f"({_describe(exc)})"
                    ) from None
                shared = cls._open[key] = cls(key, h)
            shared.users += 1
            return shared

    def release(self) -> None:
        with self._lock:
            self.users -= 1
            if self.users > 0:
                return
            del self._open[self.key]
        try:
            self.h.reset()
        except Exception as exc:
            raise HardwareError(
                f"GenTL producer {self.key[0]}: cannot be released ({_describe(exc)})"
            ) from None


class GenICamCamera:
    """One GenICam camera, found through a GenTL producer.

    Parameters
    ----------
    cti_file : path
        The GenTL producer (``.cti``) of the camera's maker.
    serial : str, optional
        The camera's serial number (recommended: stable); default the ``index``-th
        camera the producer lists.
    index : int
    name : str
    trigger : {"software", "hardware", "free"}
    trigger_line : str
        The trigger input (``TriggerSource``) with ``trigger="hardware"``.
    exposure_us : float, optional
        Exposure in microseconds (``ExposureAuto=Off``).
    pixel_format : str
        ``Mono8``, ``Mono10``, ``Mono12``, ``Mono16`` (set on the camera), or a Bayer
        format with ``bayer="convert"``.
    bayer : {"refuse", "convert"}
    harvester_factory : callable, optional
        Makes the ``harvesters.core.Harvester`` (tests pass a fake).
    """

    def __init__(
        self,
        cti_file: str | Path,
        *,
        serial: str | None = None,
        index: int = 0,
        name: str = "",
        trigger: str = "hardware",
        trigger_line: str = "Line0",
        exposure_us: float | None = None,
        pixel_format: str = "Mono8",
        bayer: str = "refuse",
        harvester_factory: Callable[[], Any] | None = None,
    ):
        if trigger not in TRIGGER_MODES:
            raise ValueError(f"trigger must be one of {TRIGGER_MODES}, got {trigger!r}")
        if bayer not in BAYER_MODES:
            raise ValueError(f"bayer must be one of {BAYER_MODES}, got {bayer!r}")
        self.cti_file = Path(cti_file)
        self.serial, self.index = serial, int(index)
        self.name = name or (f"genicam:{serial}" if serial else f"genicam:{index}")
        self.trigger, self.trigger_line, self.exposure_us = trigger, trigger_line, exposure_us
        self.pixel_format, self.bayer = pixel_format, bayer
        self._factory = harvester_factory or _harvester
        self._shared: _SharedHarvester | None = None
        self._ia: Any = None

    @property
    def software_trigger(self) -> bool:
        """Whether the host fires this camera's frames (:meth:`fire`)."""
        return self.trigger == "software"

    # ------------------------------------------------------------------ opening
    def open(self) -> None:
        if self._ia is not None:
            return
        if not self.cti_file.is_file():
            raise HardwareError(
                f"camera {self.name!r}: GenTL producer {self.cti_file} not found (install "
                "the camera maker's SDK and give the path of its .cti file, e.g. "
                "/opt/pylon/lib/gentlproducer/gtl/ProducerU3V.cti)"
            )
        shared = _SharedHarvester.acquire(self.cti_file, self._factory, self.name)
        ia = None
        try:
            ia = self._create(shared.h)
            self._configure(ia.remote_device.node_map)
            self._step("start acquisition", ia.start)
        except BaseException:
            if ia is not None:
                _destroy_quietly(ia)
            shared.release()
            raise
        self._shared, self._ia = shared, ia

    def _create(self, h: Any) -> Any:
        devices = list(h.device_info_list)
        serials = [str(getattr(d, "serial_number", "?")) for d in devices]
        if self.serial is not None:
            if self.serial not in serials:
                raise HardwareError(
                    f"camera {self.name!r}: no camera with serial {self.serial} through "
                    f"{self.cti_file} (found: {', '.join(serials) or 'none'})"
                )
            return self._step("connect", h.create, {"serial_number": self.serial})
        if self.index >= len(devices):
            raise HardwareError(
                f"camera {self.name!r}: {len(devices)} camera(s) found through "
                f"{self.cti_file}, no index {self.index}"
            )
        _log.warning(
            "camera %r: index %d is serial %s this time; the producer's order is not stable, "
            "give serial=%s so that it stays this camera",
            self.name, self.index, serials[self.index], serials[self.index],
        )  # fmt: skip
        return self._step("connect", h.create, self.index)

    def _configure(self, nodes: Any) -> None:
        self._set(nodes, "PixelFormat", self.pixel_format)
        if self.pixel_format not in MONO_BITS and not (
            self.pixel_format[:7] in _BAYER_TO_GREY and self.bayer == "convert"
        ):
            raise HardwareError(self._format_message(self.pixel_format))
        self._set(nodes, "TriggerSelector", "FrameStart")
        if self.trigger == "free":
            self._set(nodes, "TriggerMode", "Off")
        else:
            self._set(nodes, "TriggerMode", "On")
            source = "Software" if self.trigger == "software" else self.trigger_line
            self._set(nodes, "TriggerSource", source)
            if self.trigger == "hardware":
                self._set(nodes, "TriggerActivation", "RisingEdge")
        if self.exposure_us is not None:
            if _has(nodes, "ExposureAuto"):
                self._set(nodes, "ExposureAuto", "Off")
            present = [n for n in EXPOSURE_NODES if _has(nodes, n)]
            if not present:
                raise HardwareError(
                    f"camera {self.name!r}: has no exposure node (looked for "
                    f"{', '.join(EXPOSURE_NODES)})"
                )
            self._set(nodes, present[0], float(self.exposure_us))

    def _set(self, nodes: Any, node: str, value: Any) -> None:
        try:
            getattr(nodes, node).value = value
        except Exception as exc:  # genicam raises its own exception types
            options = _symbolics(nodes, node)
            hint = f" (it offers: {', '.join(options)})" if options else ""
            raise HardwareError(
                f"camera {self.name!r}: cannot set {node} to {value!r}{hint}: {_describe(exc)}"
            ) from None

    def _step(self, what: str, call: Callable, *args: Any, **kwargs: Any) -> Any:
        try:
            return call(*args, **kwargs)
        except Exception as exc:
            raise HardwareError(f"camera {self.name!r}: {what} failed ({_describe(exc)})") from None

    def _format_message(self, fmt: str) -> str:
        if fmt[:5] == "Bayer":
            return (
                f"camera {self.name!r}: delivers {fmt}, a colour sensor's raw format; set "
                "bayer='convert' to measure on its grey conversion, or use a monochrome "
                "camera (sharper fringes)"
            )
        return (
            f"camera {self.name!r}: pixel format {fmt} is not grey (Mono8, Mono10, Mono12, "
            "Mono16) nor Bayer"
        )

    # ------------------------------------------------------------------ frames
    def fire(self) -> None:
        """Fire one software trigger (``trigger="software"``).

        Raises
        ------
        HardwareError
            Not opened, not in software-trigger mode, or the camera refused.
        """
        if self._ia is None:
            raise HardwareError(f"camera {self.name!r}: fire before open")
        if not self.software_trigger:
            raise HardwareError(f"camera {self.name!r}: fire needs trigger='software'")
        node = self._step("find TriggerSoftware", getattr, self._ia.remote_device.node_map,
                          "TriggerSoftware")  # fmt: skip
        self._step("software trigger", node.execute)

    def drop_stale(self) -> int:
        """Empty the queue of frames already taken (before a software trigger); how many."""
        if self._ia is None:
            raise HardwareError(f"camera {self.name!r}: drop_stale before open")
        n = 0
        while True:
            try:
                buffer = self._ia.try_fetch(timeout=_FLUSH_TIMEOUT_S)
            except Exception as exc:
                raise HardwareError(
                    f"camera {self.name!r}: fetch failed ({_describe(exc)})"
                ) from None
            if buffer is None:
                return n
            buffer.queue()
            n += 1

    def grab(self, timeout_s: float) -> Frame:
        """The next frame (triggered: the next trigger's), numbered by the device.

        Raises
        ------
        CameraTimeoutError
            No buffer within ``timeout_s`` (no trigger, or the camera stopped).
        HardwareError
            Not opened, a library error, or a pixel format that is not grey.
        """
        if self._ia is None:
            raise HardwareError(f"camera {self.name!r}: grab before open")
        try:
            buffer = self._ia.fetch(timeout=float(timeout_s))
        except Exception as exc:
            if type(exc).__name__ == "TimeoutException":
                raise CameraTimeoutError(
                    f"camera {self.name!r}: no frame within {timeout_s:g} s"
                ) from None
            raise HardwareError(f"camera {self.name!r}: fetch failed ({_describe(exc)})") from None
        try:
            with buffer:
                component = buffer.payload.components[0]
                fmt = str(component.data_format)
                data = np.array(component.data, copy=True)
                image = data.reshape(component.height, component.width)
                frame_id, t_ns = int(buffer.frame_id), int(buffer.timestamp_ns)
        except HardwareError:
            raise
        except Exception as exc:
            raise HardwareError(
                f"camera {self.name!r}: unreadable buffer ({_describe(exc)})"
            ) from None
        return Frame(self._to_grey(image, fmt), t_ns * 1e-9, frame_id, self.name)

    def _to_grey(self, image: np.ndarray, fmt: str) -> np.ndarray:
        bits = MONO_BITS.get(fmt)
        if bits == 8:
            return image.astype(np.uint8, copy=False)
        if bits is not None:
            # n-bit data in 16-bit words: scaled to the 16-bit range, so that levels
            # (and thresholds in 8-bit grey levels x 257) mean the same as for Mono16
            return (image.astype(np.uint16) << (16 - bits)).astype(np.uint16)
        if fmt[:7] in _BAYER_TO_GREY and self.bayer == "convert":
            import cv2

            depth = np.uint8 if fmt.endswith("8") else np.uint16
            return cv2.cvtColor(image.astype(depth), getattr(cv2, _BAYER_TO_GREY[fmt[:7]]))
        raise HardwareError(self._format_message(fmt))

    def close(self) -> None:
        if self._ia is not None:
            ia, self._ia = self._ia, None
            try:
                self._step("stop acquisition", ia.stop)
            finally:
                _destroy_quietly(ia)
                shared, self._shared = self._shared, None
                if shared is not None:
                    shared.release()


def _has(nodes: Any, node: str) -> bool:
    try:
        getattr(nodes, node)
    except Exception:  # a missing node: AttributeError or genicam's LogicalErrorException
        return False
    return True


def _symbolics(nodes: Any, node: str) -> list[str]:
    try:
        return [str(s) for s in getattr(nodes, node).symbolics]
    except Exception:
        return []


def _describe(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _destroy_quietly(ia: Any) -> None:
    try:
        ia.destroy()
    except Exception as exc:  # closing: what failed was reported before
        _log.debug("destroy failed: %s", _describe(exc))


def _reset_quietly(h: Any) -> None:
    try:
        h.reset()
    except Exception as exc:
        _log.debug("reset failed: %s", _describe(exc))
