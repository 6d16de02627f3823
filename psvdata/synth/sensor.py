"""Sensor imperfections the synthetic depth writers share: spatially correlated noise (stereo matching
and structured-light errors are correlated over a matching window, not independent per pixel) and
smooth blobs of missing measurements."""

from __future__ import annotations

import cv2
import numpy as np


def correlated_noise(rng: np.random.Generator, shape: tuple[int, int], corr_px: float) -> np.ndarray:
    """(H, W) float64 Gaussian noise of unit std, correlated over ``corr_px`` pixels (white noise
    blurred by a Gaussian of std ``corr_px``, rescaled to std 1; ``corr_px`` 0 = independent pixels)."""
    noise = rng.normal(0.0, 1.0, shape)
    if corr_px <= 0:
        return noise
    noise = cv2.GaussianBlur(noise, (0, 0), sigmaX=corr_px, borderType=cv2.BORDER_REFLECT)
    return noise / max(float(noise.std()), 1e-12)


def blob_mask(rng: np.random.Generator, h: int, w: int, fraction: float) -> np.ndarray:
    """(H, W) bool random smooth blobs covering about ``fraction`` of the image."""
    if fraction <= 0:
        return np.zeros((h, w), bool)
    coarse = rng.random((max(2, h // 16), max(2, w // 16))).astype(np.float32)
    field = cv2.resize(cv2.GaussianBlur(coarse, (0, 0), 1.0), (w, h), interpolation=cv2.INTER_LINEAR)
    return field > np.quantile(field, 1.0 - fraction)
