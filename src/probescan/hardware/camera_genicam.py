"""GenICam (GigE Vision, USB3 Vision) cameras through harvesters and a GenTL producer.

harvesters is an optional dependency (``pip install probescan[genicam]``), imported only
when a camera is opened. It needs the camera maker's GenTL producer, a ``.cti`` file
(Basler pylon, FLIR Spinnaker, Allied Vision Vimba, Baumer GAPI, or the vendor-neutral
mvIMPACT Acquire); its path is the argument.

Hardware trigger (the paper's rig): both cameras' trigger inputs wired to one pulse, and
``trigger="hardware"`` sets, through the standard feature names (SFNC),
``TriggerSelector=FrameStart``, ``TriggerMode=On``, ``TriggerSource=<trigger_line>``
(``Line0`` by default, the opto-isolated input on most cameras) and
``TriggerActivation=RisingEdge``. Each pulse then gives one frame per camera with equal
counters: pair them with ``StereoCapture(pair_by="sequence")``. ``trigger="free"`` turns
the trigger off (free run at the camera's frame rate). Timestamps are the camera's own
clock (``Buffer.timestamp_ns``), not the host's.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from probescan.errors import HardwareError
from probescan.hardware.camera import CameraTimeoutError, Frame

TRIGGER_MODES = ("hardware", "free")


def _harvester() -> Any:
    try:
        from harvesters.core import Harvester
    except ImportError:
        raise HardwareError(
            "GenICam cameras need harvesters: pip install 'probescan[genicam]'"
        ) from None
    return Harvester()


class GenICamCamera:
    """One GenICam camera, found through a GenTL producer.

    Parameters
    ----------
    cti_file : path
        The GenTL producer (``.cti``) of the camera's maker.
    serial : str, optional
        The camera's serial number; default the ``index``-th camera the producer lists.
    index : int
    name : str
    trigger : {"hardware", "free"}
    trigger_line : str
        The trigger input (``TriggerSource``) with ``trigger="hardware"``.
    exposure_us : float, optional
        ``ExposureTime`` in microseconds (``ExposureAuto=Off``).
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
        harvester_factory: Callable[[], Any] | None = None,
    ):
        if trigger not in TRIGGER_MODES:
            raise ValueError(f"trigger must be one of {TRIGGER_MODES}, got {trigger!r}")
        self.cti_file = Path(cti_file)
        self.serial, self.index = serial, int(index)
        self.name = name or (f"genicam:{serial}" if serial else f"genicam:{index}")
        self.trigger, self.trigger_line, self.exposure_us = trigger, trigger_line, exposure_us
        self._factory = harvester_factory or _harvester
        self._h: Any = None
        self._ia: Any = None
        self._seq = 0

    def open(self) -> None:
        if self._ia is not None:
            return
        if not self.cti_file.is_file():
            raise HardwareError(
                f"camera {self.name!r}: GenTL producer {self.cti_file} not found (install "
                "the camera maker's SDK and give the path of its .cti file, e.g. "
                "/opt/pylon/lib/gentlproducer/gtl/ProducerU3V.cti)"
            )
        h = self._factory()
        try:
            h.add_file(str(self.cti_file), check_existence=True, check_validity=True)
            h.update()
            devices = list(h.device_info_list)
            if self.serial is not None:
                if not any(getattr(d, "serial_number", None) == self.serial for d in devices):
                    found = ", ".join(str(getattr(d, "serial_number", "?")) for d in devices)
                    raise HardwareError(
                        f"camera {self.name!r}: no camera with serial {self.serial} through "
                        f"{self.cti_file} (found: {found or 'none'})"
                    )
                ia = h.create({"serial_number": self.serial})
            else:
                if self.index >= len(devices):
                    raise HardwareError(
                        f"camera {self.name!r}: {len(devices)} camera(s) found through "
                        f"{self.cti_file}, no index {self.index}"
                    )
                ia = h.create(self.index)
            self._configure(ia.remote_device.node_map)
            ia.start()
        except HardwareError:
            h.reset()
            raise
        except OSError as exc:
            h.reset()
            raise HardwareError(
                f"camera {self.name!r}: {self.cti_file} is not a loadable GenTL producer ({exc})"
            ) from None
        self._h, self._ia, self._seq = h, ia, 0

    def _configure(self, nodes: Any) -> None:
        try:
            nodes.TriggerSelector.value = "FrameStart"
            if self.trigger == "hardware":
                nodes.TriggerMode.value = "On"
                nodes.TriggerSource.value = self.trigger_line
                nodes.TriggerActivation.value = "RisingEdge"
            else:
                nodes.TriggerMode.value = "Off"
            if self.exposure_us is not None:
                nodes.ExposureAuto.value = "Off"
                nodes.ExposureTime.value = float(self.exposure_us)
        except Exception as exc:  # genicam raises its own exception types
            raise HardwareError(f"camera {self.name!r}: cannot configure it ({exc})") from None

    def grab(self, timeout_s: float) -> Frame:
        """The next frame (with the hardware trigger: the next pulse's).

        Raises
        ------
        CameraTimeoutError
            No buffer within ``timeout_s`` (no trigger pulse, or the camera stopped).
        HardwareError
            Not opened.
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
            raise HardwareError(f"camera {self.name!r}: fetch failed ({exc})") from None
        with buffer:
            component = buffer.payload.components[0]
            image = np.array(component.data, copy=True).reshape(component.height, component.width)
            t = buffer.timestamp_ns * 1e-9
        frame = Frame(image, t, self._seq, self.name)
        self._seq += 1
        return frame

    def close(self) -> None:
        if self._ia is not None:
            ia, self._ia = self._ia, None
            ia.stop()
            ia.destroy()
        if self._h is not None:
            h, self._h = self._h, None
            h.reset()
