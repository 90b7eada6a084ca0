"""Optional OpenGL backend (moderngl, headless EGL context), same camera model as render.py.

Used only where `import moderngl` and a standalone context work (on a CPU machine Mesa's
llvmpipe serves EGL); everything else raises GLUnavailable. Boxes are triangles coloured
with the numpy renderer's face shading; ground and sky are drawn by fragment shaders from
the same region map. Ids and planar depth come from integer/float colour attachments, so
masks match render.py up to rasterisation at box edges (pixel centres in both; the numpy
renderer's sub-pixel splat of tiny far boxes has no GL counterpart).
"""
from __future__ import annotations

import numpy as np

from dbfly.sim.render import (FAR, NEAR, SKY_HORIZON, SKY_ZENITH, RenderOutput, _face_shade, _pose_parts, camera_rotation,
                              focal_px)
from dbfly.sim.world import World


class GLUnavailable(RuntimeError):
    """moderngl is not importable or no headless GL context can be created."""


_CTX: dict = {}


def _context():
    if "ctx" in _CTX:
        return _CTX["ctx"]
    if "error" in _CTX:
        raise GLUnavailable(_CTX["error"])
    try:
        import moderngl  # noqa: PLC0415
    except Exception as e:  # ImportError or a broken native library
        _CTX["error"] = f"moderngl not importable: {e}"
        raise GLUnavailable(_CTX["error"]) from e
    errors = []
    for backend in ("egl", None):  # EGL is headless; the default needs a display
        try:
            ctx = moderngl.create_standalone_context(require=330, **({"backend": backend} if backend else {}))
            _CTX["ctx"] = ctx
            return ctx
        except Exception as e:  # noqa: BLE001 - any failure means no usable context
            errors.append(f"{backend or 'default'}: {e}")
    _CTX["error"] = "no standalone GL context: " + "; ".join(errors)
    raise GLUnavailable(_CTX["error"])


def renderer_available(name: str) -> bool:
    """'numpy' always; 'moderngl' when a headless context can be created here."""
    if name == "numpy":
        return True
    if name == "moderngl":
        try:
            _context()
            return True
        except GLUnavailable:
            return False
    raise ValueError(f"unknown renderer {name!r}")


def unavailable_reason() -> str | None:
    return None if renderer_available("moderngl") else _CTX.get("error")


_HEAD = "#version 330\nuniform mat3 r_cw; uniform vec3 cam; uniform float a; uniform float nf[2];\n"
_PROJ = """vec4 project(vec3 pw) { vec3 c = r_cw * (pw - cam); float n = nf[0], f = nf[1];
  return vec4(a * c.x, a * c.y, (c.z * (f + n) - 2.0 * f * n) / (f - n), c.z); }
"""
_BOX_VS = _HEAD + _PROJ + """in vec3 in_pos; in vec3 in_col; in int in_id;
out vec3 v_col; out float v_z; flat out int v_id;
void main() { gl_Position = project(in_pos); v_col = in_col; v_id = in_id; v_z = gl_Position.w; }
"""
_BOX_FS = """#version 330
in vec3 v_col; in float v_z; flat in int v_id;
layout(location=0) out vec4 o_col; layout(location=1) out int o_id; layout(location=2) out float o_depth;
void main() { o_col = vec4(v_col, 1.0); o_id = v_id; o_depth = v_z; }
"""
_GROUND_VS = _HEAD + _PROJ + """in vec2 in_xy; out vec2 v_xy; out float v_z;
void main() { gl_Position = project(vec3(in_xy, 0.0)); v_xy = in_xy; v_z = gl_Position.w; }
"""
_GROUND_FS = """#version 330
uniform usampler2D regions; uniform sampler2D palette; uniform sampler2D noise; uniform float lo; uniform float cell;
uniform int n_cells;
in vec2 v_xy; in float v_z;
layout(location=0) out vec4 o_col; layout(location=1) out int o_id; layout(location=2) out float o_depth;
void main() {
  ivec2 ij = ivec2(floor((v_xy - vec2(lo)) / cell));
  uint r = 0u;
  if (all(greaterThanEqual(ij, ivec2(0))) && all(lessThan(ij, ivec2(n_cells)))) r = texelFetch(regions, ij.yx, 0).r;
  vec3 base = texelFetch(palette, ivec2(int(r), 0), 0).rgb;
  float n = texelFetch(noise, ivec2(int(floor(v_xy.y * 2.0)) & 127, int(floor(v_xy.x * 2.0)) & 127), 0).r;
  o_col = vec4(base * (1.0 + 0.08 * n / (1.0 + v_z / 60.0)), 1.0); o_id = 0; o_depth = v_z;
}
"""
_SKY_VS = """#version 330
in vec2 in_xy; out vec2 v_ndc; void main() { gl_Position = vec4(in_xy, 0.9999, 1.0); v_ndc = in_xy; }
"""
_SKY_FS = """#version 330
uniform mat3 r_wc; uniform float a; uniform vec3 horizon; uniform vec3 zenith; in vec2 v_ndc;
layout(location=0) out vec4 o_col; layout(location=1) out int o_id; layout(location=2) out float o_depth;
void main() { vec3 d = r_wc * vec3(v_ndc.x / a, v_ndc.y / a, 1.0);
  float el = sqrt(clamp(-d.z / length(d), 0.0, 1.0));
  o_col = vec4((horizon + (zenith - horizon) * el) / 255.0, 1.0); o_id = -1; o_depth = 1e30; }
"""
# 12 triangles of a unit box: corner index = 4 sx + 2 sy + sz (as render._SIGNS); face per triangle
_TRI = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                 [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
_TRI_FACE = np.array([1, 1, 0, 0, 3, 3, 2, 2, 5, 5, 4, 4])  # render._face_shade order
_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


class GLRenderer:
    """Renders one world; geometry is uploaded once (call again after adding objects)."""

    def __init__(self, world: World, size: int = 128):
        import moderngl  # noqa: PLC0415 - importable, _context() succeeded

        self.ctx, self.world, self.size, self.mgl = _context(), world, size, moderngl
        ctx = self.ctx
        self.box_prog = ctx.program(vertex_shader=_BOX_VS, fragment_shader=_BOX_FS)
        self.gnd_prog = ctx.program(vertex_shader=_GROUND_VS, fragment_shader=_GROUND_FS)
        self.sky_prog = ctx.program(vertex_shader=_SKY_VS, fragment_shader=_SKY_FS)
        self.col = ctx.texture((size, size), 4, dtype="f1")
        self.ids = ctx.texture((size, size), 1, dtype="i4")
        self.dep = ctx.texture((size, size), 1, dtype="f4")
        self.fbo = ctx.framebuffer([self.col, self.ids, self.dep], ctx.depth_renderbuffer((size, size)))
        gm, lo = world.ground_map()
        self.regions = ctx.texture(gm.shape[::-1], 1, np.ascontiguousarray(gm).tobytes(), dtype="u2")
        self.regions.filter = (0x2600, 0x2600)  # GL_NEAREST: integer texture
        pal = np.concatenate([world.background_colour[None], world.region_colour]).astype("f4") / 255
        self.palette = ctx.texture((len(pal), 1), 3, pal.tobytes(), dtype="f4")
        self.palette.filter = (0x2600, 0x2600)
        noise = np.random.default_rng(world.texture_seed).uniform(-1, 1, (128, 128)).astype("f4")
        self.noise = ctx.texture((128, 128), 1, noise.tobytes(), dtype="f4")
        self.noise.filter = (0x2600, 0x2600)
        self.gnd_prog["lo"].value, self.gnd_prog["cell"].value = float(lo), float(2 * world.extent / gm.shape[0])
        self.gnd_prog["n_cells"].value = int(gm.shape[0])
        self.gnd_prog["regions"].value, self.gnd_prog["palette"].value, self.gnd_prog["noise"].value = 0, 1, 2
        self.sky_prog["horizon"].value, self.sky_prog["zenith"].value = tuple(SKY_HORIZON), tuple(SKY_ZENITH)
        quad = np.array([[-1, -1], [1, -1], [1, 1], [-1, -1], [1, 1], [-1, 1]], "f4")
        self.sky_vao = ctx.vertex_array(self.sky_prog, [(ctx.buffer(quad.tobytes()), "2f", "in_xy")])
        self.gnd_vbo = ctx.buffer(reserve=6 * 2 * 4)
        self.gnd_vao = ctx.vertex_array(self.gnd_prog, [(self.gnd_vbo, "2f", "in_xy")])
        self.upload()

    def upload(self) -> None:
        w = self.world
        n = w.num_boxes
        self.box_vao = None
        if not n:
            return
        c, s = np.cos(w.box_yaw), np.sin(w.box_yaw)
        rz = np.zeros((n, 3, 3))
        rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1
        corners = w.box_center[:, None] + np.einsum("nij,nkj->nki", rz, _SIGNS[None] * w.box_half[:, None])
        pos = corners[:, _TRI].reshape(n, 36, 3)
        shade = _face_shade(w.box_yaw)[:, np.repeat(_TRI_FACE, 3)]  # (n,36)
        col = w.box_colour[:, None, :].astype(float) / 255 * shade[..., None]
        data = np.zeros(n * 36, dtype=[("p", "f4", 3), ("c", "f4", 3), ("i", "i4")])
        data["p"], data["c"], data["i"] = pos.reshape(-1, 3), col.reshape(-1, 3), np.repeat(w.box_id, 36)
        self.box_vao = self.ctx.vertex_array(self.box_prog, [(self.ctx.buffer(data.tobytes()), "3f 3f 1i", "in_pos", "in_col", "in_id")])

    def render(self, position, orientation_xyzw, camera: str = "front") -> RenderOutput:
        ctx, s = self.ctx, self.size
        p = np.asarray(position, float)
        r_wc = camera_rotation(orientation_xyzw, camera)
        a = 2 * focal_px(s) / s
        self.fbo.use()
        ctx.viewport = (0, 0, s, s)
        self.fbo.clear(0, 0, 0, 1, depth=1.0)
        ctx.disable(self.mgl.CULL_FACE)  # camera y down flips the winding; boxes are closed anyway
        ctx.enable(self.mgl.DEPTH_TEST)
        self.sky_prog["r_wc"].write(r_wc.T.astype("f4").tobytes())  # GLSL mat3 is column-major
        self.sky_prog["a"].value = a
        self.sky_vao.render()
        for prog in (self.gnd_prog, self.box_prog):
            prog["r_cw"].write(r_wc.astype("f4").tobytes())  # transpose of r_wc, column-major
            prog["cam"].value, prog["a"].value, prog["nf"].value = tuple(p), a, (NEAR, FAR)
        if p[2] < 0:
            e = FAR
            quad = np.array([[-e, -e], [e, -e], [e, e], [-e, -e], [e, e], [-e, e]], "f4") + p[:2].astype("f4")
            self.gnd_vbo.write(quad.tobytes())
            self.regions.use(0), self.palette.use(1), self.noise.use(2)
            self.gnd_vao.render()
        if self.box_vao is not None:
            self.box_vao.render()
        # row 0 of the read-back is NDC y = -1, i.e. camera y most negative = image top
        rgb = np.frombuffer(self.col.read(), np.uint8).reshape(s, s, 4)[..., :3].copy()
        ids = np.frombuffer(self.ids.read(), np.int32).reshape(s, s).copy()
        dep = np.frombuffer(self.dep.read(), np.float32).reshape(s, s).copy()
        dep[ids == -1] = np.inf
        return RenderOutput(rgb=rgb, object_id=ids, depth=dep)

    def render_views(self, pose) -> tuple[RenderOutput, RenderOutput]:
        """(front, down) of a Pose or a (position, orientation_xyzw) pair, as render.render_views."""
        p, q = _pose_parts(pose)
        return self.render(p, q, "front"), self.render(p, q, "down")

    def release(self) -> None:
        self.fbo.release()
