"""What ``--cameras``, ``--projector`` and ``--trigger`` name, parsed.

=============  ===============================================================
``--cameras``  ``sim[:WORLD]``, ``opencv:IDX,IDX``, ``genicam:CTI_FILE``
``--projector`` ``sim[:WORLD]``, ``sdl:DISPLAY``
``--trigger``  ``sim[:WORLD]``, ``keyboard``, ``serial:PATH``
=============  ===============================================================

``sim`` without a world is the virtual rig's default world (the paper rig and its
defaults); ``sim:WORLD`` is the world described by the file ``WORLD`` (``probescan world
new``).
"""

from __future__ import annotations

from dataclasses import dataclass

from probescan.errors import InputError


@dataclass(frozen=True)
class CameraSpec:
    """What ``--cameras`` names: ``kind`` ``sim`` (with an optional ``world`` file),
    ``opencv`` (with ``indices``) or ``genicam`` (with ``cti_file``)."""

    kind: str
    indices: tuple[int, int] | None = None
    cti_file: str | None = None
    world: str | None = None


@dataclass(frozen=True)
class TriggerSpec:
    """What ``--trigger`` names: ``kind`` ``sim`` (with an optional ``world``),
    ``keyboard`` or ``serial`` (with ``port``)."""

    kind: str
    port: str | None = None
    world: str | None = None


@dataclass(frozen=True)
class ProjectorSpec:
    """What ``--projector`` names: ``kind`` ``sim`` (with an optional ``world``) or
    ``sdl`` (with ``display``)."""

    kind: str
    display: int | None = None
    world: str | None = None


def parse_cameras(text: str) -> CameraSpec:
    """``sim[:WORLD]``, ``opencv:IDX,IDX`` or ``genicam:CTI_FILE``.

    Raises
    ------
    InputError
        Anything else (the message shows the accepted forms).
    """
    forms = "sim[:WORLD], opencv:IDX,IDX or genicam:CTI_FILE"
    kind, sep, rest = text.partition(":")
    if kind == "sim":
        if not sep:
            return CameraSpec("sim")
        if rest:
            return CameraSpec("sim", world=rest)
    if kind == "opencv":
        parts = rest.split(",")
        if len(parts) == 2 and all(p.strip().isdigit() for p in parts):
            a, b = (int(p) for p in parts)
            if a != b:
                return CameraSpec("opencv", indices=(a, b))
        raise InputError("--cameras", f"{text!r}: opencv needs two different device indices")
    if kind == "genicam" and rest:
        return CameraSpec("genicam", cti_file=rest)
    raise InputError("--cameras", f"{text!r} is not one of {forms}")


def parse_trigger(text: str) -> TriggerSpec:
    """``sim[:WORLD]``, ``keyboard`` or ``serial:PATH``.

    Raises
    ------
    InputError
        Anything else.
    """
    kind, sep, rest = text.partition(":")
    if kind == "sim" and (rest or not sep):
        return TriggerSpec("sim", world=rest or None)
    if kind == "keyboard" and not sep:
        return TriggerSpec("keyboard")
    if kind == "serial" and rest:
        return TriggerSpec("serial", port=rest)
    raise InputError("--trigger", f"{text!r} is not one of sim[:WORLD], keyboard or serial:PATH")


def parse_projector(text: str) -> ProjectorSpec:
    """``sim[:WORLD]`` or ``sdl:DISPLAY`` (SDL's display index, 0 the primary).

    Raises
    ------
    InputError
        Anything else.
    """
    kind, sep, rest = text.partition(":")
    if kind == "sim" and (rest or not sep):
        return ProjectorSpec("sim", world=rest or None)
    if kind == "sdl" and rest.strip().isdigit():
        return ProjectorSpec("sdl", display=int(rest))
    raise InputError("--projector", f"{text!r} is not one of sim[:WORLD] or sdl:DISPLAY")
