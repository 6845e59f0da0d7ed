"""NEES: is a filter's covariance honest? Computed against ground truth, over (x, y, yaw) (3 dof).

NEES_k = e_k^T P_k^-1 e_k with e_k = (x, y, wrap(yaw)) estimate minus truth and P_k the published
pose covariance. For a consistent filter NEES_k ~ chi2(3), so the average of N independent samples
lies, with 95 % probability, in chi2.ppf([0.025, 0.975], 3 N) / N (Bar-Shalom, Li, Kirubarajan,
"Estimation with Applications to Tracking and Navigation", 5.4.2).

One run's NEES samples are not independent: dead-reckoned position error is a random walk, so
neighbouring ticks carry nearly the same error. The band is therefore computed for the effective
number of independent samples, N / tau, with tau the integrated autocorrelation time of the NEES
series (Sokal's automatic window). The band for N independent samples is reported beside it.
Across runs (seeds) the averages are independent and the band uses their count.
"""

from __future__ import annotations

import numpy as np

from zenav.common.geometry import wrap_angle

DOF = 3
BAND_PROBABILITY = 0.95


def nees_series(gt: np.ndarray, est: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """gt, est: (N, 3) (x [m], y [m], yaw [rad]); cov: (N, 3, 3) covariances of est. -> (N,) NEES.
    Samples whose covariance is singular are NaN."""
    e = est[:, :3] - gt[:, :3]
    e[:, 2] = wrap_angle(e[:, 2])
    out = np.full(len(e), np.nan)
    ok = np.linalg.det(cov) > 0
    if ok.any():
        out[ok] = np.einsum("ni,ni->n", e[ok], np.linalg.solve(cov[ok], e[ok][..., None])[..., 0])
    return out


def average_band(n_samples: float, dof: int = DOF, p: float = BAND_PROBABILITY) -> tuple[float, float]:
    """The two-sided p band of the mean of n independent chi2(dof) samples."""
    # chi2(dof n).ppf, as scipy.stats computes it, without loading scipy.stats itself; imported
    # here so that importing the summary loads no scipy at all
    from scipy.special import gammaincinv

    n = max(float(n_samples), 1e-9)
    lo, hi = 2 * gammaincinv(dof * n / 2, np.array([(1 - p) / 2, (1 + p) / 2])) / n
    return float(lo), float(hi)


def integrated_autocorrelation_time(series: np.ndarray, c: float = 5.0) -> float:
    """tau = 1 + 2 sum_k rho_k, summed up to Sokal's window M (the first M >= c tau(M)); >= 1."""
    x = np.asarray(series, dtype=float)
    x = x[np.isfinite(x)] - np.nanmean(x)
    n = len(x)
    if n < 4 or not np.any(x):
        return 1.0
    f = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    rho = acf / acf[0]
    taus = 2 * np.cumsum(rho) - 1  # tau(M) = 1 + 2 sum_{k=1}^{M} rho_k
    window = np.arange(n) >= c * taus
    m = int(np.argmax(window)) if window.any() else n - 1
    return float(max(1.0, taus[m]))


def nees_summary(gt: np.ndarray, est: np.ndarray, cov: np.ndarray) -> dict:
    """The figures summary.json reports for one run."""
    series = nees_series(gt, est, cov)
    s = series[np.isfinite(series)]
    if not len(s):
        return {"nees_mean": None, "nees_band": None, "nees_inside": None}
    tau = integrated_autocorrelation_time(s)
    n_eff = len(s) / tau
    band = average_band(n_eff)
    mean = float(s.mean())
    return {"nees_mean": mean, "nees_band": list(band), "nees_inside": bool(band[0] <= mean <= band[1]),
            "nees_samples": len(s), "nees_samples_effective": n_eff,
            "nees_band_iid": list(average_band(len(s)))}
