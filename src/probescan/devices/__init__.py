"""Devices opened from a spec string: a real back-end of :mod:`probescan.hardware`, or a
virtual one built on :mod:`probescan.sim` over a shared virtual world (``world.json``).

The workflows of :mod:`probescan.app` ask this layer for cameras, a projector and a
trigger by the strings a user types (``--cameras sim:world.json``, ``opencv:0,2``,
``genicam:FILE.cti``; ``--projector sim | sdl:DISPLAY``; ``--trigger sim | keyboard |
serial:PATH``) and never learn which they got. The virtual back-ends implement the same
Protocols as the hardware (:class:`~probescan.hardware.camera.FrameSource`,
:class:`~probescan.hardware.projector.Projector`,
:class:`~probescan.hardware.trigger.TriggerSource`).
The names below are imported on first use (the simulator with the virtual devices).
"""

from probescan._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "open": ["Scanner", "open_cameras", "open_projector", "open_scanner", "open_trigger"],
        "plan": ["new_world"],
        "spec": [
            "CameraSpec", "ProjectorSpec", "TriggerSpec", "parse_cameras", "parse_projector",
            "parse_trigger",
        ],
        "world": ["PlannedPress", "Timing", "World", "read_world", "write_world"],
    },
)  # fmt: skip
