"""Whole-trajectory labelling, vectorised over every sample of every episode at once."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np

from ..variants import Variant, get_variant
from .. import vocab
from .corridor import corridor_state
from .decision_chain import maneuver_decision, motion_features, spatial_diagnosis, target_direction
from .presets import Thresholds, get_thresholds
from .stopping import convergence_evidence, proximity_evidence, stop_label

_COLUMNS_NAMED = {
    "corridor_state": vocab.CORRIDOR_STATES,
    "target_direction": vocab.DIRECTIONS,
    "action": vocab.ACTIONS,
    "diagnosis": vocab.DIAGNOSES,
}
_EXCLUDED_NAMES = (None,) + vocab.EXCLUSIONS


@dataclass
class Labels:
    """Columnar labels, one row per sample (t = 0..T-2 of each episode).

    Integer-coded columns (-1 = no label) decode through ``row(i)`` / iteration."""

    episode_index: np.ndarray  # (N,) index into the labelled episode list
    t: np.ndarray  # (N,) frame index within its episode
    waypoints_components: np.ndarray  # (3,K,N): x, y, z rows (see waypoints_body)
    corridor_state: np.ndarray
    target_direction: np.ndarray
    action: np.ndarray
    diagnosis: np.ndarray
    stop: np.ndarray  # bool
    b_prox: np.ndarray
    b_conv: np.ndarray
    kappa: np.ndarray
    m_K: np.ndarray
    d_tar_K: np.ndarray
    excluded: np.ndarray  # 0 kept, 1 unassigned, 2 corridor_incompatible
    episode_ids: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(len(self.t))

    @property
    def waypoints_body(self) -> np.ndarray:
        """(N,K,3) body-frame waypoints (a view of the component rows)."""
        return self.waypoints_components.transpose(2, 1, 0)

    @property
    def kept(self) -> np.ndarray:
        return self.excluded == vocab.X_NONE

    def row(self, i: int) -> dict:
        r = {
            "episode_id": self.episode_ids[self.episode_index[i]] if self.episode_ids else int(self.episode_index[i]),
            "t": int(self.t[i]),
            "waypoints_body": self.waypoints_body[i],
            "stop": bool(self.stop[i]),
            "excluded": _EXCLUDED_NAMES[self.excluded[i]],
            "b_prox": bool(self.b_prox[i]), "b_conv": bool(self.b_conv[i]),
            "kappa": float(self.kappa[i]), "m_K": float(self.m_K[i]), "d_tar_K": float(self.d_tar_K[i]),
        }
        for col, names in _COLUMNS_NAMED.items():
            c = int(getattr(self, col)[i])
            r[col] = names[c] if c >= 0 else None
        return r

    def __getitem__(self, i: int) -> dict:
        return self.row(int(i))

    def __iter__(self) -> Iterator[dict]:
        return (self.row(i) for i in range(len(self)))

    def names(self, column: str) -> list:
        """A coded column decoded to names (None for no label)."""
        if column == "excluded":
            return [_EXCLUDED_NAMES[c] for c in self.excluded]
        return vocab.decode(getattr(self, column), _COLUMNS_NAMED[column])


def _rotation_rows(q: np.ndarray) -> np.ndarray:
    """Body->world rotations of unit quaternions [x,y,z,w] as a (3,3,M) array of components
    (structure of arrays: every later product runs over contiguous rows)."""
    x, y, z, w = np.ascontiguousarray(q.T)
    n = np.sqrt(x * x + y * y + z * z + w * w)
    if not np.all(np.isfinite(n)) or np.any(n < 1e-9):
        raise ValueError("an orientation has zero norm or non-finite components")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _to_body(R: np.ndarray, d: np.ndarray) -> np.ndarray:
    """R^T d as components (3,...,n) for R (3,3,n) and d (3,...,n); n last keeps rows long.
    (one einsum pass reads d once per output component: faster than nine broadcast products)"""
    return np.einsum("j...n,jin->i...n", d, R)


def _future_indices(starts: np.ndarray, ends: np.ndarray, frame: np.ndarray, ep: np.ndarray, K: int, stride: int) -> np.ndarray:
    # min(t + k*stride, T-1) in flat indices: future frames past the end repeat the final pose
    k = np.arange(1, K + 1)[:, None] * stride
    return np.minimum(frame[None, :] + k, (ends[ep] - 1)[None, :])  # (K, n)


def label_arrays(positions: np.ndarray, orientations: np.ndarray, lengths: np.ndarray, targets: np.ndarray,
                 priors: np.ndarray, th: Thresholds, variant: Variant) -> Labels:
    """Label flat concatenated trajectories: positions (M,3), orientations (M,4), lengths (E,)."""
    lengths = np.asarray(lengths, dtype=np.int64)
    if np.any(lengths < 2):
        bad = np.flatnonzero(lengths < 2).tolist()
        raise ValueError(f"episodes {bad} have fewer than 2 frames; a sample needs one future frame")
    ends = np.cumsum(lengths)
    starts = ends - lengths
    ep_of_frame = np.repeat(np.arange(len(lengths)), lengths)
    # samples: every frame but the last of each episode
    is_sample = np.ones(len(positions), bool)
    is_sample[ends - 1] = False
    frame = np.flatnonzero(is_sample)
    ep = ep_of_frame[frame]
    R_all = _rotation_rows(orientations)
    Rt = R_all[:, :, frame]
    P = np.ascontiguousarray(positions.T)  # (3,M)
    p = P[:, frame]
    fut = _future_indices(starts, ends, frame, ep, th.K, th.stride)
    d = P[:, fut]
    d -= p[:, None, :]
    w = _to_body(Rt, d)  # w_k = R_t^T (p_{t+k} - p_t), components (3,K,n)
    feats = motion_features(w)

    s0 = starts[ep]
    p_tilde = _to_body(R_all[:, :, s0], p - P[:, s0]).T  # R_0^T (p_t - p_0)
    prior = priors[ep]
    corridor = corridor_state(p_tilde, prior, th)
    tg = np.ascontiguousarray(targets.T)[:, ep]
    r_body = _to_body(Rt, tg - p).T
    direction = target_direction(r_body, th)

    last = fut[-1]
    d_tar_K = np.sqrt(sum((P[i][last] - tg[i]) ** 2 for i in range(3)))
    b_prox = proximity_evidence(d_tar_K, th)
    b_conv = convergence_evidence(feats["m"], feats["kappa"], th)
    stop = stop_label(b_prox, b_conv, variant.stop_label or "convergence")
    action = maneuver_decision(stop, feats, th)
    diagnosis, excluded = spatial_diagnosis(stop, b_prox, feats["kappa"], action, corridor, direction,
                                            feats["dK"][:, 1], th, use_corridor=variant.corridor)
    return Labels(
        episode_index=ep, t=frame - starts[ep], waypoints_components=w, corridor_state=corridor,
        target_direction=direction, action=action, diagnosis=diagnosis, stop=stop, b_prox=b_prox,
        b_conv=b_conv, kappa=feats["kappa"], m_K=feats["m"][-1], d_tar_K=d_tar_K, excluded=excluded,
    )


def label_episodes(episodes: Sequence, preset: "str | Thresholds" = "paper", variant: "str | Variant | None" = None,
                   overrides: dict | None = None) -> Labels:
    """Label every step of every episode in one batched pass."""
    th = get_thresholds(preset, overrides)
    var = get_variant(variant)
    if len(episodes) == 0:
        raise ValueError("no episodes to label")
    lengths = np.array([len(e.positions) for e in episodes], dtype=np.int64)
    positions = np.concatenate([np.asarray(e.positions, float) for e in episodes])
    orientations = np.concatenate([np.asarray(e.orientations, float) for e in episodes])
    targets = np.stack([np.asarray(e.target_position, float) for e in episodes])
    try:
        priors = np.array([vocab.DIRECTION_CODE[e.prior] for e in episodes], dtype=np.int8)
    except KeyError as err:
        raise ValueError(f"unknown direction prior {err.args[0]!r}; expected one of {vocab.DIRECTIONS}") from None
    labels = label_arrays(positions, orientations, lengths, targets, priors, th, var)
    labels.episode_ids = tuple(e.id for e in episodes)
    return labels


def label_episode(episode, preset: "str | Thresholds" = "paper", variant: "str | Variant | None" = None,
                  overrides: dict | None = None) -> Labels:
    """Labels of one episode: one row per step t = 0..T-2 (rows decode to names)."""
    return label_episodes([episode], preset, variant, overrides)
