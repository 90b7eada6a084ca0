"""Pure-numpy deterministic renderer of a procedural World (the CPU stand-in for AirSim).

Camera model (shared with render_gl.py): pinhole, square image, 90 deg horizontal FOV by
default, pixel (row v, column u) covers [u, u+1) x [v, v+1) with its centre at +0.5.
Camera axes (right, down, optical) in the body frame FRD:
  front: (y, z, x)  looking forward;   down: (y, -x, z)  looking down, image up = forward.
Depth is the distance along the optical axis (AirSim's DepthPlanar), inf for sky.

Algorithm, batched over pixel/box pairs (a fixed number of numpy calls per image, whatever
the box count): cull boxes by bounding sphere against the frustum; for each remaining box
take the screen rectangle bounding its corners (clipped against the near plane, so boxes
crossing it stay exact and conservative); every pixel of every rectangle becomes one
(pixel, box) pair, tested by a ray-slab intersection in the box frame; the nearest hit per
pixel wins (np.minimum.at). Ground is an analytic ray-plane hit plus a lookup in the
world's rasterised region map with procedural texture.

Small far objects: a box whose projected rectangle is under SPLAT_PX pixels wide or high
is also splatted to the pixel containing its projected centre (depth of its centre), so a
car 80 m away (about 3.6 x 1.2 px at 128 px) always covers at least one pixel while in view
and unoccluded. This is the documented conservative-footprint rule.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbfly.geometry import quat_to_matrix
from dbfly.sim.world import MATERIALS, World

CAMERAS = ("front", "down")
HFOV = np.pi / 2
NEAR, FAR = 0.05, 1500.0
SPLAT_PX = 2.0
SKY_ID, GROUND_ID = -1, 0
# camera axes (right, down, optical) as columns, in body FRD coordinates
_BODY_FROM_CAM = {"front": np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]]),
                  "down": np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])}
_SUN = np.array([-0.45, 0.35, -0.82]) / np.linalg.norm([-0.45, 0.35, -0.82])  # towards the sun (up)
_AMBIENT, _DIFFUSE = 0.5, 0.5
SKY_HORIZON = np.array([205.0, 218.0, 232.0])
SKY_ZENITH = np.array([92.0, 138.0, 205.0])
FOG_DISTANCE = 450.0
# texture amplitude (fine 0.5 m speckle, coarse 4 m patches) per MATERIALS entry
_TEX_FINE = np.array([0.10, 0.05, 0.04, 0.03, 0.05, 0.10, 0.07, 0.02], np.float32)
_TEX_COARSE = np.array([0.14, 0.05, 0.05, 0.06, 0.07, 0.10, 0.08, 0.0], np.float32)
_W, _PAV, _CON = MATERIALS.index("water"), MATERIALS.index("pavement"), MATERIALS.index("concrete")
_EDGES = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7], [0, 4], [1, 5], [2, 6], [3, 7]])
_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


@dataclass
class RenderOutput:
    rgb: np.ndarray  # (H,W,3) uint8
    object_id: np.ndarray  # (H,W) int32: box id (> 0), 0 ground, -1 sky
    depth: np.ndarray  # (H,W) float32 metres along the optical axis, inf for sky


def focal_px(size: int, hfov: float = HFOV) -> float:
    return size / 2 / np.tan(hfov / 2)


_RAYS: dict = {}


def _cam_rays(size: int, hfov: float) -> np.ndarray:
    """(size*size, 3) camera-frame rays (x right, y down, z optical = 1), row-major."""
    key = (size, hfov)
    if key not in _RAYS:
        f = focal_px(size, hfov)
        c = (np.arange(size) + 0.5 - size / 2) / f
        v, u = np.meshgrid(c, c, indexing="ij")
        _RAYS[key] = np.stack([u.ravel(), v.ravel(), np.ones(size * size)], -1).astype(np.float32)
    return _RAYS[key]


def camera_rotation(orientation_xyzw: np.ndarray, camera: str) -> np.ndarray:
    """World-from-camera rotation (3,3): columns are the camera axes in the world."""
    if camera not in _BODY_FROM_CAM:
        raise ValueError(f"unknown camera {camera!r}; expected one of {CAMERAS}")
    return quat_to_matrix(orientation_xyzw) @ _BODY_FROM_CAM[camera]


def _noise_table(world: World) -> np.ndarray:
    if "noise" not in world._cache:
        world._cache["noise"] = np.random.default_rng(world.texture_seed).uniform(-1, 1, (128, 128)).astype(np.float32)
    return world._cache["noise"]


def _ground_colour(world: World, xy: np.ndarray, t: np.ndarray) -> np.ndarray:
    """RGB float (P,3) of ground points xy (P,2) seen at depth t (texture fades with t)."""
    reg = world.ground_region(xy)
    palette = np.concatenate([world.background_colour[None], world.region_colour]).astype(np.float32)
    mat = np.concatenate([[world.background_material], world.region_material]).astype(np.int64)[reg]
    tab = _noise_table(world)
    x, y = xy[:, 0].astype(np.float32), xy[:, 1].astype(np.float32)
    fine = tab[np.floor(x * 2).astype(np.int64) & 127, np.floor(y * 2).astype(np.int64) & 127]
    gx, gy = x / 4, y / 4  # bilinear coarse noise, 4 m cells
    ix, iy = np.floor(gx), np.floor(gy)
    fx, fy = gx - ix, gy - iy
    ix, iy = ix.astype(np.int64) & 127, iy.astype(np.int64) & 127
    jx, jy = (ix + 1) & 127, (iy + 1) & 127
    coarse = (tab[ix, iy] * (1 - fx) + tab[jx, iy] * fx) * (1 - fy) + (tab[ix, jy] * (1 - fx) + tab[jx, jy] * fx) * fy
    fade = 1.0 / (1.0 + t.astype(np.float32) / 60.0)
    b = 1.0 + (_TEX_FINE[mat] * fine * fade + _TEX_COARSE[mat] * coarse)
    b += np.where(mat == _W, 0.07 * np.sin(1.3 * x + 0.6 * y + 2.5 * coarse) * fade, 0)  # ripples
    tile = np.where(mat == _PAV, 2.0, 6.0)  # paving tiles / concrete slabs joints
    joint = ((x / tile) % 1 < 0.05) | ((y / tile) % 1 < 0.05)
    b *= np.where(((mat == _PAV) | (mat == _CON)) & joint, 1.0 - 0.15 * fade, 1.0)
    return palette[reg] * b[:, None]


def _sky(d: np.ndarray) -> np.ndarray:
    dx, dy, dz = d.T
    el = np.sqrt(np.clip(-dz / np.sqrt(dx * dx + dy * dy + dz * dz), 0, 1))
    return SKY_HORIZON.astype(np.float32) + (SKY_ZENITH - SKY_HORIZON).astype(np.float32) * el[:, None]


def _face_shade(yaw: np.ndarray) -> np.ndarray:
    """(n,6) Lambert shade per face; face 2k + s: axis k, s = 0 normal +e_k, s = 1 normal -e_k."""
    c, s = np.cos(yaw), np.sin(yaw)
    z = np.zeros_like(c)
    ax = np.stack([np.stack([c, s, z], -1), np.stack([-s, c, z], -1), np.stack([z, z, z + 1], -1)], 1)  # (n,3,3)
    n = np.stack([ax, -ax], 2).reshape(len(yaw), 6, 3)
    return _AMBIENT + _DIFFUSE * np.maximum(0.0, n @ _SUN)


def _boxes(world: World, p: np.ndarray, r_wc: np.ndarray, rays_w: np.ndarray, size: int, f: float):
    """Nearest box hit per pixel: depth (P,), box index (P,) (-1 none), shade (P,)."""
    npx = size * size
    depth = np.full(npx, np.inf, np.float32)  # float32 like the pair depths: fast minimum.at
    box = np.full(npx, -1, np.int64)
    shade = np.ones(npx, np.float32)
    if world.num_boxes == 0:
        return depth, box, shade
    c_cam = (world.box_center - p) @ r_wc  # (N,3) camera coords
    rad = np.linalg.norm(world.box_half, axis=-1)
    tx = size / 2 / f  # tan of the half FOV
    k = np.sqrt(1 + tx * tx)
    x, y, z = c_cam.T
    vis = (z + rad > NEAR) & (z - rad < FAR) & (np.abs(x) - tx * z < rad * k) & (np.abs(y) - tx * z < rad * k)
    sel = np.flatnonzero(vis)
    if not len(sel):
        return depth, box, shade
    cy, sy = np.cos(world.box_yaw[sel]), np.sin(world.box_yaw[sel])
    rz = np.stack([np.stack([cy, -sy, 0 * cy], -1), np.stack([sy, cy, 0 * cy], -1),
                   np.stack([0 * cy, 0 * cy, 0 * cy + 1], -1)], 1)  # (n,3,3) world-from-box
    half = world.box_half[sel]
    corners = world.box_center[sel][:, None] + np.einsum("nij,nkj->nki", rz, _SIGNS[None] * half[:, None])
    cc = (corners - p) @ r_wc  # (n,8,3)
    a, b = cc[:, _EDGES[:, 0]], cc[:, _EDGES[:, 1]]
    za, zb = a[..., 2], b[..., 2]
    cross = (za - NEAR) * (zb - NEAR) < 0  # edge crossing the near plane: add the crossing point
    with np.errstate(divide="ignore", invalid="ignore"):
        q = a + ((NEAR - za) / (zb - za))[..., None] * (b - a)
    pts = np.concatenate([cc, q], 1)
    ok = np.concatenate([cc[..., 2] >= NEAR, cross], 1)
    zz = np.maximum(pts[..., 2], NEAR)
    u, v = f * pts[..., 0] / zz + size / 2, f * pts[..., 1] / zz + size / 2
    umin, umax = np.where(ok, u, np.inf).min(1), np.where(ok, u, -np.inf).max(1)
    vmin, vmax = np.where(ok, v, np.inf).min(1), np.where(ok, v, -np.inf).max(1)
    # pixels whose centre lies inside the rectangle
    u0 = np.clip(np.ceil(umin - 0.5), 0, size).astype(np.int64)
    u1 = np.clip(np.floor(umax - 0.5) + 1, 0, size).astype(np.int64)
    v0 = np.clip(np.ceil(vmin - 0.5), 0, size).astype(np.int64)
    v1 = np.clip(np.floor(vmax - 0.5) + 1, 0, size).astype(np.int64)
    w, h = np.maximum(u1 - u0, 0), np.maximum(v1 - v0, 0)
    cnt = w * h
    # one (pixel, box) pair per pixel of each rectangle; box-major, so per-box values expand
    # with np.repeat (much cheaper than fancy-index gathers)
    bi = np.repeat(np.arange(len(sel)), cnt)
    off = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    r, c = np.divmod(off, np.repeat(np.maximum(w, 1), cnt))
    pix = (np.repeat(v0, cnt) + r) * size + np.repeat(u0, cnt) + c
    # ray-slab test in the box frame, float32 rows (the hot loop of the renderer)
    rel = p - world.box_center[sel]
    ol = np.stack([cy * rel[:, 0] + sy * rel[:, 1], -sy * rel[:, 0] + cy * rel[:, 1], rel[:, 2]])  # camera in box frame
    per_box = np.concatenate([-half.T - ol, half.T - ol, cy[None], sy[None]]).astype(np.float32)
    pb = np.repeat(per_box, cnt, axis=1)  # (8,P): slab bounds minus origin, then cos/sin yaw
    d = np.take(rays_w.T, pix, axis=1)  # (3,P)
    dls = (pb[6] * d[0] + pb[7] * d[1], pb[6] * d[1] - pb[7] * d[0], d[2])
    lo, hi = [], []
    # a zero direction component gives +-inf (or nan, a miss, for a ray lying in a face plane)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(3):
            inv = 1.0 / dls[k]
            ta, tb = pb[k] * inv, pb[3 + k] * inv
            lo.append(np.minimum(ta, tb))
            hi.append(np.maximum(ta, tb))
    tnear = np.maximum(np.maximum(lo[0], lo[1]), lo[2])
    tfar = np.minimum(np.minimum(hi[0], hi[1]), hi[2])
    with np.errstate(invalid="ignore"):
        hit = np.flatnonzero((tnear <= tfar) & (tfar > NEAR))
    tn = tnear[hit]
    axis = np.where(lo[0][hit] == tn, 0, np.where(lo[1][hit] == tn, 1, 2))
    dax = np.where(axis == 0, dls[0][hit], np.where(axis == 1, dls[1][hit], dls[2][hit]))
    face = 2 * axis + (dax > 0)
    t_all, pix_all, b_all, f_all = np.maximum(tn, np.float32(NEAR)), pix[hit], bi[hit], face
    # splat boxes that are too small on screen for pixel-centre sampling
    small = (np.minimum(umax - umin, vmax - vmin) < SPLAT_PX) & (cc[..., 2] >= NEAR).all(1)
    cz = c_cam[sel, 2]
    uc, vc = f * c_cam[sel, 0] / np.maximum(cz, NEAR) + size / 2, f * c_cam[sel, 1] / np.maximum(cz, NEAR) + size / 2
    small &= (uc >= 0) & (uc < size) & (vc >= 0) & (vc < size)
    if small.any():
        s_idx = np.flatnonzero(small)
        t_all = np.concatenate([t_all, cz[s_idx].astype(np.float32)])
        pix_all = np.concatenate([pix_all, vc[s_idx].astype(np.int64) * size + uc[s_idx].astype(np.int64)])
        b_all = np.concatenate([b_all, s_idx])
        f_all = np.concatenate([f_all, np.full(len(s_idx), 5)])  # top face shade
    if not len(t_all):
        return depth, box, shade
    np.minimum.at(depth, pix_all, t_all)
    win = t_all <= depth[pix_all]
    box[pix_all[win]] = sel[b_all[win]]
    shade[pix_all[win]] = _face_shade(world.box_yaw[sel]).astype(np.float32)[b_all[win], f_all[win]]
    return depth, box, shade


def render(world: World, position: np.ndarray, orientation_xyzw: np.ndarray, camera: str = "front",
           size: int = 128, hfov: float = HFOV) -> RenderOutput:
    p = np.asarray(position, float)
    r_wc = camera_rotation(orientation_xyzw, camera)
    rays_w = _cam_rays(size, hfov) @ r_wc.T.astype(np.float32)  # world directions, optical component 1
    f = focal_px(size, hfov)
    depth, box, shade = _boxes(world, p, r_wc, rays_w, size, f)
    # ground plane z = 0, seen from above only
    dz = rays_w[:, 2]
    with np.errstate(divide="ignore", over="ignore"):
        tg = np.float32(-p[2]) / dz
    tg[(dz <= 1e-7) | (tg >= FAR) | (p[2] >= 0)] = np.inf
    is_box = depth < tg
    is_gnd = ~is_box & np.isfinite(tg)
    rgb = np.empty((size * size, 3), np.float32)
    ids = np.full(size * size, SKY_ID, np.int32)
    sky = np.flatnonzero(~is_box & ~is_gnd)
    if len(sky):
        rgb[sky] = _sky(np.take(rays_w, sky, axis=0))
    if is_gnd.any():
        g = np.flatnonzero(is_gnd)
        tgg = tg[g]
        rgb[g] = _ground_colour(world, p[:2] + tgg[:, None] * np.take(rays_w[:, :2], g, axis=0), tgg)
        ids[g] = GROUND_ID
    if is_box.any():
        bpx = np.flatnonzero(is_box)
        bb = box[bpx]
        rgb[bpx] = np.take(world.box_colour, bb, axis=0) * shade[bpx, None]
        ids[bpx] = world.box_id[bb]
    dep = np.where(is_box, depth, tg)
    with np.errstate(over="ignore"):
        fog = np.where(np.isfinite(dep), 1.0 - np.exp(-dep / np.float32(FOG_DISTANCE)), np.float32(0))[:, None]
    rgb = rgb * (1 - fog) + SKY_HORIZON.astype(np.float32) * fog
    return RenderOutput(rgb=np.clip(rgb, 0, 255).astype(np.uint8).reshape(size, size, 3),
                        object_id=ids.reshape(size, size), depth=dep.astype(np.float32).reshape(size, size))


def _pose_parts(pose) -> tuple[np.ndarray, np.ndarray]:
    if hasattr(pose, "position"):
        return np.asarray(pose.position, float), np.asarray(pose.orientation_xyzw, float)
    return np.asarray(pose[0], float), np.asarray(pose[1], float)


def render_views(world: World, pose, size: int = 128) -> tuple[RenderOutput, RenderOutput]:
    """(front, down) of a Pose (or a (position, orientation_xyzw) pair)."""
    p, q = _pose_parts(pose)
    return render(world, p, q, "front", size), render(world, p, q, "down", size)


def points_to_camera(points_world: np.ndarray, pose, camera: str) -> np.ndarray:
    """(N,3) camera coordinates (x right, y down, z optical) of world points."""
    p, q = _pose_parts(pose)
    return (np.asarray(points_world, float).reshape(-1, 3) - p) @ camera_rotation(q, camera)


def project_points(points_world: np.ndarray, pose, camera: str, size: int = 128,
                   hfov: float = HFOV) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N,2) as (u column, v row), pixel centres at +0.5, and the in-view
    mask (N,): in front of the near plane and inside the image. Occlusion is not tested
    (compare with RenderOutput.object_id for that)."""
    cam = points_to_camera(points_world, pose, camera)
    f = focal_px(size, hfov)
    z = cam[:, 2]
    zs = np.where(z > NEAR, z, np.nan)
    uv = np.stack([f * cam[:, 0] / zs + size / 2, f * cam[:, 1] / zs + size / 2], -1)
    inside = (z > NEAR) & np.all((np.nan_to_num(uv, nan=-1) >= 0) & (np.nan_to_num(uv, nan=-1) < size), -1)
    return uv, inside


def observe(world: World, pose, size: int = 128):
    """Observation (data.episode) of a pose: both RGB views, with the id masks and depths of
    both cameras in extras (front_object_id, down_object_id, front_depth, down_depth)."""
    from dbfly.data.episode import Observation, Pose  # noqa: PLC0415 - keep render importable alone

    p, q = _pose_parts(pose)
    front, down = render_views(world, (p, q), size)
    return Observation(front=front.rgb, down=down.rgb, pose=Pose(p.copy(), q.copy()),
                       extras={"front_object_id": front.object_id, "down_object_id": down.object_id,
                               "front_depth": front.depth, "down_depth": down.depth})
