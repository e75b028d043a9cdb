"""One grey conversion for every image probescan takes: camera frames, image files, and
the board and flag detectors."""

from __future__ import annotations

import numpy as np

_BGR_WEIGHTS = np.float32([0.114, 0.587, 0.299])  # OpenCV's, of B, G and R
_CV_DEPTHS = (np.uint8, np.uint16, np.float32)


def to_grey(image: np.ndarray) -> np.ndarray:
    """The image as one grey channel.

    Parameters
    ----------
    image : ndarray of shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4)
        Grey, or colour in OpenCV's channel order (BGR, BGRA); integer or float pixels.

    Returns
    -------
    ndarray of shape (H, W)
        Grey as it is (no copy), one channel squeezed (a view), colour weighted with
        OpenCV's ``0.299 R + 0.587 G + 0.114 B`` (alpha dropped): by ``cv2.cvtColor`` for
        uint8, uint16 and float32 pixels, which keep their dtype; other pixels become
        float32.

    Raises
    ------
    ValueError
        Another shape, or pixels that are not numbers.

    Examples
    --------
    >>> import numpy as np
    >>> from probescan.camera import to_grey
    >>> bgr = np.zeros((2, 3, 3), np.uint8)
    >>> bgr[..., 2] = 200  # red
    >>> to_grey(bgr)
    array([[60, 60, 60],
           [60, 60, 60]], dtype=uint8)
    """
    image = np.asarray(image)
    if not (np.issubdtype(image.dtype, np.integer) or np.issubdtype(image.dtype, np.floating)):
        raise ValueError(f"has {image.dtype} pixels; expected integers or floats")
    if image.ndim == 2:
        return image
    if image.ndim != 3:
        raise ValueError(f"has shape {image.shape}; expected (H, W) or (H, W, 1, 3 or 4)")
    channels = image.shape[2]
    if channels == 1:
        return image[:, :, 0]
    if channels not in (3, 4):
        raise ValueError(f"has {channels} channels; expected 1, 3 or 4")
    if image.dtype in _CV_DEPTHS:
        import cv2  # with the first colour image: importing the package loads no OpenCV

        code = cv2.COLOR_BGR2GRAY if channels == 3 else cv2.COLOR_BGRA2GRAY
        return cv2.cvtColor(image, code)
    return image[:, :, :3].astype(np.float32) @ _BGR_WEIGHTS
