"""Procedural world: a flat NED ground (z = 0, altitude = -z) with coloured ground regions,
and yawed boxes that are either obstacles (buildings, trees, containers) or objects (the
target and its distractors). Everything is plain arrays so that the renderer, the collision
test and the planner stay batched, and so that a world serialises exactly to JSON.

Box convention: centre c, half-size h in the box's own frame, yaw about NED z (down);
world point = c + Rz(yaw) @ local. Objects may consist of several boxes sharing one id.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..vocab import CITY_STREET, MATERIAL_PHRASES, NEAR_PHRASES, POND, QUAY, WATERSIDE

STYLES = ("city", "park", "waterfront", "industrial")
MATERIALS = ("grass", "road", "pavement", "water", "concrete", "dirt", "sand", "marking")
KIND_OBSTACLE, KIND_OBJECT = 0, 1
GROUND_CELL = 0.25  # metres per cell of the rasterised region map (render lookup)


@dataclass(frozen=True)
class ObjectCategory:
    """size: (length along the object's x, width, height) in metres; parts: boxes as
    (x0, x1, y0, y1, z0, z1, role), x/y in fractions of length/width about the centre,
    z in fractions of the height from the ground; role 'body' takes the named colour."""

    size: tuple[float, float, float]
    parts: tuple[tuple[float, float, float, float, float, float, str], ...]
    grounds: tuple[str, ...]  # materials it is normally placed on


_WHEELS = ((0.22, 0.4, -0.5, 0.5, 0.0, 0.3, "dark"), (-0.4, -0.22, -0.5, 0.5, 0.0, 0.3, "dark"))
_LAND = ("road", "pavement", "concrete", "grass", "dirt", "sand")
_STREET = ("road", "pavement", "concrete")
_SOFT = ("grass", "dirt", "sand", "pavement")


def _quadruped(head_lo: float) -> tuple:
    return ((-0.45, 0.22, -0.5, 0.5, 0.45, 0.85, "body"), (0.22, 0.5, -0.35, 0.35, head_lo, 1.0, "body"),
            (-0.42, -0.25, -0.45, 0.45, 0.0, 0.45, "body"), (0.05, 0.2, -0.45, 0.45, 0.0, 0.45, "body"))


# Real-world sizes; several parts per category so the shapes are recognisable from above.
OBJECT_CATEGORIES: dict[str, ObjectCategory] = {
    "car": ObjectCategory((4.5, 1.8, 1.5), ((-0.5, 0.5, -0.5, 0.5, 0.15, 0.55, "body"),
                          (-0.28, 0.22, -0.44, 0.44, 0.55, 1.0, "body")) + _WHEELS, _STREET),
    "truck": ObjectCategory((8.0, 2.5, 3.2), ((-0.5, 0.26, -0.5, 0.5, 0.12, 1.0, "body"),
                            (0.3, 0.5, -0.48, 0.48, 0.1, 0.8, "body"), (-0.5, 0.5, -0.4, 0.4, 0.0, 0.12, "dark")), _STREET),
    "bus": ObjectCategory((12.0, 2.55, 3.2), ((-0.5, 0.5, -0.5, 0.5, 0.1, 1.0, "body"),
                          (-0.48, 0.48, -0.51, 0.51, 0.55, 0.8, "glass")) + _WHEELS, ("road", "concrete")),
    "van": ObjectCategory((5.2, 2.0, 2.2), ((-0.5, 0.5, -0.5, 0.5, 0.12, 1.0, "body"),
                          (0.42, 0.5, -0.45, 0.45, 0.55, 0.9, "glass")) + _WHEELS, _STREET),
    "motorcycle": ObjectCategory((2.1, 0.8, 1.2), ((-0.4, 0.4, -0.3, 0.3, 0.3, 0.75, "body"),
                                 (-0.5, -0.2, -0.12, 0.12, 0.0, 0.5, "dark"), (0.2, 0.5, -0.12, 0.12, 0.0, 0.5, "dark"),
                                 (0.25, 0.35, -0.5, 0.5, 0.75, 1.0, "metal")), _STREET),
    "bicycle": ObjectCategory((1.8, 0.6, 1.1), ((-0.35, 0.35, -0.15, 0.15, 0.4, 0.75, "body"),
                              (-0.5, -0.12, -0.06, 0.06, 0.0, 0.62, "dark"), (0.12, 0.5, -0.06, 0.06, 0.0, 0.62, "dark"),
                              (0.3, 0.38, -0.5, 0.5, 0.85, 1.0, "metal")), _STREET + ("dirt",)),
    "person": ObjectCategory((0.5, 0.5, 1.75), ((-0.3, 0.3, -0.45, 0.45, 0.0, 0.47, "dark"),
                             (-0.5, 0.5, -0.5, 0.5, 0.47, 0.86, "body"), (-0.25, 0.25, -0.3, 0.3, 0.87, 1.0, "skin")), _LAND),
    "dog": ObjectCategory((0.9, 0.3, 0.6), _quadruped(0.6), _LAND),
    "horse": ObjectCategory((2.4, 0.7, 1.7), _quadruped(0.7), ("grass", "dirt", "sand")),
    "cow": ObjectCategory((2.3, 0.8, 1.5), _quadruped(0.5), ("grass", "dirt")),
    "table": ObjectCategory((1.6, 0.9, 0.75), ((-0.5, 0.5, -0.5, 0.5, 0.88, 1.0, "body"),
                            (-0.45, -0.35, -0.45, 0.45, 0.0, 0.88, "body"), (0.35, 0.45, -0.45, 0.45, 0.0, 0.88, "body")), _SOFT),
    "umbrella table": ObjectCategory((2.5, 2.5, 2.4), ((-0.5, 0.5, -0.5, 0.5, 0.86, 1.0, "body"),
                                     (-0.03, 0.03, -0.03, 0.03, 0.3, 0.86, "metal"), (-0.3, 0.3, -0.3, 0.3, 0.0, 0.31, "white")),
                                     _SOFT + ("concrete",)),
    "bench": ObjectCategory((1.8, 0.6, 0.85), ((-0.5, 0.5, -0.5, 0.3, 0.45, 0.56, "body"),
                            (-0.5, 0.5, 0.3, 0.5, 0.45, 1.0, "body"), (-0.45, -0.35, -0.5, 0.5, 0.0, 0.45, "dark"),
                            (0.35, 0.45, -0.5, 0.5, 0.0, 0.45, "dark")), _SOFT),
    "tent": ObjectCategory((3.0, 3.0, 2.0), ((-0.5, 0.5, -0.5, 0.5, 0.0, 0.7, "body"),
                           (-0.5, 0.5, -0.3, 0.3, 0.7, 1.0, "body")), ("grass", "dirt", "sand")),
    "boat": ObjectCategory((6.0, 2.2, 1.6), ((-0.5, 0.5, -0.5, 0.5, 0.0, 0.5, "body"),
                           (-0.3, 0.15, -0.35, 0.35, 0.5, 1.0, "white")), ("water",)),
    "container": ObjectCategory((12.2, 2.44, 2.59), ((-0.5, 0.5, -0.5, 0.5, 0.0, 1.0, "body"),), ("concrete", "pavement", "road")),
    "forklift": ObjectCategory((2.6, 1.2, 2.1), ((-0.5, 0.2, -0.5, 0.5, 0.1, 0.5, "body"),
                               (0.32, 0.42, -0.4, 0.4, 0.0, 1.0, "dark"), (-0.35, 0.15, -0.45, 0.45, 0.92, 1.0, "dark")),
                               ("concrete", "pavement")),
    "tractor": ObjectCategory((3.6, 1.9, 2.7), ((-0.1, 0.5, -0.35, 0.35, 0.25, 0.6, "body"),
                              (-0.5, -0.05, -0.4, 0.4, 0.3, 1.0, "body"), (-0.45, -0.1, -0.5, 0.5, 0.0, 0.55, "dark")),
                              ("grass", "dirt", "road")),
}

# Named object colours; the scene palettes (layout.py) stay muted so these stand out.
COLOURS: dict[str, tuple[int, int, int]] = {
    "white": (236, 236, 236), "red": (200, 30, 30), "blue": (35, 75, 205), "green": (40, 160, 55),
    "yellow": (240, 205, 30), "black": (25, 25, 28), "orange": (245, 125, 20), "grey": (128, 128, 128),
    "brown": (120, 75, 40), "purple": (125, 50, 165), "pink": (240, 125, 175),
}
_ROLE_COLOURS = {"dark": (38, 38, 42), "glass": (70, 95, 120), "skin": (225, 185, 150),
                 "white": (236, 236, 236), "metal": (150, 152, 158)}



def _rot_local(d: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """World offsets d (...,B,3) into box-local frames (yaw (B,))."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2]], -1)


@dataclass(eq=False)
class World:
    style: str
    extent: float  # the layout covers [-extent, extent]^2 (metres, x north, y east)
    background_material: int  # index into MATERIALS of the ground outside every region
    background_colour: np.ndarray  # (3,) uint8
    region_rect: np.ndarray  # (R,4) xmin, ymin, xmax, ymax; later regions paint over earlier
    region_colour: np.ndarray  # (R,3) uint8
    region_material: np.ndarray  # (R,) int8 index into MATERIALS
    box_center: np.ndarray  # (N,3) NED metres
    box_half: np.ndarray  # (N,3) half-sizes in the box frame
    box_yaw: np.ndarray  # (N,)
    box_colour: np.ndarray  # (N,3) uint8
    box_id: np.ndarray  # (N,) int32, > 0, shared by the parts of one obstacle or object
    box_kind: np.ndarray  # (N,) int8, KIND_OBSTACLE or KIND_OBJECT
    box_category: list[str]  # obstacle type ('building', 'tree', ...) or object category
    box_colour_name: list[str]  # COLOURS key for objects, '' for obstacles
    texture_seed: int = 0
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    # ---------------------------------------------------------------- objects
    @property
    def num_boxes(self) -> int:
        return int(len(self.box_id))

    def next_id(self) -> int:
        return int(self.box_id.max()) + 1 if len(self.box_id) else 1

    def object_ids(self) -> list[int]:
        return sorted({int(i) for i, k in zip(self.box_id, self.box_kind) if k == KIND_OBJECT})

    def _parts(self, object_id: int) -> np.ndarray:
        sel = np.flatnonzero(self.box_id == object_id)
        if not len(sel):
            raise KeyError(f"no object with id {object_id}")
        return sel

    def object_bounds(self, object_id: int) -> tuple[np.ndarray, np.ndarray]:
        """World axis-aligned bounds (lo (3,), hi (3,)) over the parts of one id."""
        sel = self._parts(object_id)
        c, h, yaw = self.box_center[sel], self.box_half[sel], self.box_yaw[sel]
        ext = np.stack([np.abs(np.cos(yaw)) * h[:, 0] + np.abs(np.sin(yaw)) * h[:, 1],
                        np.abs(np.sin(yaw)) * h[:, 0] + np.abs(np.cos(yaw)) * h[:, 1], h[:, 2]], -1)
        return (c - ext).min(0), (c + ext).max(0)

    def object_center(self, object_id: int) -> np.ndarray:
        """Centre of the object's bounding box, the metric target position."""
        lo, hi = self.object_bounds(object_id)
        return (lo + hi) / 2

    def object_info(self, object_id: int) -> dict[str, Any]:
        sel = self._parts(object_id)
        i = int(sel[0])
        return {"id": int(object_id), "category": self.box_category[i], "colour_name": self.box_colour_name[i],
                "kind": int(self.box_kind[i]), "center": self.object_center(object_id), "yaw": float(self.box_yaw[i])}

    # ----------------------------------------------------------------- ground
    def ground_map(self) -> tuple[np.ndarray, float]:
        """Region index + 1 per GROUND_CELL cell over the extent (0 = background), cached;
        derived from the regions only, so a deserialised world gets the same map."""
        if "ground_map" not in self._cache:
            n = int(np.ceil(2 * self.extent / GROUND_CELL))
            gm = np.zeros((n, n), np.uint16)
            lo = -self.extent
            for r, (x0, y0, x1, y1) in enumerate(self.region_rect):
                i0, i1 = np.clip(np.rint((np.array([x0, x1]) - lo) / GROUND_CELL).astype(int), 0, n)
                j0, j1 = np.clip(np.rint((np.array([y0, y1]) - lo) / GROUND_CELL).astype(int), 0, n)
                gm[i0:i1, j0:j1] = r + 1
            self._cache["ground_map"] = (gm, lo)
        return self._cache["ground_map"]

    def ground_region(self, xy: np.ndarray) -> np.ndarray:
        """Region index + 1 under world points xy (...,2); 0 = background or outside."""
        gm, lo = self.ground_map()
        n = gm.shape[0]
        ij = np.floor((np.asarray(xy, float) - lo) / GROUND_CELL).astype(np.int64)
        ok = np.all((ij >= 0) & (ij < n), -1)
        ij = np.where(ok[..., None], ij, 0)
        reg = np.where(ok, gm[ij[..., 0], ij[..., 1]], 0)
        # outside the raster only regions reaching beyond the extent count (e.g. open water)
        outer = np.flatnonzero(np.any(np.abs(self.region_rect) > self.extent, -1))
        if len(outer) and not ok.all():
            xy = np.asarray(xy, float)
            for r in outer:
                x0, y0, x1, y1 = self.region_rect[r]
                inside = ~ok & (xy[..., 0] >= x0) & (xy[..., 0] < x1) & (xy[..., 1] >= y0) & (xy[..., 1] < y1)
                reg = np.where(inside, r + 1, reg)
        return reg

    def ground_material(self, xy: np.ndarray) -> np.ndarray:
        """MATERIALS index under world points xy (...,2)."""
        mats = np.concatenate([[self.background_material], self.region_material]).astype(np.int64)
        return mats[self.ground_region(xy)]

    def landmark_near(self, xy: np.ndarray, radius: float = 10.0) -> str:
        """Short phrase describing the surroundings of ground point xy, for instructions."""
        xy = np.asarray(xy, float)[:2]
        mat = MATERIALS[int(self.ground_material(xy))]
        if mat == "water":
            return MATERIAL_PHRASES["water"]
        ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        ring = xy + np.stack([np.cos(ang), np.sin(ang)], -1)[None] * np.array([4.0, 8.0, 12.0])[:, None, None]
        if np.any(self.ground_material(ring.reshape(-1, 2)) == MATERIALS.index("water")):
            return POND if self.style == "park" else WATERSIDE
        obs = np.flatnonzero(self.box_kind == KIND_OBSTACLE)
        if len(obs) and mat in ("concrete", "pavement", "dirt", "sand", "grass"):
            loc = _rot_local(np.concatenate([xy, [0.0]])[None] - self.box_center[obs], self.box_yaw[obs])
            gap = np.linalg.norm(np.maximum(np.abs(loc[:, :2]) - self.box_half[obs, :2], 0), axis=-1)
            k = int(np.argmin(gap))
            phrase = NEAR_PHRASES.get(self.box_category[obs[k]])
            if gap[k] < radius and phrase and not (mat == "grass" and self.box_category[obs[k]] == "tree"):
                return phrase
        if mat in ("road", "marking") and self.style == "city":
            return CITY_STREET
        if mat in ("pavement", "concrete") and self.style == "waterfront":
            return QUAY
        return MATERIAL_PHRASES[mat]

    # -------------------------------------------------------------- collision
    def obstacle_hit(self, points: np.ndarray, clearance: float = 0.0, ground_clearance: float = 0.0,
                     include_objects: bool = True) -> np.ndarray:
        """bool (N,): point inside a box inflated by `clearance`, or at/below the ground
        (z >= -ground_clearance). Objects count as obstacles unless include_objects=False."""
        p = np.asarray(points, float).reshape(-1, 3)
        hit = p[:, 2] >= -ground_clearance
        sel = np.arange(self.num_boxes) if include_objects else np.flatnonzero(self.box_kind == KIND_OBSTACLE)
        if not len(sel) or not len(p):
            return hit
        c, h = self.box_center[sel], self.box_half[sel] + clearance
        # cull boxes whose bounding sphere misses the points' bounding box
        r = np.linalg.norm(h, axis=-1)
        near = np.all((c + r[:, None] >= p.min(0)) & (c - r[:, None] <= p.max(0)), -1)
        sel, c, h = sel[near], c[near], h[near]
        step = max(1, 2_000_000 // max(len(sel), 1))  # bound the (N,B,3) temporaries
        for a in range(0, len(p), step):
            loc = _rot_local(p[a:a + step, None, :] - c[None], self.box_yaw[sel])
            hit[a:a + step] |= np.any(np.all(np.abs(loc) <= h[None], -1), -1)
        return hit

    def boxes_at(self, point: np.ndarray, clearance: float = 0.0) -> np.ndarray:
        """Indices of the boxes (inflated by `clearance`) that contain one world point (3,)."""
        p = np.asarray(point, float).reshape(3)
        if not self.num_boxes:
            return np.zeros(0, np.int64)
        loc = _rot_local(p[None, :] - self.box_center, self.box_yaw)
        return np.flatnonzero(np.all(np.abs(loc) <= self.box_half + clearance, -1))

    # ---------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable; floats go through Python's repr so the round trip is exact."""
        return {"style": self.style, "extent": float(self.extent), "texture_seed": int(self.texture_seed),
                "background_material": MATERIALS[self.background_material],
                "background_colour": self.background_colour.tolist(),
                "region_rect": self.region_rect.tolist(), "region_colour": self.region_colour.tolist(),
                "region_material": [MATERIALS[m] for m in self.region_material],
                "box_center": self.box_center.tolist(), "box_half": self.box_half.tolist(),
                "box_yaw": self.box_yaw.tolist(), "box_colour": self.box_colour.tolist(),
                "box_id": self.box_id.tolist(), "box_kind": self.box_kind.tolist(),
                "box_category": list(self.box_category), "box_colour_name": list(self.box_colour_name)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "World":
        f = lambda k, dt, shape: np.asarray(d[k], dt).reshape(shape)  # noqa: E731
        return cls(style=d["style"], extent=float(d["extent"]), texture_seed=int(d["texture_seed"]),
                   background_material=MATERIALS.index(d["background_material"]),
                   background_colour=f("background_colour", np.uint8, (3,)),
                   region_rect=f("region_rect", np.float64, (-1, 4)), region_colour=f("region_colour", np.uint8, (-1, 3)),
                   region_material=np.asarray([MATERIALS.index(m) for m in d["region_material"]], np.int8),
                   box_center=f("box_center", np.float64, (-1, 3)), box_half=f("box_half", np.float64, (-1, 3)),
                   box_yaw=f("box_yaw", np.float64, (-1,)), box_colour=f("box_colour", np.uint8, (-1, 3)),
                   box_id=f("box_id", np.int32, (-1,)), box_kind=f("box_kind", np.int8, (-1,)),
                   box_category=list(d["box_category"]), box_colour_name=list(d["box_colour_name"]))


def empty_world(style: str = "city", extent: float = 150.0, background: str = "grass",
                background_colour: tuple[int, int, int] = (90, 130, 70), texture_seed: int = 0) -> World:
    """A world with a plain ground and no boxes (tests and hand-made scenes)."""
    if style not in STYLES:
        raise ValueError(f"unknown style {style!r}; expected one of {STYLES}")
    return World(style=style, extent=float(extent), background_material=MATERIALS.index(background),
                 background_colour=np.asarray(background_colour, np.uint8), region_rect=np.zeros((0, 4)),
                 region_colour=np.zeros((0, 3), np.uint8), region_material=np.zeros(0, np.int8),
                 box_center=np.zeros((0, 3)), box_half=np.zeros((0, 3)), box_yaw=np.zeros(0),
                 box_colour=np.zeros((0, 3), np.uint8), box_id=np.zeros(0, np.int32), box_kind=np.zeros(0, np.int8),
                 box_category=[], box_colour_name=[], texture_seed=int(texture_seed))


def add_region(world: World, rect: tuple[float, float, float, float], material: str,
               colour: tuple[int, int, int]) -> None:
    """Paint a ground rectangle (xmin, ymin, xmax, ymax) over the existing ones."""
    world.region_rect = np.vstack([world.region_rect, np.asarray(rect, float)[None]])
    world.region_colour = np.vstack([world.region_colour, np.asarray(colour, np.uint8)[None]])
    world.region_material = np.append(world.region_material, np.int8(MATERIALS.index(material)))
    world._cache.pop("ground_map", None)


def add_boxes(world: World, centers: np.ndarray, halves: np.ndarray, yaws: np.ndarray, colours: np.ndarray,
              kind: int, category: str, colour_name: str = "", box_id: int | None = None) -> int:
    """Append boxes sharing one id (a new one unless given); returns the id."""
    centers = np.asarray(centers, float).reshape(-1, 3)
    n = len(centers)
    oid = world.next_id() if box_id is None else int(box_id)
    world.box_center = np.vstack([world.box_center, centers])
    world.box_half = np.vstack([world.box_half, np.asarray(halves, float).reshape(n, 3)])
    world.box_yaw = np.concatenate([world.box_yaw, np.broadcast_to(np.asarray(yaws, float), (n,))])
    world.box_colour = np.vstack([world.box_colour, np.broadcast_to(np.asarray(colours, np.uint8).reshape(-1, 3), (n, 3))])
    world.box_id = np.concatenate([world.box_id, np.full(n, oid, np.int32)])
    world.box_kind = np.concatenate([world.box_kind, np.full(n, kind, np.int8)])
    world.box_category += [category] * n
    world.box_colour_name += [colour_name] * n
    return oid


def add_object(world: World, category: str, colour_name: str, position_xy: np.ndarray, yaw: float,
               rng: np.random.Generator | None = None, scale: float | None = None) -> int:
    """Place an object standing on the ground (boats float at z = 0); returns its id.

    rng draws a size jitter of +-8% (none without rng) so that instances differ a little.
    The target position is `world.object_center(id)`.
    """
    cat = OBJECT_CATEGORIES[category]
    if colour_name not in COLOURS:
        raise KeyError(f"unknown colour {colour_name!r}")
    s = float(scale) if scale is not None else (float(rng.uniform(0.92, 1.08)) if rng is not None else 1.0)
    size = np.asarray(cat.size) * s
    parts = np.asarray([p[:6] for p in cat.parts], float)
    lo, hi = parts[:, [0, 2, 4]] * size, parts[:, [1, 3, 5]] * size
    local_c, half = (lo + hi) / 2, (hi - lo) / 2
    c, sn = np.cos(yaw), np.sin(yaw)
    x, y = np.asarray(position_xy, float)[:2]
    centers = np.stack([x + c * local_c[:, 0] - sn * local_c[:, 1], y + sn * local_c[:, 0] + c * local_c[:, 1],
                        -local_c[:, 2]], -1)
    cols = np.asarray([COLOURS[colour_name] if p[6] == "body" else _ROLE_COLOURS[p[6]] for p in cat.parts], np.uint8)
    return add_boxes(world, centers, half, np.full(len(parts), float(yaw)), cols, KIND_OBJECT, category, colour_name)


def sample_object_position(world: World, category: str, rng: np.random.Generator, center: np.ndarray | None = None,
                           radius: float | None = None, margin: float = 1.5, tries: int = 400) -> np.ndarray | None:
    """A free ground point (2,) on a material the category stands on, clear of every box by
    `margin`, within `radius` of `center` if given (else over the extent); None if none found."""
    cat = OBJECT_CATEGORIES[category]
    mats = [MATERIALS.index(m) for m in cat.grounds]
    half = np.asarray(cat.size[:2]) / 2 + margin
    ctr = np.zeros(2) if center is None else np.asarray(center, float)[:2]
    rad = (world.extent - 5.0) if radius is None else float(radius)
    cand = ctr + rng.uniform(-rad, rad, size=(tries, 2))
    cand = cand[np.all(np.abs(cand) <= world.extent - 2.0, -1) & (np.linalg.norm(cand - ctr, axis=-1) <= rad)]
    # footprint corners and centre at mid-height of the object, all on a fitting material
    off = np.array([[0, 0], [1, 1], [1, -1], [-1, 1], [-1, -1]], float) * max(half)
    pts = cand[:, None, :] + off[None]
    ok = np.all(np.isin(world.ground_material(pts), mats), -1)
    pts3 = np.concatenate([pts, np.full(pts.shape[:2] + (1,), -min(cat.size[2] / 2, 1.0))], -1)
    free = ~world.obstacle_hit(pts3.reshape(-1, 3), clearance=margin).reshape(pts.shape[:2]).any(-1)
    good = np.flatnonzero(ok & free)
    return cand[good[0]].copy() if len(good) else None
