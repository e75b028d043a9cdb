"""GenICam cameras as harvesters 1.4 and a GenTL producer present them, on a virtual clock:
the behaviour the real ones have, for tests of :class:`GenICamCamera`.

- The producer (a ``.cti``) refuses to be loaded by a second Harvester while one holds it
  (``GC_ERR_RESOURCE_IN_USE``, as several producers do).
- ``device_info_list`` comes in another order after each ``update()`` (the order of
  discovery on the bus is not stable).
- A node map of the camera's features; a missing node is an ``AttributeError``, a value
  outside an enumeration's ``symbolics`` a ``LogicalErrorException``; vendors name the
  exposure ``ExposureTime`` or ``ExposureTimeAbs``.
- Each trigger (``TriggerSoftware.execute()``, or :meth:`FakeGenTLProducer.pulse` on the
  wired line) exposes one frame; the device numbers every frame it takes
  (``Buffer.frame_id``) and stamps it on its own clock (``timestamp_ns``). A frame whose
  transfer is incomplete (``incomplete``: frame ids) is re-queued by harvesters and never
  delivered; the next one keeps its own id.
- ``fetch(timeout=)`` waits on the virtual clock and raises ``TimeoutException`` after
  that long; ``try_fetch`` returns None instead.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class TimeoutException(Exception):  # genicam.gentl.TimeoutException's name
    pass


class LogicalErrorException(Exception):  # genicam's
    pass


class ResourceInUseException(Exception):  # genicam.gentl's, for GC_ERR_RESOURCE_IN_USE
    pass


class FakeNode:
    def __init__(self, value=None, symbolics=None, on_execute=None):
        self._value, self.symbolics, self._on_execute = value, symbolics, on_execute

    @property
    def value(self):
        return self._value

    @value.setter
    def value(self, value):
        if self.symbolics is not None and value not in self.symbolics:
            raise LogicalErrorException(f"{value!r} is not an entry of the enumeration")
        self._value = value

    def execute(self):
        self._on_execute()


class FakeNodeMap:
    def __init__(self, nodes):
        self.__dict__["_nodes"] = nodes

    def __getattr__(self, name):
        try:
            return self._nodes[name]
        except KeyError:
            raise AttributeError(f"node {name!r} does not exist") from None


class _Component:
    def __init__(self, data, width, height, data_format):
        self.data, self.width, self.height, self.data_format = data, width, height, data_format


class FakeBuffer:
    def __init__(self, frame_id, timestamp_ns, component):
        self.frame_id, self.timestamp_ns = frame_id, timestamp_ns
        self.payload = type("Payload", (), {"components": [component]})()
        self.queued = False

    def queue(self):
        self.queued = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.queue()
        return False


class FakeCameraDevice:
    """One camera: its serial, features, sensor and what it has taken.

    Parameters
    ----------
    serial : str
    clock : VirtualClock
    formats : tuple of str
        The pixel formats it offers (first: its default).
    exposure_node : str
        ``ExposureTime`` (SFNC) or ``ExposureTimeAbs`` (older GigE cameras); None: none.
    incomplete : set of int
        Frame ids whose transfer is incomplete (dropped by harvesters).
    clock_offset_s : float
        The camera's clock minus the virtual clock.
    size : (width, height)
    """

    def __init__(self, serial, clock, *, formats=("Mono8", "Mono12"),
                 exposure_node="ExposureTime", incomplete=(), clock_offset_s=0.0,
                 size=(8, 4)):  # fmt: skip
        self.serial, self.clock = serial, clock
        self.formats, self.incomplete = tuple(formats), set(incomplete)
        self.clock_offset_s, self.size = clock_offset_s, size
        self.frames_taken = 0
        self.queue: deque[FakeBuffer] = deque()
        self.acquiring = False
        nodes = {
            "PixelFormat": FakeNode(self.formats[0], list(self.formats)),
            "TriggerSelector": FakeNode("FrameStart", ["FrameStart", "AcquisitionStart"]),
            "TriggerMode": FakeNode("Off", ["Off", "On"]),
            "TriggerSource": FakeNode("Line0", ["Line0", "Line1", "Software"]),
            "TriggerActivation": FakeNode("RisingEdge", ["RisingEdge", "FallingEdge"]),
            "ExposureAuto": FakeNode("Continuous", ["Off", "Once", "Continuous"]),
            "TriggerSoftware": FakeNode(on_execute=self._software_trigger),
        }
        if exposure_node is not None:
            nodes[exposure_node] = FakeNode(10000.0)
        self.node_map = FakeNodeMap(nodes)
        self.nodes = nodes

    def _software_trigger(self):
        if self.nodes["TriggerMode"].value == "On" and (
            self.nodes["TriggerSource"].value == "Software"
        ):
            self.expose()

    def pulse(self, line):
        if self.nodes["TriggerMode"].value == "On" and self.nodes["TriggerSource"].value == line:
            self.expose()

    def expose(self):
        """Take one frame now: its pixels are its frame id (mod the format's range)."""
        if not self.acquiring:
            return
        self.frames_taken += 1
        frame_id = self.frames_taken
        if frame_id in self.incomplete:
            return  # lost packets: harvesters re-queues the buffer, nobody sees it
        w, h = self.size
        fmt = self.nodes["PixelFormat"].value
        if fmt == "Mono8":
            data = np.full(w * h, frame_id % 256, np.uint8)
        elif fmt.startswith("Bayer"):
            data = np.full(w * h, frame_id % 256, np.uint8)
        else:  # Mono12 as harvesters gives it: 12-bit values in 16-bit words
            data = np.full(w * h, 4095 if frame_id == 1 else frame_id % 4096, np.uint16)
        t_ns = round((self.clock.now() + self.clock_offset_s) * 1e9)
        self.queue.append(FakeBuffer(frame_id, t_ns, _Component(data, w, h, fmt)))


class FakeAcquirer:
    def __init__(self, device):
        self.device = device
        self.remote_device = type("Remote", (), {"node_map": device.node_map})()
        self.destroyed = False

    def start(self):
        self.device.acquiring = True

    def stop(self):
        self.device.acquiring = False

    def destroy(self):
        self.destroyed = True

    def try_fetch(self, *, timeout):
        try:
            return self.fetch(timeout=timeout)
        except TimeoutException:
            return None

    def fetch(self, *, timeout):
        if not self.device.queue:
            self.device.clock.sleep(timeout)
            raise TimeoutException("no buffer within the timeout")
        return self.device.queue.popleft()


class FakeGenTLProducer:
    """A ``.cti`` with its cameras; :meth:`harvester` is the ``harvester_factory``."""

    def __init__(self, devices):
        self.devices = list(devices)
        self.loaded_by = None
        self.loads = 0
        self.updates = 0
        self.fail_on = {}  # method name -> exception to raise there

    def harvester(self):
        return FakeHarvester(self)

    def pulse(self, line="Line0"):
        for d in self.devices:
            d.pulse(line)


class FakeHarvester:
    def __init__(self, producer):
        self.producer = producer
        self.device_info_list = []

    def _maybe_fail(self, what):
        exc = self.producer.fail_on.get(what)
        if exc is not None:
            raise exc

    def add_file(self, path, check_existence=False, check_validity=False):
        self._maybe_fail("add_file")
        if self.producer.loaded_by is not None and self.producer.loaded_by is not self:
            raise ResourceInUseException("GC_ERR_RESOURCE_IN_USE: the producer is in use")
        self.producer.loaded_by = self
        self.producer.loads += 1

    def update(self):
        self.producer.updates += 1
        devices = self.producer.devices
        k = self.producer.updates % len(devices) if devices else 0
        order = devices[k:] + devices[:k]  # discovery order changes
        self.device_info_list = [type("DeviceInfo", (), {"serial_number": d.serial})()
                                 for d in order]  # fmt: skip
        self._order = order

    def create(self, key):
        self._maybe_fail("create")
        if isinstance(key, dict):
            (device,) = [d for d in self.producer.devices if d.serial == key["serial_number"]]
        else:
            device = self._order[key]
        return FakeAcquirer(device)

    def reset(self):
        if self.producer.loaded_by is self:
            self.producer.loaded_by = None
