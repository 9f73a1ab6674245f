"""Reconstruction metrics, as the QUART-Online code computes them, and standard ones beside.

All are computed over every value of a set at once, on commands normalised to [-1, 1]
per dimension, with x the original, y the reconstruction and e = x - y.

- ``mae``  = mean |e|.
- ``psnr`` = 10 log10(1 / mean e^2): the paper's definition, peak taken as 1.0.
  ``psnr_range`` uses the true peak-to-peak range of normalised data (2.0): + 6.02 dB.
- ``uqi``  = 1 - sqrt(sum e^2 / (sum (x - mean x)^2 * sum (y - mean y)^2)): the paper's
  "UQI" (not Wang and Bovik's index). ``uqi_wang_bovik`` = 4 cov(x,y) mean(x) mean(y) /
  ((var x + var y)(mean(x)^2 + mean(y)^2)), the standard universal quality index.
- ``aki``  = alpha^2 + beta, alpha = mean(e) / std(x), beta = mean((e - alpha)^2) / var(y):
  the paper's "average kurtosis index" as its code computes it (lower is better).
  ``error_kurtosis`` = E[(e - mean e)^4] / var(e)^2, the standard (non-excess) kurtosis.
"""

from __future__ import annotations

import numpy as np


def reconstruction_metrics(x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError("original and reconstruction differ in size")
    e = x - y
    mse = float(np.mean(e**2))
    eps = 1e-20
    alpha = float(np.mean(e) / (np.std(x) + eps))
    beta = float(np.mean((e - alpha) ** 2) / (np.var(y) + eps))
    mx, my = x.mean(), y.mean()
    vx, vy = x.var(), y.var()
    cov = float(np.mean((x - mx) * (y - my)))
    ve = e.var()
    return {
        "mae": float(np.mean(np.abs(e))),
        "mse": mse,
        "psnr": float(10 * np.log10(1.0 / max(mse, eps))),
        "psnr_range": float(10 * np.log10(4.0 / max(mse, eps))),
        "uqi": float(1 - np.sqrt(np.sum(e**2) / (np.sum((x - mx) ** 2) * np.sum((y - my) ** 2) + eps))),
        "uqi_wang_bovik": float(4 * cov * mx * my / ((vx + vy) * (mx**2 + my**2) + eps)),
        "aki": alpha**2 + beta,
        "error_kurtosis": float(np.mean((e - e.mean()) ** 4) / (ve**2 + eps)),
    }
