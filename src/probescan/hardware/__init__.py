"""Adapters to devices (cameras, projector window, trigger), each behind a typing.Protocol.

The names below are imported on first use; the hardware-only packages (harvesters for
GenICam cameras, pysdl2 for the projector window, pyserial for the radio receiver) only
when a device is opened, with a :class:`~probescan.errors.HardwareError` that names the
extra to install where one is missing.
"""

from probescan._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "camera": [
            "CameraTimeoutError", "EndOfRecordingError", "Frame", "FrameSource", "StereoCapture",
            "StereoFrame", "grab_retry",
        ],
        "camera_genicam": ["GenICamCamera"],
        "camera_opencv": ["OpenCVCamera"],
        "camera_replay": ["ReplayCamera"],
        "camera_virtual": ["VirtualCamera"],
        "projector": ["Projector", "SDLProjector", "VirtualProjector", "check_exposure"],
        "trigger": [
            "KeyboardTrigger", "SerialStats", "SerialTrigger", "TriggerEvent", "TriggerSource",
            "VirtualTrigger",
        ],
        "trigger_protocol": ["TriggerLine", "format_line", "parse_line"],
        "virtual_clock": ["VirtualClock"],
    },
)  # fmt: skip
