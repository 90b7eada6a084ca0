"""A straightforward per-sample Python labeller, written from PROTOCOL.md section 2 line by
line with scalar math. It is the speed reference of the labelling benchmark and a second,
independent implementation for the tests; it is not used by the pipeline."""
from __future__ import annotations

import math

from ..deliberation.ties import ge, gt, le, lt  # ties decided as exact arithmetic would


def _rot(q):
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]


def _to_body(R, d):
    return [R[0][i] * d[0] + R[1][i] * d[1] + R[2][i] * d[2] for i in range(3)]


def _sub(a, b):
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def _norm(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def corridor_ref(p_tilde, prior, th):
    if prior == "down":
        return "corridor_down_approach"
    x, y = p_tilde[0], p_tilde[1]
    rho = math.hypot(x, y)
    beta = math.atan2(y, max(x, th.beta_x_floor) if th.beta_x_floor is not None else x)
    a, g = th.alpha, th.gamma
    lo, hi = {"front_left": (-a, -g), "front": (-g, g), "front_right": (g, a)}[prior]
    if th.corridor_closed:
        inside, below = ge(beta, lo) and le(beta, hi), lt(beta, lo)
    elif prior == "front_left":
        inside, below = ge(beta, lo) and lt(beta, hi), lt(beta, lo)
    elif prior == "front":
        inside, below = ge(beta, lo) and le(beta, hi), lt(beta, lo)
    else:
        inside, below = gt(beta, lo) and le(beta, hi), le(beta, lo)
    if lt(rho, th.eps_c) or inside:
        return "corridor_centered"
    return "corridor_left_deviation" if below else "corridor_right_deviation"


def label_sample_ref(positions, orientations, t, target, prior, th, stop_mode="convergence", use_corridor=True):
    """Labels of sample t as a dict of names (None where unlabelled)."""
    T = len(positions)
    R = _rot(orientations[t])
    p = positions[t]
    w = [_to_body(R, _sub(positions[min(t + k * th.stride, T - 1)], p)) for k in range(1, th.K + 1)]
    dx, dy, dz = w[-1]
    theta = math.atan2(dy, dx)
    mu = [c / th.K for c in w[-1]]
    prev = [0.0, 0.0, 0.0]
    m = []
    for wk in w:
        m.append(_norm(_sub(wk, prev)))
        prev = wk
    kappa = m[0] - m[-1]
    d_tar = _norm(_sub(positions[min(t + th.K * th.stride, T - 1)], target))
    b_prox = lt(d_tar, th.delta)
    b_conv = lt(m[-1], th.eps_m) and gt(kappa, th.eps_kappa)
    stop = (b_prox and b_conv) if stop_mode == "convergence" else b_prox
    # corridor
    p_tilde = _to_body(_rot(orientations[0]), _sub(p, positions[0]))
    corridor = corridor_ref(p_tilde, prior, th)
    # target direction
    r = _to_body(R, _sub(target, p))
    if ge(math.atan2(r[2], math.hypot(r[0], r[1])), math.pi / 2 - th.down_half_fov):
        direction = "down"
    else:
        phi = math.atan2(r[1], r[0])
        direction = "front_left" if lt(phi, -th.gamma_direction) else "front_right" if gt(phi, th.gamma_direction) else "front"
    # maneuver
    if stop:
        action = "hover"
    elif gt(dz, th.eps_d) and lt(abs(dx), th.eps_s):
        action = "align_left_down" if lt(dy, -th.eps_l) else "align_right_down" if gt(dy, th.eps_l) else "descend"
    elif gt(dx, th.eps_f):
        if lt(theta, -th.gamma_maneuver):
            action = "forward_left"
        elif gt(theta, th.gamma_maneuver):
            action = "forward_right"
        elif gt(mu[0], th.eps_mux) and gt(mu[2], th.eps_muz):
            action = "forward_down"
        else:
            action = "forward"
    else:
        action = None
    out = dict(waypoints_body=w, corridor_state=corridor, target_direction=direction, action=action, stop=stop)
    # diagnosis
    if action is None:
        return dict(out, diagnosis=None, excluded="unassigned")
    if stop:
        return dict(out, diagnosis="terminal_converging", excluded=None)
    if b_prox and gt(kappa, th.eps_kappa):
        return dict(out, diagnosis="approach_and_contract", excluded=None)
    if use_corridor and corridor == "corridor_left_deviation":
        if action in ("forward_right", "align_right_down") or (action == "forward" and gt(dy, -th.eps_r)):
            return dict(out, diagnosis="lateral_realign_right", excluded=None)
        if action in ("forward_left", "align_left_down", "forward"):
            return dict(out, diagnosis=None, excluded="corridor_incompatible")
    if use_corridor and corridor == "corridor_right_deviation":
        if action in ("forward_left", "align_left_down") or (action == "forward" and lt(dy, th.eps_r)):
            return dict(out, diagnosis="lateral_realign_left", excluded=None)
        if action in ("forward_right", "align_right_down", "forward"):
            return dict(out, diagnosis=None, excluded="corridor_incompatible")
    if action in ("forward_left", "align_left_down"):
        z = "lateral_realign_left"
    elif action in ("forward_right", "align_right_down"):
        z = "lateral_realign_right"
    elif action in ("descend", "forward_down"):
        z = "vertical_realign"
    else:
        z = "forward_progress" if direction == "front" else "fine_realign"
    return dict(out, diagnosis=z, excluded=None)


def label_episode_ref(episode, th, stop_mode="convergence", use_corridor=True):
    pos = [list(map(float, p)) for p in episode.positions]
    ori = [list(map(float, q)) for q in episode.orientations]
    tar = list(map(float, episode.target_position))
    return [label_sample_ref(pos, ori, t, tar, episode.prior, th, stop_mode, use_corridor) for t in range(len(pos) - 1)]
