"""Frames and quaternions (PROTOCOL.md section 1).

World frame NED, body frame FRD, quaternions ``[x, y, z, w]`` inside the project.
Every function is batched over leading dimensions.
"""
from __future__ import annotations

import numpy as np

_NORM_EPS = 1e-9


def normalize_quaternion(q: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) [x,y,z,w]; a zero-norm or non-finite quaternion is an error."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(n < _NORM_EPS):
        raise ValueError("quaternion has zero norm or non-finite components")
    return q / n


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder [w,x,y,z] (map_spawnarea_info.json) to the project's [x,y,z,w]."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 1:4], q[..., :1]], axis=-1)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 3:4], q[..., :3]], axis=-1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Body-to-world rotation R(q) for unit quaternions [x,y,z,w]; shape (...,3,3)."""
    x, y, z, w = np.moveaxis(normalize_quaternion(q), -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    r = np.stack(
        [
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ],
        axis=-1,
    )
    return r.reshape(r.shape[:-1] + (3, 3))


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation matrix (...,3,3) to unit quaternion [x,y,z,w] with w >= 0."""
    r = np.asarray(r, dtype=np.float64)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    # Shepperd's method, all four branches computed then selected (batched).
    t = np.stack([m00 + m11 + m22, m00 - m11 - m22, -m00 + m11 - m22, -m00 - m11 + m22], -1)
    k = np.argmax(t, axis=-1)
    s = np.sqrt(np.maximum(1.0 + np.take_along_axis(t, k[..., None], -1)[..., 0], 1e-12)) * 2
    qw = np.where(k == 0, s / 4, 0) + np.where(k == 1, (r[..., 2, 1] - r[..., 1, 2]) / s, 0) \
        + np.where(k == 2, (r[..., 0, 2] - r[..., 2, 0]) / s, 0) + np.where(k == 3, (r[..., 1, 0] - r[..., 0, 1]) / s, 0)
    qx = np.where(k == 0, (r[..., 2, 1] - r[..., 1, 2]) / s, 0) + np.where(k == 1, s / 4, 0) \
        + np.where(k == 2, (r[..., 0, 1] + r[..., 1, 0]) / s, 0) + np.where(k == 3, (r[..., 0, 2] + r[..., 2, 0]) / s, 0)
    qy = np.where(k == 0, (r[..., 0, 2] - r[..., 2, 0]) / s, 0) + np.where(k == 1, (r[..., 0, 1] + r[..., 1, 0]) / s, 0) \
        + np.where(k == 2, s / 4, 0) + np.where(k == 3, (r[..., 1, 2] + r[..., 2, 1]) / s, 0)
    qz = np.where(k == 0, (r[..., 1, 0] - r[..., 0, 1]) / s, 0) + np.where(k == 1, (r[..., 0, 2] + r[..., 2, 0]) / s, 0) \
        + np.where(k == 2, (r[..., 1, 2] + r[..., 2, 1]) / s, 0) + np.where(k == 3, s / 4, 0)
    q = np.stack([qx, qy, qz, qw], -1)
    q = np.where(q[..., 3:4] < 0, -q, q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def yaw_to_quat(yaw: np.ndarray, pitch: np.ndarray | float = 0.0, roll: np.ndarray | float = 0.0) -> np.ndarray:
    """Quaternion [x,y,z,w] from ZYX Euler angles (yaw about NED down, radians)."""
    yaw, pitch, roll = np.broadcast_arrays(np.asarray(yaw, float), np.asarray(pitch, float), np.asarray(roll, float))
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        -1,
    )


def quat_to_yaw(q: np.ndarray) -> np.ndarray:
    """Yaw (heading about NED z) of quaternion(s) [x,y,z,w]."""
    r = quat_to_matrix(q)
    return np.arctan2(r[..., 1, 0], r[..., 0, 0])


def world_to_body(points_world: np.ndarray, position: np.ndarray, orientation_xyzw: np.ndarray) -> np.ndarray:
    """w = R^T (p - p_t): offsets in the current body frame (PROTOCOL.md section 1).

    points_world (...,N,3) or (...,3); position (...,3); orientation (...,4).
    """
    r = quat_to_matrix(orientation_xyzw)
    d = np.asarray(points_world, float) - np.asarray(position, float)[..., None, :] if np.ndim(points_world) > np.ndim(position) \
        else np.asarray(points_world, float) - np.asarray(position, float)
    if d.ndim == r.ndim - 1:
        return np.einsum("...ji,...j->...i", r, d)
    return np.einsum("...ji,...nj->...ni", r, d)


def body_to_world(points_body: np.ndarray, position: np.ndarray, orientation_xyzw: np.ndarray) -> np.ndarray:
    """p = p_t + R w: world points of body-frame offsets."""
    r = quat_to_matrix(orientation_xyzw)
    w = np.asarray(points_body, float)
    p = np.asarray(position, float)
    if w.ndim == r.ndim - 1:
        return p + np.einsum("...ij,...j->...i", r, w)
    return p[..., None, :] + np.einsum("...ij,...nj->...ni", r, w)


def path_length(positions: np.ndarray) -> float:
    """Length of the polyline through positions (T,3)."""
    p = np.asarray(positions, float)
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
