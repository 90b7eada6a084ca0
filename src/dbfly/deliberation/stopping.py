"""Terminal-convergence-aware stopping strategy (paper section 4.4, eq. 10-12)."""
from __future__ import annotations

import numpy as np

from .presets import Thresholds
from .ties import gt, lt


def proximity_evidence(d_tar_K: np.ndarray, th: Thresholds) -> np.ndarray:
    # eq. 11: b_prox = 1[d^tar_{t,K} < delta]
    return lt(d_tar_K, th.delta)


def convergence_evidence(m: np.ndarray, kappa: np.ndarray, th: Thresholds) -> np.ndarray:
    # eq. 11: b_conv = 1[m_K < eps_m and kappa > eps_kappa]
    return lt(m[-1], th.eps_m) & gt(kappa, th.eps_kappa)  # m: (K, N)


def stop_label(b_prox: np.ndarray, b_conv: np.ndarray, mode: str = "convergence") -> np.ndarray:
    """S_t: eq. 12 (conjunction), or b_prox alone for the w/o Stop ablation."""
    if mode == "convergence":
        return b_prox & b_conv
    if mode == "proximity":
        return b_prox.copy()
    raise ValueError(f"unknown stop label mode {mode!r}; expected 'convergence' or 'proximity'")
