"""Expert see-and-reach flights for the procedural benchmark.

The expert imitates a pilot flying a multirotor, so that every deliberation label of
PROTOCOL.md section 2 occurs across episodes:
- a 2-D route at cruise altitude (straight, via an optional lateral detour, or A* on a grid
  of obstacle footprints that reach the altitude the drone will have there);
- pure pursuit of the route with a limited yaw rate: off-axis targets give banked
  forward_left / forward_right arcs, detours give corridor deviations and realigns;
- a glide descent before the goal (forward_down);
- either a gliding final approach, or a vertical descent over the target area that
  corrects a small lateral offset (align_left_down / align_right_down, then descend);
- a decelerating end: the last steps shrink geometrically (stop: m_K < 0.5, kappa > 0).
Positions are logged every `spacing` metres (3-D step) outside the deceleration. A plan
is accepted only if a dense resampling is collision-free; otherwise other parameters are
tried, and ExpertPlanningError is raised when none works.
"""
from __future__ import annotations

import heapq

import numpy as np

from dbfly.geometry import yaw_to_quat
from dbfly.sim.flight import segment_yaws
from dbfly.sim.world import World

CHECK_CLEARANCE = 0.5  # metres kept from boxes and ground by the accepted plan
MARGINS = (3.0, 4.5, 6.0)  # footprint inflation (metres) tried for the route grid


class ExpertPlanningError(RuntimeError):
    """No collision-free expert flight was found."""


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _top_alt(world: World, xy: np.ndarray) -> float:
    """Highest box top over ground point xy (0 if none)."""
    if not world.num_boxes:
        return 0.0
    d = xy - world.box_center[:, :2]
    c, s = np.cos(world.box_yaw), np.sin(world.box_yaw)
    inside = (np.abs(c * d[:, 0] + s * d[:, 1]) <= world.box_half[:, 0]) & (np.abs(-s * d[:, 0] + c * d[:, 1]) <= world.box_half[:, 1])
    tops = world.box_half[:, 2] - world.box_center[:, 2]
    return float(tops[inside].max()) if inside.any() else 0.0


class _Grid:
    """Occupancy of obstacle footprints that reach the drone's altitude there."""

    def __init__(self, world: World, lo: np.ndarray, hi: np.ndarray, cell: float, margin: float, alt_at):
        self.lo, self.cell = lo, cell
        self.n = np.maximum(np.ceil((hi - lo) / cell).astype(int), 1)
        self.occ = np.zeros(tuple(self.n), bool)
        tops = world.box_half[:, 2] - world.box_center[:, 2]
        rad = np.hypot(world.box_half[:, 0], world.box_half[:, 1]) + margin
        for b in np.flatnonzero(tops + 1.5 > alt_at(world.box_center[:, :2], rad)):
            c, h, yaw = world.box_center[b, :2], world.box_half[b, :2] + margin, world.box_yaw[b]
            i0, j0 = np.maximum(np.floor((c - rad[b] - lo) / cell).astype(int), 0)
            i1, j1 = np.minimum(np.ceil((c + rad[b] - lo) / cell).astype(int), self.n)
            if i1 <= i0 or j1 <= j0:
                continue
            gx = lo[0] + (np.arange(i0, i1) + 0.5) * cell - c[0]
            gy = lo[1] + (np.arange(j0, j1) + 0.5) * cell - c[1]
            dx, dy = np.meshgrid(gx, gy, indexing="ij")
            cs, sn = np.cos(yaw), np.sin(yaw)
            self.occ[i0:i1, j0:j1] |= (np.abs(cs * dx + sn * dy) <= h[0]) & (np.abs(-sn * dx + cs * dy) <= h[1])

    def cell_of(self, xy):
        return tuple(np.clip(np.floor((np.asarray(xy) - self.lo) / self.cell).astype(int), 0, self.n - 1))

    def centre(self, ij):
        return self.lo + (np.asarray(ij, float) + 0.5) * self.cell

    def clear_disc(self, xy, r):
        i, j = np.meshgrid(np.arange(self.n[0]), np.arange(self.n[1]), indexing="ij")
        cx, cy = self.centre((0, 0))
        self.occ[(cx + i * self.cell - xy[0]) ** 2 + (cy + j * self.cell - xy[1]) ** 2 <= r * r] = False

    def segment_free(self, a, b) -> bool:
        m = max(2, int(np.ceil(np.linalg.norm(b - a) / (self.cell / 2))))
        pts = a + np.linspace(0, 1, m)[:, None] * (b - a)
        ij = np.floor((pts - self.lo) / self.cell).astype(int)
        ok = np.all((ij >= 0) & (ij < self.n), -1)
        return not self.occ[ij[ok, 0], ij[ok, 1]].any()

    def astar(self, a, b) -> list[np.ndarray] | None:
        s, g = self.cell_of(a), self.cell_of(b)
        nx, ny = self.n
        moves = [(di, dj, np.hypot(di, dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
        best, parent, heap = {s: 0.0}, {s: None}, [(0.0, s)]
        while heap:
            _, cur = heapq.heappop(heap)
            if cur == g:
                path = []
                while cur is not None:
                    path.append(self.centre(cur))
                    cur = parent[cur]
                return path[::-1]
            for di, dj, w in moves:
                nb = (cur[0] + di, cur[1] + dj)
                if not (0 <= nb[0] < nx and 0 <= nb[1] < ny) or self.occ[nb]:
                    continue
                cost = best[cur] + w
                if cost < best.get(nb, np.inf):
                    best[nb], parent[nb] = cost, cur
                    heapq.heappush(heap, (cost + np.hypot(nb[0] - g[0], nb[1] - g[1]), nb))
        return None

    def route(self, a, b, via=None) -> np.ndarray | None:
        """Polyline a -> (via) -> b, straight where free, else A* shortened by line of sight."""
        if via is not None and self.segment_free(a, via) and self.segment_free(via, b):
            return np.array([a, via, b])
        if self.segment_free(a, b):
            return np.array([a, b])
        path = self.astar(a, b)
        if path is None:
            return None
        path = [a] + path[1:-1] + [b]
        out, i = [path[0]], 0
        while i < len(path) - 1:
            j = len(path) - 1
            while j > i + 1 and not self.segment_free(path[i], path[j]):
                j -= 1
            out.append(path[j])
            i = j
        return np.array(out)


def _decelerate(pos, goal, k, spacing, out):
    """Geometric deceleration onto goal: steps k * remaining (k > 0.5 keeps them shrinking)."""
    for _ in range(60):
        d = goal - pos
        dist = np.linalg.norm(d)
        if dist < 0.1 * spacing:
            break
        pos = pos + d / dist * min(spacing, k * dist)
        out.append(pos)
    if np.linalg.norm(goal - pos) > 1e-9:
        out.append(goal.copy())
    return out


def _rollout(start, yaw0, route, alt_c, alt_e, stop, mode, prm, spacing):
    """Kinematic pilot: positions (T,3) at ~spacing along route, then the end phase."""
    pos, yaw = start.copy(), float(yaw0)
    out = [pos]
    if -pos[2] < alt_c - 0.5 and prm["climb_first"]:  # vertical climb before travelling
        while -pos[2] < alt_c - 1e-6:
            pos = pos + np.array([0, 0, -min(0.8 * spacing, alt_c + pos[2])])
            out.append(pos)
    seg = np.diff(route, axis=0)
    seg_len = np.linalg.norm(seg, axis=-1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    total, si, s_proj = cum[-1], 0, 0.0
    rate, look, g = prm["yaw_rate"], prm["lookahead"] * spacing, prm["glide"]
    end_xy = route[-1]
    for _ in range(int(4 * total / spacing) + 400):
        for j in range(si, min(si + 3, len(seg))):  # monotone projection onto the route
            u = np.clip(np.dot(pos[:2] - route[j], seg[j]) / max(seg_len[j] ** 2, 1e-12), 0, 1)
            sj = cum[j] + u * seg_len[j]
            if sj >= s_proj - 1e-9 and (j == si or np.linalg.norm(route[j] + u * seg[j] - pos[:2]) < look):
                s_proj, si = sj, j
        d_rem = max(total - s_proj, np.linalg.norm(end_xy - pos[:2]) if total - s_proj < look else 0.0)
        if mode == "glide" and np.linalg.norm(stop - pos) < prm["decel_start"] * spacing:
            return np.array(_decelerate(pos, stop, prm["k_dec"], spacing, out))
        if mode == "vertical" and np.linalg.norm(end_xy - pos[:2]) < 1.5 * spacing and d_rem < 2 * spacing:
            break
        s_look = min(s_proj + look, total)
        j = min(np.searchsorted(cum, s_look, side="right") - 1, len(seg) - 1)
        tgt = route[j] + (s_look - cum[j]) / max(seg_len[j], 1e-12) * seg[j]
        if np.linalg.norm(tgt - pos[:2]) < 1e-6:
            tgt = end_xy
        err = _wrap(np.arctan2(tgt[1] - pos[1], tgt[0] - pos[0]) - yaw)
        yaw += float(np.clip(err, -rate, rate))
        alt = -pos[2]
        alt_des = min(alt_c, alt_e + g * d_rem)
        dalt = float(np.clip(alt_des - alt, -0.6 * spacing, 0.5 * spacing))
        h = np.sqrt(spacing ** 2 - dalt ** 2) * (0.5 if abs(err) > np.pi / 2 else 1.0)
        pos = pos + np.array([h * np.cos(yaw), h * np.sin(yaw), -dalt])
        out.append(pos)
    else:
        return None
    # vertical phase: descend over the target area, correcting the horizontal offset
    for _ in range(400):
        d = stop - pos
        if np.linalg.norm(d) < prm["decel_start"] * spacing:
            return np.array(_decelerate(pos, stop, prm["k_dec"], spacing, out))
        hz = d[:2] * prm["lat_gain"]
        hn = np.linalg.norm(hz)
        if hn > 0.35 * spacing:
            hz *= 0.35 * spacing / hn
        dz = float(np.clip(d[2], -prm["v_desc"] * spacing, prm["v_desc"] * spacing))
        if abs(dz) < 0.2 * spacing:  # altitude reached early: finish horizontally
            hz = d[:2] * min(1.0, 0.8 * spacing / max(np.linalg.norm(d[:2]), 1e-9))
        step = np.concatenate([hz, [dz]])
        pos = pos + step * min(1.0, spacing / max(np.linalg.norm(step), 1e-9))
        out.append(pos)
    return None


def _collision_free(world: World, positions: np.ndarray) -> bool:
    seg = np.diff(positions, axis=0)
    n = np.maximum(np.ceil(np.linalg.norm(seg, axis=-1) / 0.1).astype(int), 1)
    si = np.repeat(np.arange(len(seg)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + 1) / n[si]
    pts = np.vstack([positions[:1], positions[si] + frac[:, None] * seg[si]])
    return not world.obstacle_hit(pts, clearance=CHECK_CLEARANCE, ground_clearance=CHECK_CLEARANCE).any()


def plan_expert(world: World, start_position: np.ndarray, start_yaw: float, target_position: np.ndarray,
                rng: np.random.Generator, success_radius: float = 10.0, spacing: float = 1.0,
                attempts: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Collision-free expert flight from the start pose to a stop point within
    success_radius of the target. Returns positions (T,3) and orientations (T,4)."""
    start = np.asarray(start_position, float).reshape(3)
    target = np.asarray(target_position, float).reshape(3)
    if world.obstacle_hit(start[None], clearance=0.0, ground_clearance=0.0)[0]:
        raise ExpertPlanningError("start position is inside an obstacle or the ground")
    start_alt, tgt_top = -start[2], max(_top_alt(world, target[:2]), -target[2])
    rel = target[:2] - start[:2]
    down_like = np.linalg.norm(rel) <= start_alt - tgt_top  # target in the down camera's cone
    first_vertical = down_like or rng.random() < 0.35
    for attempt in range(attempts):
        mode = ("vertical" if first_vertical else "glide") if attempt % 2 == 0 or attempt >= 6 else \
            ("glide" if first_vertical else "vertical")
        margin = MARGINS[min(attempt // 2, len(MARGINS) - 1)]
        prm = {"yaw_rate": np.deg2rad(rng.uniform(12, 22)), "lookahead": rng.uniform(3, 5),
               "glide": rng.uniform(0.18, 0.5), "k_dec": rng.uniform(0.55, 0.7), "decel_start": rng.uniform(2.5, 3.5),
               "lat_gain": rng.uniform(0.12, 0.25), "v_desc": rng.uniform(0.85, 0.98), "climb_first": attempt >= 6}
        # stop point: towards the start side of the target, a few metres above its top
        phi = np.arctan2(-rel[1], -rel[0]) + float(np.clip(rng.normal(0, 0.5), -1.2, 1.2))
        hd = rng.uniform(3, 7) if mode == "glide" else rng.uniform(0.5, 4)
        up = rng.uniform(3, 6)
        for _ in range(20):  # keep the stop point well inside the success radius
            if np.hypot(hd, tgt_top + up + target[2]) <= 0.8 * success_radius:
                break
            hd, up = hd * 0.85, max(2.0, up * 0.85)
        stop = np.array([target[0] + hd * np.cos(phi), target[1] + hd * np.sin(phi), -(tgt_top + up)])
        alt_c = max(start_alt, -stop[2] + 2.0)
        if attempt >= 6:  # climb above everything around the flight
            lo, hi = np.minimum(start[:2], stop[:2]) - 20, np.maximum(start[:2], stop[:2]) + 20
            near = np.all((world.box_center[:, :2] >= lo) & (world.box_center[:, :2] <= hi), -1)
            tops = world.box_half[near, 2] - world.box_center[near, 2]
            alt_c = max(alt_c, (tops.max() if len(tops) else 0.0) + 4.0)
        alt_e = -stop[2] if mode == "glide" else min(alt_c, -stop[2] + rng.uniform(6, 25))
        end_xy = stop[:2].copy()
        if mode == "vertical":
            app = stop[:2] - start[:2]
            if np.linalg.norm(app) < 6.0:
                end_xy = start[:2].copy()  # already above the target area: descend from here
            else:
                perp = np.array([-app[1], app[0]]) / np.linalg.norm(app)
                end_xy = stop[:2] + perp * rng.uniform(-2.5, 2.5) + app / np.linalg.norm(app) * rng.uniform(-1, 0.5)
            column = np.linspace(np.append(end_xy, -alt_e), stop, 12)
            if world.obstacle_hit(column, clearance=margin / 2, ground_clearance=1.0).any():
                continue
        elif world.obstacle_hit(stop[None], clearance=margin / 2, ground_clearance=1.0)[0]:
            continue

        climb_from = alt_c if prm["climb_first"] else start_alt

        def alt_at(xy, r, _e=end_xy, _ae=alt_e, _g=prm["glide"], _ac=alt_c, _a0=climb_from):
            """Lowest altitude the drone can have near xy: its glide ends at the end point, and
            a start below cruise altitude climbs at 0.5 m per metre flown."""
            near_end = _ae + _g * np.maximum(np.linalg.norm(xy - _e, axis=-1) - r, 0)
            near_start = _a0 + 0.5 * np.maximum(np.linalg.norm(xy - start[:2], axis=-1) - r, 0)
            return np.minimum(np.minimum(_ac, near_end), near_start)

        lo = np.minimum(start[:2], end_xy) - 60
        hi = np.maximum(start[:2], end_xy) + 60
        grid = _Grid(world, lo, hi, 1.5, margin, alt_at)
        grid.clear_disc(start[:2], 1.5)
        grid.clear_disc(end_xy, 1.5)
        via = None
        dist = np.linalg.norm(end_xy - start[:2])
        if dist > 30 and rng.random() < 0.4:  # a pilot's detour: corridor deviations, realigns
            t = rng.uniform(0.3, 0.6)
            d = (end_xy - start[:2]) / dist
            via = start[:2] + t * (end_xy - start[:2]) + np.array([-d[1], d[0]]) * rng.choice([-1, 1]) * dist * rng.uniform(0.1, 0.25)
        route = grid.route(start[:2].copy(), end_xy, via)
        if route is None:
            continue
        pos = _rollout(start, start_yaw, route, alt_c, alt_e, stop, mode, prm, spacing)
        if pos is None or np.linalg.norm(pos[-1] - target) > success_radius or not _collision_free(world, pos):
            continue
        yaws = np.concatenate([[float(start_yaw)], segment_yaws(np.diff(pos, axis=0), start_yaw)])
        return pos, yaw_to_quat(yaws)
    raise ExpertPlanningError(f"no collision-free expert flight after {attempts} attempts "
                              f"(start {start.round(1).tolist()}, target {target.round(1).tolist()})")
