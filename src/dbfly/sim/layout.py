"""Procedural layouts of the four scene styles (city, park, waterfront, industrial).

Scene palettes are muted and partly jittered so that the saturated named object colours
(world.COLOURS) stand out, as targets do in the paper's Unreal scenes. Placement uses
rejection against the footprints already placed (cheap Python loops: a world is built once
per scene, never on a hot path).
"""
from __future__ import annotations

import numpy as np

from dbfly.sim.world import KIND_OBSTACLE, MATERIALS, STYLES, World, add_boxes, add_region, empty_world

GROUND = {"grass": (82, 128, 62), "road": (68, 68, 72), "pavement": (160, 156, 148), "water": (45, 90, 125),
          "concrete": (148, 146, 140), "dirt": (150, 128, 95), "sand": (205, 190, 145), "marking": (225, 225, 215)}
BUILDING = ((172, 166, 156), (192, 176, 150), (150, 92, 76), (112, 126, 142), (202, 200, 194), (122, 116, 110))
WAREHOUSE = ((186, 188, 190), (150, 165, 180), (196, 186, 160), (140, 150, 140))
CONTAINER = ((170, 55, 40), (40, 80, 150), (50, 120, 70), (200, 120, 40), (130, 130, 130), (120, 80, 50))
CANOPY = ((52, 100, 46), (66, 116, 52), (42, 86, 40), (78, 110, 50))


class _Builder:
    """Small placement helper: footprints already taken, jittered colours, typed boxes."""

    def __init__(self, world: World, rng: np.random.Generator):
        self.w, self.rng, self.taken = world, rng, []  # taken: (xmin, ymin, xmax, ymax)

    def colour(self, palette, jitter: int = 10) -> np.ndarray:
        base = np.asarray(palette[int(self.rng.integers(len(palette)))], int)
        return np.clip(base + self.rng.integers(-jitter, jitter + 1, 3), 0, 255).astype(np.uint8)

    def free(self, rect, pad: float = 1.0) -> bool:
        x0, y0, x1, y1 = rect
        e = self.w.extent
        if x0 < -e or y0 < -e or x1 > e or y1 > e:
            return False
        return not any(x0 - pad < b[2] and b[0] < x1 + pad and y0 - pad < b[3] and b[1] < y1 + pad for b in self.taken)

    def region(self, rect, material: str, colour=None) -> None:
        add_region(self.w, rect, material, GROUND[material] if colour is None else colour)

    def block(self, rect, height: float, colour, category: str, box_id: int | None = None, base: float = 0.0) -> int:
        """Axis-aligned box on a footprint rect from altitude base to base + height."""
        x0, y0, x1, y1 = rect
        self.taken.append(tuple(rect))
        c = [(x0 + x1) / 2, (y0 + y1) / 2, -(base + height / 2)]
        return add_boxes(self.w, c, [(x1 - x0) / 2, (y1 - y0) / 2, height / 2], 0.0, colour, KIND_OBSTACLE,
                         category, box_id=box_id)

    def building(self, rect, height: float, palette=BUILDING, category: str = "building") -> None:
        col = self.colour(palette)
        oid = self.block(rect, height, col, category)
        if category == "building" and self.rng.random() < 0.3:  # setback tower on top
            x0, y0, x1, y1 = rect
            f = self.rng.uniform(0.55, 0.8)
            cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) * f / 2, (y1 - y0) * f / 2
            self.block((cx - hx, cy - hy, cx + hx, cy + hy), self.rng.uniform(4, 12),
                       np.clip(col.astype(int) - 12, 0, 255).astype(np.uint8), category, oid, base=height)
            self.taken.pop()

    def tree(self, x: float, y: float, spacing: float = 1.0) -> bool:
        """Trunk plus one or two canopy boxes (a box stack with one id)."""
        r = self.rng.uniform(1.8, 3.5)
        if not self.free((x - r, y - r, x + r, y + r), spacing):
            return False
        trunk_h = self.rng.uniform(1.8, 3.5)
        canopy_h = self.rng.uniform(3.0, 6.0)
        oid = self.block((x - 0.3, y - 0.3, x + 0.3, y + 0.3), trunk_h, np.array([95, 70, 45], np.uint8), "tree")
        self.taken[-1] = (x - r, y - r, x + r, y + r)
        col = self.colour(CANOPY, 8)
        self.block((x - r, y - r, x + r, y + r), canopy_h, col, "tree", oid, base=trunk_h)
        self.taken.pop()
        if self.rng.random() < 0.5:
            r2 = r * self.rng.uniform(0.5, 0.7)
            self.block((x - r2, y - r2, x + r2, y + r2), canopy_h * 0.4, np.clip(col.astype(int) + 10, 0, 255).astype(np.uint8),
                       "tree", oid, base=trunk_h + canopy_h)
            self.taken.pop()
        return True

    def trees_in(self, rect, n: int, spacing: float = 1.0, avoid_water: bool = True) -> None:
        x0, y0, x1, y1 = rect
        for _ in range(4 * n):
            if n <= 0:
                break
            x, y = self.rng.uniform(x0, x1), self.rng.uniform(y0, y1)
            if avoid_water and self.w.ground_material(np.array([x, y])) in (MATERIALS.index("water"), MATERIALS.index("road")):
                continue
            n -= self.tree(x, y, spacing)

    def dashes(self, along_x: bool, c: float, lo: float, hi: float, skip: list[float], skip_w: float,
               dash: float = 3.0, gap: float = 3.0, width: float = 0.3) -> None:
        """Dashed centre line of a road at cross-coordinate c, except inside intersections."""
        for s in np.arange(lo, hi - dash, dash + gap):
            if any(abs(s + dash / 2 - k) < skip_w for k in skip):
                continue
            r = (s, c - width / 2, s + dash, c + width / 2) if along_x else (c - width / 2, s, c + width / 2, s + dash)
            self.region(r, "marking")


def _city(b: _Builder, e: float) -> None:
    rng = b.rng
    pitch, road_w = rng.uniform(55, 75), rng.uniform(10, 14)
    xs = np.arange(-e + rng.uniform(0, pitch), e, pitch)  # roads along y at these x
    ys = np.arange(-e + rng.uniform(0, pitch), e, pitch)  # roads along x at these y
    for x in xs:
        b.region((x - road_w / 2, -e, x + road_w / 2, e), "road")
    for y in ys:
        b.region((-e, y - road_w / 2, e, y + road_w / 2), "road")
    for x in xs:
        b.dashes(False, x, -e, e, list(ys), road_w / 2 + 2)
    for y in ys:
        b.dashes(True, y, -e, e, list(xs), road_w / 2 + 2)
    bx = np.concatenate([[-e - road_w / 2], xs, [e + road_w / 2]])
    by = np.concatenate([[-e - road_w / 2], ys, [e + road_w / 2]])
    for i in range(len(bx) - 1):
        for j in range(len(by) - 1):
            x0, x1 = bx[i] + road_w / 2 + 3, bx[i + 1] - road_w / 2 - 3  # 3 m sidewalk
            y0, y1 = by[j] + road_w / 2 + 3, by[j + 1] - road_w / 2 - 3
            if x1 - x0 < 8 or y1 - y0 < 8:
                continue
            u = rng.random()
            if u < 0.16:  # plaza
                b.region((x0, y0, x1, y1), "grass")
                b.trees_in((x0 + 3, y0 + 3, x1 - 3, y1 - 3), int(rng.integers(3, 9)), avoid_water=False)
            elif u < 0.32:  # parking lot with stall lines
                b.region((x0, y0, x1, y1), "road", (82, 82, 86))
                for s in np.arange(x0 + 2, x1 - 2, 2.7):
                    b.region((s, y0 + 2, s + 0.15, y0 + 7), "marking")
            else:
                nx, ny = int(rng.integers(1, 3 if x1 - x0 < 30 else 4)), int(rng.integers(1, 3))
                ex, ey = np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1)
                for a in range(nx):
                    for c in range(ny):
                        m = rng.uniform(1.0, 3.0)
                        rect = (ex[a] + m, ey[c] + m, ex[a + 1] - m, ey[c + 1] - m)
                        if rect[2] - rect[0] > 5 and rect[3] - rect[1] > 5:
                            b.building(rect, 8 + 35 * rng.beta(1.5, 3.0))


def _park(b: _Builder, e: float) -> None:
    rng = b.rng
    for _ in range(int(rng.integers(1, 3))):  # ponds with a sand rim
        sx, sy = rng.uniform(25, 60, 2)
        cx, cy = rng.uniform(-e + 40, e - 40, 2)
        b.region((cx - sx / 2 - 2.5, cy - sy / 2 - 2.5, cx + sx / 2 + 2.5, cy + sy / 2 + 2.5), "sand")
        b.region((cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2), "water")
        b.taken.append((cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2))
    for _ in range(int(rng.integers(3, 6))):  # paths
        w, c = rng.uniform(3, 5), rng.uniform(-e + 10, e - 10)
        lo, hi = sorted(rng.uniform(-e, e, 2))
        lo, hi = (-e, e) if rng.random() < 0.5 else (lo, max(hi, lo + 60))
        mat = "dirt" if rng.random() < 0.6 else "pavement"
        b.region((lo, c - w / 2, hi, c + w / 2) if rng.random() < 0.5 else (c - w / 2, lo, c + w / 2, hi), mat)
    for _ in range(int(rng.integers(1, 4))):  # kiosks / pavilions
        for _ in range(20):
            cx, cy = rng.uniform(-e + 20, e - 20, 2)
            sx, sy = rng.uniform(4, 10, 2)
            rect = (cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2)
            if b.free(rect, 4):
                b.region((rect[0] - 3, rect[1] - 3, rect[2] + 3, rect[3] + 3), "pavement")
                b.building(rect, rng.uniform(3, 6), BUILDING, "kiosk")
                break
    for _ in range(int(rng.integers(8, 15))):  # tree clusters, open lawns between them
        cx, cy = rng.uniform(-e + 10, e - 10, 2)
        s = rng.uniform(6, 14)
        b.trees_in((cx - s, cy - s, cx + s, cy + s), int(rng.integers(4, 12)), spacing=0.5)
    b.trees_in((-e + 5, -e + 5, e - 5, e - 5), 20)


def _waterfront(b: _Builder, e: float) -> None:
    rng = b.rng
    axis, sign = int(rng.integers(2)), float(rng.choice([-1.0, 1.0]))
    wl, quay = rng.uniform(-30, 30), rng.uniform(15, 25)

    def rect(u0, u1, v0, v1):  # (u along the water normal, v along the shore) -> world rect
        u0, u1 = sorted((sign * u0, sign * u1))
        return (u0, v0, u1, v1) if axis == 0 else (v0, u0, v1, u1)

    b.region(rect(wl, 3 * e, -3 * e, 3 * e), "water")
    b.region(rect(wl - quay, wl, -3 * e, 3 * e), "concrete")
    for _ in range(int(rng.integers(1, 4))):  # piers
        v, w, ln = rng.uniform(-e + 20, e - 20), rng.uniform(6, 10), rng.uniform(25, 50)
        b.region(rect(wl - 1, wl + ln, v - w / 2, v + w / 2), "pavement")
    road_w = rng.uniform(9, 12)
    b.region(rect(wl - quay - road_w, wl - quay, -3 * e, 3 * e), "road")
    c = sign * (wl - quay - road_w / 2)
    b.dashes(axis == 1, c, -e, e, [], 0)
    land = wl - quay - road_w - 4  # buildings and trees behind the road
    for k in range(int(rng.integers(4, 11))):
        for _ in range(30):
            v = rng.uniform(-e + 15, e - 15)
            du, dv = rng.uniform(12, 30), rng.uniform(12, 30)
            u0 = land - rng.uniform(0, 40) - du
            r = rect(u0, u0 + du, v - dv / 2, v + dv / 2)
            if b.free(r, 6):
                b.building(r, 6 + 28 * rng.beta(1.5, 3.0))
                break
    for _ in range(int(rng.integers(1, 4))):  # sheds on the quay
        for _ in range(20):
            v, dv = rng.uniform(-e + 15, e - 15), rng.uniform(8, 20)
            r = rect(wl - quay + 1, wl - quay + rng.uniform(6, 10), v - dv / 2, v + dv / 2)
            if b.free(r, 8):
                b.building(r, rng.uniform(4, 7), WAREHOUSE, "shed")
                break
    b.trees_in(rect(land - 60, land, -e + 5, e - 5), int(rng.integers(8, 20)))


def _industrial(b: _Builder, e: float) -> None:
    rng = b.rng
    xs, ys = rng.uniform(-e + 30, e - 30, int(rng.integers(1, 3))), rng.uniform(-e + 30, e - 30, int(rng.integers(1, 3)))
    for x in xs:
        b.region((x - 5, -e, x + 5, e), "road")
    for y in ys:
        b.region((-e, y - 5, e, y + 5), "road")
    for x in xs:
        b.dashes(False, x, -e, e, list(ys), 7)
    for y in ys:
        b.dashes(True, y, -e, e, list(xs), 7)
    roads = [(x - 7, -e, x + 7, e) for x in xs] + [(-e, y - 7, e, y + 7) for y in ys]
    b.taken += roads
    for _ in range(int(rng.integers(2, 5))):  # gravel patches
        cx, cy = rng.uniform(-e, e, 2)
        sx, sy = rng.uniform(15, 40, 2)
        b.region((cx - sx, cy - sy, cx + sx, cy + sy), "dirt", (128, 120, 105))
    for _ in range(int(rng.integers(3, 8))):  # warehouses, with a lower annex sometimes
        for _ in range(30):
            cx, cy = rng.uniform(-e + 30, e - 30, 2)
            sx, sy = rng.uniform(30, 60), rng.uniform(18, 35)
            if rng.random() < 0.5:
                sx, sy = sy, sx
            r = (cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2)
            if b.free(r, 10):
                b.building(r, rng.uniform(8, 14), WAREHOUSE, "warehouse")
                break
    for _ in range(int(rng.integers(2, 5))):  # container yards: rows of stacks
        along_x = rng.random() < 0.5
        nrow, ncol = int(rng.integers(2, 6)), int(rng.integers(3, 9))
        L, W, H = 12.2, 2.44, 2.59
        sx = ncol * (L + 0.4) if along_x else nrow * (W * 2 + 4)
        sy = nrow * (W * 2 + 4) if along_x else ncol * (L + 0.4)
        for _ in range(20):
            x0, y0 = rng.uniform(-e + 5, e - 5 - sx), rng.uniform(-e + 5, e - 5 - sy)
            if not b.free((x0, y0, x0 + sx, y0 + sy), 4):
                continue
            for r in range(nrow):
                for c in range(ncol):
                    for lane in range(2):  # two containers side by side per row
                        a = c * (L + 0.4)
                        bb = r * (2 * W + 4) + lane * (W + 0.1)
                        rect = (x0 + a, y0 + bb, x0 + a + L, y0 + bb + W) if along_x else (x0 + bb, y0 + a, x0 + bb + W, y0 + a + L)
                        oid = None
                        for k in range(int(rng.integers(1, 4))):
                            oid = b.block(rect, H, b.colour(CONTAINER, 12), "container", oid, base=k * H)
            break
    for _ in range(int(rng.integers(0, 4))):  # tanks
        cx, cy, s = *rng.uniform(-e + 20, e - 20, 2), rng.uniform(3, 5)
        r = (cx - s, cy - s, cx + s, cy + s)
        if b.free(r, 4):
            b.building(r, rng.uniform(8, 16), ((200, 200, 196), (170, 175, 180)), "tank")
    b.trees_in((-e + 5, -e + 5, e - 5, e - 5), int(rng.integers(3, 10)))


_BACKGROUND = {"city": "pavement", "park": "grass", "waterfront": "grass", "industrial": "concrete"}
_BUILD = {"city": _city, "park": _park, "waterfront": _waterfront, "industrial": _industrial}


def make_world(style: str, rng: np.random.Generator, extent: float = 150.0) -> World:
    """The procedural layout of one style: its ground regions, obstacles and landmarks."""
    if style not in STYLES:
        raise ValueError(f"unknown style {style!r}; expected one of {STYLES}")
    bg = _BACKGROUND[style]
    w = empty_world(style, extent, bg, GROUND[bg], texture_seed=int(rng.integers(2**31)))
    _BUILD[style](_Builder(w, rng), float(extent))
    return w
