"""What ``--cameras``, ``--projector`` and ``--trigger`` name, parsed.

=============  ===============================================================
``--cameras``  ``sim[:WORLD]``, ``opencv:LEFT,RIGHT[,KEY=VALUE...]``,
               ``genicam:CTI_FILE[,KEY=VALUE...]``
``--projector`` ``sim[:WORLD]``, ``sdl:DISPLAY``
``--trigger``  ``sim[:WORLD]``, ``keyboard``, ``serial:PATH``
=============  ===============================================================

``sim`` without a world is the virtual rig's default world (the paper rig and its
defaults); ``sim:WORLD`` is the world described by the file ``WORLD`` (``probescan world
new``).

Real cameras take options after their devices, comma-separated ``KEY=VALUE`` (no shell
quoting needed; the first item with an ``=`` starts them):

- ``opencv:LEFT,RIGHT``: each a device index (``/dev/video<index>``) or a device path,
  best ``/dev/v4l/by-id/...-video-index0`` (stable across replugging); options
  ``size=WxH`` (px), ``fps=F``, ``fourcc=MJPG`` (four characters), ``exposure_us=E``
  (a multiple of 100 us, V4L2's step; auto exposure otherwise), ``tolerance_ms=T``
  (pairing; default half a frame interval), ``timestamps=driver|host``.
- ``genicam:CTI_FILE``: options ``left=SERIAL,right=SERIAL`` (both; without them the
  producer's first two cameras, in an order that is not stable), ``trigger=software``
  (default: the host fires both at the press) or ``trigger=LINE`` (``Line0``: a pulse
  wired to both inputs), ``pixel_format=Mono8|Mono10|Mono12|Mono14|Mono16``,
  ``exposure_us=E``.
"""

from __future__ import annotations

from dataclasses import dataclass

from probescan.errors import InputError

CAMERA_FORMS = "sim[:WORLD], opencv:LEFT,RIGHT[,KEY=VALUE...] or genicam:CTI_FILE[,KEY=VALUE...]"

CAMERAS_HELP = (
    "sim[:WORLD] | opencv:LEFT,RIGHT[,size=WxH,fps=F,fourcc=MJPG,exposure_us=E,"
    "tolerance_ms=T,timestamps=driver|host] (LEFT, RIGHT: index or /dev/v4l/by-id path) | "
    "genicam:CTI_FILE[,left=SERIAL,right=SERIAL,trigger=software|LINE,"
    "pixel_format=Mono8|Mono12|...,exposure_us=E]"
)
"""The ``--cameras`` help of every command that opens cameras."""

OPENCV_OPTIONS = ("size", "fps", "fourcc", "exposure_us", "tolerance_ms", "timestamps")
GENICAM_OPTIONS = ("left", "right", "trigger", "pixel_format", "exposure_us")
GENICAM_PIXEL_FORMATS = ("Mono8", "Mono10", "Mono12", "Mono14", "Mono16")

V4L2_EXPOSURE_STEP_US = 100
"""V4L2's ``exposure_time_absolute`` counts 100 us (``OpenCVCamera``'s ``exposure`` unit)."""


@dataclass(frozen=True)
class CameraSpec:
    """What ``--cameras`` names.

    Attributes
    ----------
    kind : {"sim", "opencv", "genicam"}
    devices : (left, right), optional
        ``opencv``: each an index (int) or a device path (str).
    cti_file : str, optional
        ``genicam``: the GenTL producer.
    world : str, optional
        ``sim``: the world file (None: the default world).
    size : (width, height), optional
        ``opencv``: frame size, px (None: the driver's).
    fps : float, optional
        ``opencv``: frame rate, Hz.
    fourcc : str, optional
        ``opencv``: pixel format (``MJPG``, ``YUYV``).
    exposure_us : float, optional
        Exposure, microseconds (None: the camera's auto exposure / current setting).
    tolerance_s : float, optional
        ``opencv``: largest timestamp difference of a pair, s (None: half the frame
        interval the cameras run at).
    timestamps : {"driver", "host"}
        ``opencv``: whose clock stamps a frame.
    serials : (left, right), optional
        ``genicam``: the cameras' serial numbers (None: the producer's first two).
    trigger : str
        ``genicam``: ``software`` or the trigger input line (``Line0``) of a hardware
        trigger.
    pixel_format : str
        ``genicam``: ``Mono8``, ``Mono10``, ``Mono12``, ``Mono14`` or ``Mono16``.
    """

    kind: str
    devices: tuple[int | str, int | str] | None = None
    cti_file: str | None = None
    world: str | None = None
    size: tuple[int, int] | None = None
    fps: float | None = None
    fourcc: str | None = None
    exposure_us: float | None = None
    tolerance_s: float | None = None
    timestamps: str = "driver"
    serials: tuple[str, str] | None = None
    trigger: str = "software"
    pixel_format: str = "Mono8"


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
    """``sim[:WORLD]``, ``opencv:LEFT,RIGHT[,KEY=VALUE...]`` or
    ``genicam:CTI_FILE[,KEY=VALUE...]`` (the options: the module's docstring).

    Raises
    ------
    InputError
        Anything else: an unknown form (the message shows the accepted ones), or an
        option unknown, repeated or of a bad value (the message names it).
    """
    kind, sep, rest = text.partition(":")
    if kind == "sim":
        if not sep:
            return CameraSpec("sim")
        if rest:
            return CameraSpec("sim", world=rest)
    if kind in ("opencv", "genicam") and rest:
        positional, options = _split_options(text, rest)
        if kind == "opencv":
            return _opencv_spec(text, positional, options)
        return _genicam_spec(text, ",".join(positional), options)
    raise InputError("--cameras", f"{text!r} is not one of {CAMERA_FORMS}")


def _bad(text: str, problem: str) -> InputError:
    return InputError("--cameras", f"{text!r}: {problem}")


def _split_options(text: str, rest: str) -> tuple[list[str], dict[str, str]]:
    """The comma-separated items before the first ``KEY=VALUE`` and the options."""
    items = rest.split(",")
    first = next((k for k, item in enumerate(items) if "=" in item), len(items))
    options: dict[str, str] = {}
    for item in items[first:]:
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or not key or not value:
            raise _bad(text, f"{item!r} is not an option KEY=VALUE (options come after the "
                             "devices)")  # fmt: skip
        if key in options:
            raise _bad(text, f"option {key} is given twice")
        options[key] = value
    return items[:first], options


def _check_keys(text: str, kind: str, options: dict[str, str], known: tuple[str, ...]) -> None:
    for key in options:
        if key not in known:
            raise _bad(text, f"{kind} has no option {key!r} (its options: {', '.join(known)})")


def _positive(text: str, key: str, value: str) -> float:
    try:
        v = float(value)
    except ValueError:
        v = float("nan")
    if not v > 0 or v == float("inf"):
        raise _bad(text, f"option {key}={value}: not a positive number")
    return v


def _device(item: str) -> int | str:
    item = item.strip()
    return int(item) if item.isdigit() else item


def _opencv_spec(text: str, positional: list[str], options: dict[str, str]) -> CameraSpec:
    if len(positional) != 2 or not all(p.strip() for p in positional):
        raise _bad(text, "opencv needs two devices, LEFT,RIGHT (indices or device paths), "
                         "before its options")  # fmt: skip
    left, right = (_device(p) for p in positional)
    if left == right:
        raise _bad(text, "opencv needs two different devices")
    _check_keys(text, "opencv", options, OPENCV_OPTIONS)
    size = None
    if "size" in options:
        w, x, h = options["size"].lower().partition("x")
        if not (x and w.isdigit() and h.isdigit() and int(w) > 0 and int(h) > 0):
            raise _bad(text, f"option size={options['size']}: not WIDTHxHEIGHT in pixels "
                             "(e.g. 1600x1200)")  # fmt: skip
        size = (int(w), int(h))
    fps = _positive(text, "fps", options["fps"]) if "fps" in options else None
    fourcc = options.get("fourcc")
    if fourcc is not None and not (len(fourcc) == 4 and fourcc.isascii()):
        raise _bad(text, f"option fourcc={fourcc}: not four characters (e.g. MJPG, YUYV)")
    exposure_us = None
    if "exposure_us" in options:
        exposure_us = _positive(text, "exposure_us", options["exposure_us"])
        if exposure_us % V4L2_EXPOSURE_STEP_US:
            raise _bad(text, f"option exposure_us={options['exposure_us']}: V4L2 sets the "
                             f"exposure in steps of {V4L2_EXPOSURE_STEP_US} us")  # fmt: skip
    tolerance_s = None
    if "tolerance_ms" in options:
        tolerance_s = _positive(text, "tolerance_ms", options["tolerance_ms"]) * 1e-3
    timestamps = options.get("timestamps", "driver")
    if timestamps not in ("driver", "host"):
        raise _bad(text, f"option timestamps={timestamps}: not driver or host")
    return CameraSpec("opencv", devices=(left, right), size=size, fps=fps, fourcc=fourcc,
                      exposure_us=exposure_us, tolerance_s=tolerance_s,
                      timestamps=timestamps)  # fmt: skip


def _genicam_spec(text: str, cti_file: str, options: dict[str, str]) -> CameraSpec:
    if not cti_file.strip():
        raise _bad(text, "genicam needs the GenTL producer's .cti file before its options")
    _check_keys(text, "genicam", options, GENICAM_OPTIONS)
    serials = None
    if ("left" in options) != ("right" in options):
        raise _bad(text, "options left and right go together (the two cameras' serial "
                         "numbers)")  # fmt: skip
    if "left" in options:
        serials = (options["left"], options["right"])
        if serials[0] == serials[1]:
            raise _bad(text, f"options left and right name the same camera ({serials[0]})")
    trigger = options.get("trigger", "software").lower()
    if trigger.startswith("line") and trigger[4:].isdigit():
        trigger = "Line" + trigger[4:]  # the SFNC name
    elif trigger != "software":
        raise _bad(text, f"option trigger={options['trigger']}: not software or an input line "
                         "(Line0, Line1, ...)")  # fmt: skip
    pixel_format = options.get("pixel_format", "Mono8")
    if pixel_format not in GENICAM_PIXEL_FORMATS:
        raise _bad(text, f"option pixel_format={pixel_format}: not one of "
                         f"{', '.join(GENICAM_PIXEL_FORMATS)}")  # fmt: skip
    exposure_us = None
    if "exposure_us" in options:
        exposure_us = _positive(text, "exposure_us", options["exposure_us"])
    return CameraSpec("genicam", cti_file=cti_file, exposure_us=exposure_us, serials=serials,
                      trigger=trigger, pixel_format=pixel_format)  # fmt: skip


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
