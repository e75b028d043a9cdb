"""probescan: a stereo structured-light scanner and an optically tracked touch probe.

Layers (see docs/conventions.md and the design): ``geometry`` (pure math) ->
``camera``, ``structured_light``, ``flag``, ``probe``, ``inspection`` -> ``sim`` ->
``app`` (with ``hardware``, ``devices``, ``io`` and ``session``) -> ``cli``.

The sub-packages are imported on first use (``probescan.camera.Camera`` loads the camera
package then), so that ``import probescan`` is light; docs/api.md shows a scan and a probed
point from Python.

Examples
--------
>>> import probescan
>>> probescan.__version__
'0.1.0'
>>> probescan.geometry.RigidTransform.identity("world", "part").apply([[1.0, 2.0, 3.0]])
array([[1., 2., 3.]])
"""

from probescan._lazy import attach

__version__ = "0.1.0"

__getattr__, __dir__, _lazy_all = attach(
    __name__,
    {},
    submodules=[
        "camera", "devices", "errors", "flag", "geometry", "hardware", "inspection", "io",
        "probe", "session", "sim", "structured_light",
    ],
)  # fmt: skip
__all__ = ["__version__", *_lazy_all]
