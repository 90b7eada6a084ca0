"""Implicit flight corridor (paper section 4.2, eq. 4-5). Batched over samples."""
from __future__ import annotations

import numpy as np

from .presets import Thresholds
from .ties import ge, gt, le, lt
from ..vocab import C_CENTERED, C_DOWN, C_LEFT, C_RIGHT, D_DOWN, D_F, D_FL, D_FR


def corridor_position(p_tilde: np.ndarray, th: Thresholds) -> tuple[np.ndarray, np.ndarray]:
    # eq. 5: rho = |p~_xy|, beta = atan2(p~_y, p~_x) (release: x floored at 1e-6)
    x, y = p_tilde[..., 0], p_tilde[..., 1]
    rho = np.hypot(x, y)
    if th.beta_x_floor is not None:
        x = np.maximum(x, th.beta_x_floor)
    return rho, np.arctan2(y, x)


def corridor_bounds(prior: np.ndarray, th: Thresholds) -> tuple[np.ndarray, np.ndarray]:
    # eq. 4: B(D0) lower and upper bounds per sample (down has no horizontal reference)
    a, g = th.alpha, th.gamma
    lo = np.select([prior == D_FL, prior == D_F, prior == D_FR], [-a, -g, g], np.nan)
    hi = np.select([prior == D_FL, prior == D_F, prior == D_FR], [-g, g, a], np.nan)
    return lo, hi


def in_corridor_interval(beta: np.ndarray, prior: np.ndarray, th: Thresholds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(inside, below, above) of beta w.r.t. B(D0), with the paper's half-open ends."""
    lo, hi = corridor_bounds(prior, th)
    if th.corridor_closed:
        below, above = lt(beta, lo), gt(beta, hi)
    else:
        # paper: front_left [-a,-g), front [-g,g], front_right (g,a]
        lo_open = prior == D_FR
        hi_open = prior == D_FL
        below = np.where(lo_open, le(beta, lo), lt(beta, lo))
        above = np.where(hi_open, ge(beta, hi), gt(beta, hi))
    return ~(below | above), below, above


def corridor_state(p_tilde: np.ndarray, prior: np.ndarray, th: Thresholds) -> np.ndarray:
    """C_t from the start-frame displacement p~ = R_0^T (p_t - p_0) and the prior D0."""
    rho, beta = corridor_position(p_tilde, th)
    inside, below, _ = in_corridor_interval(beta, prior, th)
    state = np.where(below, C_LEFT, C_RIGHT)
    state = np.where(lt(rho, th.eps_c) | inside, C_CENTERED, state)
    return np.where(prior == D_DOWN, C_DOWN, state).astype(np.int8)


def corridor_state_online(position: np.ndarray, start_position: np.ndarray, start_orientation_xyzw: np.ndarray,
                          prior: "str | np.ndarray", th: Thresholds) -> np.ndarray:
    """C_t in closed loop, from odometry only (never from the target)."""
    from ..geometry import world_to_body
    from ..vocab import DIRECTION_CODE

    if isinstance(prior, str):
        prior = np.asarray(DIRECTION_CODE[prior])
    p_tilde = world_to_body(position, start_position, start_orientation_xyzw)
    return corridor_state(np.asarray(p_tilde), np.asarray(prior), th)
