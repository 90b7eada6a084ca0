"""Spatial maneuver decision chain (paper section 4.3, eq. 6-9): target direction,
maneuver decision and spatial diagnosis. Pure batched functions over samples."""
from __future__ import annotations

import numpy as np

from .presets import Thresholds
from .ties import ge, gt, le, lt
from ..vocab import (
    A_ALIGN_L, A_ALIGN_R, A_DESCEND, A_FWD, A_FWD_DOWN, A_FWD_L, A_FWD_R, A_HOVER,
    C_LEFT, C_RIGHT, D_DOWN, D_F, D_FL, D_FR, NONE,
    X_CORRIDOR, X_NONE, X_UNASSIGNED,
    Z_APPROACH, Z_FINE, Z_FWD, Z_LAT_L, Z_LAT_R, Z_TERMINAL, Z_VERT,
)


def target_direction(r_body: np.ndarray, th: Thresholds) -> np.ndarray:
    """D_t from the target offset in the body frame r = R_t^T (p_tar - p_t) (project rule)."""
    rx, ry, rz = r_body[..., 0], r_body[..., 1], r_body[..., 2]
    in_down_cone = ge(np.arctan2(rz, np.hypot(rx, ry)), np.pi / 2 - th.down_half_fov)
    phi = np.arctan2(ry, rx)
    lateral = np.where(lt(phi, -th.gamma_direction), D_FL, np.where(gt(phi, th.gamma_direction), D_FR, D_F))
    return np.where(in_down_cone, D_DOWN, lateral).astype(np.int8)


def motion_features(w: np.ndarray) -> dict[str, np.ndarray]:
    """eq. 6 and 10 from waypoint components w (3,K,N): theta, mu, increments' magnitudes
    m (K,N), kappa. Samples on the last axis so that every product runs over long rows."""
    K = w.shape[1]
    dw = np.empty_like(w)
    dw[:, 0] = w[:, 0]
    np.subtract(w[:, 1:], w[:, :-1], out=dw[:, 1:])  # dw_k = w_k - w_{k-1}, w_0 = 0
    m = np.sqrt(dw[0] * dw[0] + dw[1] * dw[1] + dw[2] * dw[2])  # eq. 10
    dK = w[:, -1].T  # (N,3)
    return {
        "dK": dK,
        "theta": np.arctan2(dK[:, 1], dK[:, 0]),  # eq. 6
        "mu": dK / K,  # eq. 6: the mean increment telescopes to w_K / K
        "m": m,
        "kappa": m[0] - m[-1],  # eq. 10
    }


def downward_motion(dK: np.ndarray, th: Thresholds) -> np.ndarray:
    # eq. 7: dz_K > eps_d and |dx_K| < eps_s
    return gt(dK[..., 2], th.eps_d) & lt(np.abs(dK[..., 0]), th.eps_s)


def forward_motion(dK: np.ndarray, th: Thresholds) -> np.ndarray:
    # eq. 8: dx_K > eps_f
    return gt(dK[..., 0], th.eps_f)


def forward_down_motion(mu: np.ndarray, th: Thresholds) -> np.ndarray:
    # eq. 9: mu_x > eps_mux and mu_z > eps_muz
    return gt(mu[..., 0], th.eps_mux) & gt(mu[..., 2], th.eps_muz)


def maneuver_decision(stop: np.ndarray, feats: dict[str, np.ndarray], th: Thresholds) -> np.ndarray:
    """A_t, first rule that applies; NONE when no rule applies (unassigned)."""
    dK, theta, mu = feats["dK"], feats["theta"], feats["mu"]
    dy = dK[..., 1]
    down_mode = np.where(lt(dy, -th.eps_l), A_ALIGN_L, np.where(gt(dy, th.eps_l), A_ALIGN_R, A_DESCEND))
    fwd_mode = np.where(
        lt(theta, -th.gamma_maneuver), A_FWD_L,
        np.where(gt(theta, th.gamma_maneuver), A_FWD_R, np.where(forward_down_motion(mu, th), A_FWD_DOWN, A_FWD)),
    )
    return np.select(
        [stop, downward_motion(dK, th), forward_motion(dK, th)],
        [A_HOVER, down_mode, fwd_mode],
        NONE,
    ).astype(np.int8)


def terminal_diagnosis(stop: np.ndarray, b_prox: np.ndarray, kappa: np.ndarray, th: Thresholds) -> np.ndarray:
    """Terminal-related diagnosis (section 4.4): terminal_converging, approach_and_contract or NONE."""
    approach = b_prox & gt(kappa, th.eps_kappa)
    return np.where(stop, Z_TERMINAL, np.where(approach, Z_APPROACH, NONE)).astype(np.int8)


def corridor_recovery_diagnosis(action: np.ndarray, corridor: np.ndarray, dy: np.ndarray,
                                th: Thresholds) -> tuple[np.ndarray, np.ndarray]:
    """Corridor recovery before the action-induced diagnosis (section 4.3).

    Returns (diagnosis or NONE to fall through, incompatible mask)."""
    left, right = corridor == C_LEFT, corridor == C_RIGHT
    fwd = action == A_FWD
    rightward = (action == A_FWD_R) | (action == A_ALIGN_R)
    leftward = (action == A_FWD_L) | (action == A_ALIGN_L)
    to_right = left & (rightward | (fwd & gt(dy, -th.eps_r)))
    to_left = right & (leftward | (fwd & lt(dy, th.eps_r)))
    incompatible = (left & (leftward | (fwd & le(dy, -th.eps_r)))) | (right & (rightward | (fwd & ge(dy, th.eps_r))))
    z = np.where(to_right, Z_LAT_R, np.where(to_left, Z_LAT_L, NONE))
    return z.astype(np.int8), incompatible


def action_diagnosis(action: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Diagnosis induced by the maneuver inside the corridor (section 4.3)."""
    return np.select(
        [
            (action == A_FWD_L) | (action == A_ALIGN_L),
            (action == A_FWD_R) | (action == A_ALIGN_R),
            (action == A_DESCEND) | (action == A_FWD_DOWN),
            (action == A_FWD) & (direction == D_F),
            action == A_FWD,
        ],
        [Z_LAT_L, Z_LAT_R, Z_VERT, Z_FWD, Z_FINE],
        NONE,
    ).astype(np.int8)


def spatial_diagnosis(stop, b_prox, kappa, action, corridor, direction, dy, th: Thresholds,
                      use_corridor: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Z_t, first rule that applies, and the exclusion code of each sample."""
    z = terminal_diagnosis(stop, b_prox, kappa, th)
    excluded = np.where(action == NONE, X_UNASSIGNED, X_NONE).astype(np.int8)
    open_ = (z == NONE) & (action != NONE)
    if use_corridor:  # rule 3; variants without the corridor skip it (rule 4)
        z_corr, incompatible = corridor_recovery_diagnosis(action, corridor, dy, th)
        excluded = np.where(open_ & incompatible, X_CORRIDOR, excluded).astype(np.int8)
        z = np.where(open_, z_corr, z)
        open_ = open_ & (z == NONE) & ~incompatible
    z = np.where(open_, action_diagnosis(action, direction), z)
    z = np.where(excluded != X_NONE, NONE, z)
    return z.astype(np.int8), excluded
