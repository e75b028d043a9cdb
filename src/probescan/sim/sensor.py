"""The camera's sensor in the virtual rig: expected electrons to the digital image (shot
noise, full well, read noise, black level, gain, quantisation, ADC range)."""

from __future__ import annotations

import numpy as np

from probescan.sim.rig import SensorConfig

_GAUSSIAN_SHOT_E = 100.0
"""Expected counts from which shot noise is drawn from the normal approximation of
its Poisson law (see :func:`sensor_readout`)."""


def _shot_noise(lam: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Counts of expected value ``lam`` (float32, any shape): Poisson below
    :data:`_GAUSSIAN_SHOT_E`, ``lam + sqrt(lam) z`` above."""
    out = lam + np.sqrt(lam) * rng.standard_normal(lam.shape, dtype=np.float32)
    flat_lam, flat_out = lam.ravel(), out.reshape(-1)  # out is new, so reshape is a view
    low = np.flatnonzero(flat_lam < _GAUSSIAN_SHOT_E)
    if len(low):
        flat_out[low] = rng.poisson(flat_lam[low])
    return out


def sensor_readout(
    sensor: SensorConfig,
    signal_e: np.ndarray,
    *,
    rng: np.random.Generator,
    noise_scale: float = 1.0,
) -> np.ndarray:
    """Turn expected electrons into the camera's digital image.

    Shot noise is Poisson (``Poisson(s / k^2) * k^2``, variance ``k^2 s``; exactly
    Poisson at ``noise_scale`` = 1), drawn as such below :data:`_GAUSSIAN_SHOT_E`
    expected counts and as its normal approximation (the same mean and variance; skewness
    ``1 / sqrt(s / k^2)`` <= 0.1, far below one DN of an 8-bit sensor) above, where it is
    three to four times cheaper to draw; then the full-well clip, then Gaussian read noise
    of ``k * read_noise_e``, the black-level offset, the gain, rounding to integer DN and
    clipping to the ADC range.

    Parameters
    ----------
    sensor : SensorConfig
    signal_e : ndarray of shape (H, W), electrons
        Expected collected electrons per pixel.
    rng : numpy.random.Generator
    noise_scale : float
        k, scales every noise source (0: noiseless; quantisation remains).

    Returns
    -------
    ndarray of shape (H, W), uint8 (8-bit) or uint16 (12-bit), DN
    """
    if noise_scale < 0:
        raise ValueError(f"noise_scale must be >= 0, got {noise_scale}")
    e = np.maximum(np.asarray(signal_e, dtype=np.float32), np.float32(0.0))
    k2 = noise_scale * noise_scale
    if noise_scale > 0:
        e = _shot_noise(e / np.float32(k2), rng) * np.float32(k2)
    e = np.minimum(e, np.float32(sensor.full_well_e))
    if noise_scale > 0 and sensor.read_noise_e > 0:
        z = rng.standard_normal(e.shape, dtype=np.float32)
        e += z * np.float32(noise_scale * sensor.read_noise_e)
    dn = np.rint((e.astype(np.float64) + sensor.black_level_e) * sensor.gain)
    dn = np.clip(dn, 0, sensor.max_dn)
    return dn.astype(np.uint8 if sensor.bit_depth == 8 else np.uint16)
