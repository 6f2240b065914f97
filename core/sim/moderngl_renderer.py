"""The front camera drawn with moderngl: a world's static scene, its light baked once, then a textured pass.

The camera rides on the robot, so the world it sees never moves: the light of every face (the sun
with soft shadows, a sky and ground ambient, ambient occlusion near walls and furniture) is
computed once per world into a light map (:class:`Scene`, see :mod:`core.sim.scene` for the quads
and their atlas), and each frame is one textured rasterisation of the static scene multiplied by
that light, with FXAA over its geometric edges: the boxes' edges are drawn as wide lines into a depth
mark, and the filter runs on the marked pixels only (texture detail stays sharp, and a frame pays
for the few blocks an edge crosses, not for a full-screen edge search). The scene is drawn mirrored in
y, so the frame comes back top row first, straight into the returned array. The GL context is headless EGL
(``moderngl.create_standalone_context(backend="egl")``): Mesa's llvmpipe on a machine without a GPU,
the GPU's driver where there is one.

The same world, light and camera give the same bytes: the bake and the frame are fixed programs
over fixed inputs, with no time, no random numbers and no state carried between frames.
``BAKE_VERSION`` names this look in the manifests (:func:`version`); change it when the light or
the frames' bytes change (a shader change that keeps every byte, as the two-pass FXAA, keeps it).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from core.errors import MentalistError
from core.sim.scene import FLAT, world_edges, world_quads
from core.world import Box, World

BAKE_VERSION = 2  # 2: FXAA at the geometric edges only (1: at every luma edge, textures' too)
SKY_RGB = (0.7, 0.7, 0.8)  # the background, as PyBullet's EGL plugin clears it
SUN_RGB = (0.345, 0.335, 0.31)  # core.sim.renderer.LIGHT_COLOR, as strong as the EGL plugin's lit floor
SKY_AMBIENT = (0.7, 0.71, 0.76)  # from above
GROUND_AMBIENT = (0.52, 0.51, 0.48)  # from below (the floor's bounce)
SUN_RADIUS = 0.02  # rad: the light's apparent size, how fast a shadow's edge softens with distance
SHADOW_MAP = 2048
HEIGHTFIELD_CELL = 0.03  # m: the furniture's heights for ambient occlusion
AO_STRENGTH = 0.75
# Edges: FXAA over the marked geometric edges. On llvmpipe 4x MSAA costs about three times the frame
# (measured 640x480: 9 ms plain, 16 ms with full-screen FXAA, 27-50 ms with 2x-4x MSAA), anisotropic
# filtering (4x) ten times; trilinear mipmaps keep the distant floor from shimmering.
FXAA = True
EDGE_WIDTH = 3.0  # px: the mark along an edge, wide enough for the filter's pixels on both of its sides
MIRROR = np.diag([1.0, -1.0, 1.0, 1.0])  # the scene drawn upside down: its rows read back top first


class GLUnavailable(MentalistError, RuntimeError):
    """No headless OpenGL context here (no EGL, no driver): the message says why."""


@cache
def context() -> Any:
    """This process's headless EGL context (one per process; its scenes share it)."""
    try:
        import moderngl
    except ImportError as exc:
        raise GLUnavailable(f"moderngl is not installed ({exc})") from None
    try:
        ctx = moderngl.create_standalone_context(backend="egl")
    except Exception as exc:  # glcontext raises plain Exceptions naming the EGL call that failed
        raise GLUnavailable(f"no EGL context ({str(exc).strip() or type(exc).__name__})") from None
    if ctx.version_code < 330:
        raise GLUnavailable(f"OpenGL {ctx.version_code} is below the 3.3 the shaders need")
    return ctx


def probe() -> str | None:
    """None if a headless context here draws a red triangle where it should, else why not."""
    try:
        ctx = context()
    except GLUnavailable as exc:
        return str(exc)
    try:
        with ctx:
            prog = ctx.program(vertex_shader=_FULLSCREEN_VS, fragment_shader=_PROBE_FS)
            vbo = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], dtype="f4").tobytes())
            vao = ctx.vertex_array(prog, [(vbo, "2f", "in_pos")])
            fbo = ctx.framebuffer([ctx.renderbuffer((8, 8), 4)])
            fbo.use()
            fbo.clear(0.0, 0.0, 0.0, 1.0)
            vao.render()
            pixel = fbo.read(components=3)[:3]
            for obj in (fbo, vao, vbo, prog):
                obj.release()
    except Exception as exc:  # moderngl raises its own Error for any GL failure
        return f"the probe frame failed ({exc})"
    return None if pixel[0] > 200 and pixel[1] < 50 else f"the probe frame came out {list(pixel)}, not red"


@cache
def version() -> str:
    """What draws the frames, for the manifests: this renderer's look, moderngl and the GL driver."""
    import moderngl

    ctx = context()
    with ctx:
        info = ctx.info
    return f"moderngl {moderngl.__version__}, bake {BAKE_VERSION}, {info['GL_RENDERER']}, {info['GL_VERSION']}"


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The view matrix (4x4, row-major) of a camera at ``eye`` looking at ``target``, as gluLookAt."""
    f = target - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(vfov_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """The projection matrix (4x4, row-major), as gluPerspective and pybullet's computeProjectionMatrixFOV."""
    f = 1.0 / math.tan(math.radians(vfov_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = f / aspect, f
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def _mat(m: np.ndarray) -> bytes:
    return np.ascontiguousarray(m.T, dtype="f4").tobytes()  # GLSL reads column-major


def _spiral(n: int) -> str:
    """``n`` points evenly over the unit disc (a Vogel spiral), as a GLSL array."""
    pts = []
    for i in range(n):
        r, a = math.sqrt((i + 0.5) / n), i * 2.399963229728653
        pts.append(f"vec2({r * math.cos(a):.6f}, {r * math.sin(a):.6f})")
    return f"const vec2 DISC[{n}] = vec2[]({', '.join(pts)});"


_SHADOW_VS = """
#version 330
uniform mat4 light_mvp;
in vec3 in_pos;
void main() { gl_Position = light_mvp * vec4(in_pos, 1.0); }
"""
_SHADOW_FS = """
#version 330
out float depth;
void main() { depth = gl_FragCoord.z; }
"""
_BAKE_VS = """
#version 330
uniform vec2 atlas;
in vec2 in_texel;
in vec3 in_pos;
in vec3 in_normal;
out vec3 pos;
out vec3 normal;
void main() {
    pos = in_pos;
    normal = in_normal;
    gl_Position = vec4(in_texel / atlas * 2.0 - 1.0, 0.0, 1.0);
}
"""
_BAKE_FS = (
    """
#version 330
uniform sampler2D shadow_depth;
uniform mat4 light_mvp;
uniform vec2 light_extent;   // metres across the shadow map (u, v)
uniform float light_depth;   // metres from the map's depth 0 to 1
uniform vec3 light_dir;
uniform vec3 sun;
uniform vec3 sky;
uniform vec3 ground;
uniform float sun_radius;
uniform sampler2D heights;
uniform vec4 height_rect;    // x0, y0, 1 / width, 1 / height (metres)
uniform float ao_strength;
in vec3 pos;
in vec3 normal;
out vec4 light;
"""
    + _spiral(32)
    + """
float lit(vec3 n) {
    float facing = dot(n, light_dir);
    if (facing <= 0.0) return 0.0;
    vec3 q = pos + n * 0.012;
    vec4 c = light_mvp * vec4(q, 1.0);
    vec3 s = c.xyz * 0.5 + 0.5;
    float bias = (0.004 + 0.01 * sqrt(1.0 - facing * facing) / facing) / light_depth;
    // The blockers' mean depth over a disc sets how wide the shadow's edge is (PCSS).
    float search = 0.25 / light_extent.x;
    float blockers = 0.0, found = 0.0;
    for (int i = 0; i < 32; i++) {
        float d = texture(shadow_depth, s.xy + DISC[i] * search).r;
        if (d < s.z - bias) { blockers += d; found += 1.0; }
    }
    if (found == 0.0) return 1.0;
    float gap = (s.z - blockers / found) * light_depth;          // metres from the blocker
    float radius = (0.012 + gap * sun_radius) / light_extent.x;  // in shadow-map units
    float seen = 0.0;
    for (int i = 0; i < 32; i++) {
        float d = texture(shadow_depth, s.xy + DISC[i] * radius).r;
        seen += (d < s.z - bias) ? 0.0 : 1.0;
    }
    return seen / 32.0;
}
float height_at(vec2 xy) { return texture(heights, (xy - height_rect.xy) * height_rect.zw).r; }
float occlusion(vec3 n) {
    vec3 t = normalize(abs(n.z) < 0.9 ? cross(n, vec3(0.0, 0.0, 1.0)) : cross(n, vec3(1.0, 0.0, 0.0)));
    vec3 b = cross(n, t);
    vec3 start = pos + n * 0.045;
    float blocked = 0.0, total = 0.0;
    for (int ring = 0; ring < 2; ring++) {
        float e = ring == 0 ? 0.3 : 0.85;
        for (int k = 0; k < 8; k++) {
            float a = (float(k) + 0.5 * float(ring)) * 0.7853982;
            vec3 dir = normalize(cos(a) * cos(e) * t + sin(a) * cos(e) * b + sin(e) * n);
            float w = sin(e) * cos(e);
            total += w;
            for (int j = 1; j <= 5; j++) {
                float d = 0.025 * float(j * j) + 0.02;  // 4.5 cm to 65 cm
                vec3 p = start + dir * d;
                if (p.z < 0.0 || height_at(p.xy) > p.z) { blocked += w * (1.0 - d / 1.0); break; }
            }
        }
    }
    return 1.0 - ao_strength * blocked / total;
}
void main() {
    vec3 n = normalize(normal);
    vec3 ambient = mix(ground, sky, 0.5 + 0.5 * n.z) * occlusion(n);
    light = vec4(ambient + sun * max(dot(n, light_dir), 0.0) * lit(n), 1.0);
}
"""
)
_DRAW_VS = """
#version 330
uniform mat4 mvp;
in vec3 in_pos;
in vec2 in_uv;
in vec2 in_light;
in vec3 in_tint;
out vec2 uv;
out vec2 light_uv;
out vec3 tint;
void main() {
    uv = in_uv;
    light_uv = in_light;
    tint = in_tint;
    gl_Position = mvp * vec4(in_pos, 1.0);
}
"""
DRAW_HEAD = """
#version 330
uniform sampler2D albedo;
uniform sampler2D lightmap;
in vec2 uv;
in vec2 light_uv;
in vec3 tint;
out vec4 color;
"""  # the scene pass's inputs: its shader, and the benchmark's variants of it (Scene.through)
_DRAW_FS = (
    DRAW_HEAD
    + """
void main() {
    color = vec4(texture(albedo, uv).rgb * tint * texture(lightmap, light_uv).rgb, 1.0);
}
"""
)
_FULLSCREEN_VS = """
#version 330
in vec2 in_pos;
void main() { gl_Position = vec4(in_pos, 0.0, 1.0); }
"""
_COPY_FS = """
#version 330
uniform sampler2D frame;
out vec4 color;
void main() { color = texelFetch(frame, ivec2(gl_FragCoord.xy), 0); }
"""
_PROBE_FS = """
#version 330
out vec4 color;
void main() { color = vec4(0.9, 0.1, 0.1, 1.0); }
"""
# FXAA in the compact form of mattdesl/glsl-fxaa (after Timothy Lottes' FXAA): edges found from the
# luma of the four diagonal neighbours, blurred along the edge only. llvmpipe runs both sides of a
# branch, so a full-screen filter pays for its four blurred samples at every pixel: instead the boxes'
# edges are drawn as wide lines into the output's depth buffer (_MARK_VS, depth 0), and the filter,
# drawn at depth 0.5 against that mark, shades only the marked pixels (llvmpipe skips a block whose
# pixels all fail an early depth test). Texture edges (book spines, planks' grooves) are not filtered.
_MARK_VS = """
#version 330
uniform mat4 mvp;
in vec3 in_pos;
void main() {
    vec4 p = mvp * vec4(in_pos, 1.0);
    gl_Position = vec4(p.xy, -0.999 * p.w, p.w);  // at depth 0 (the mark) wherever it lands, clipped at w > 0
}
"""
_MARK_FS = """
#version 330
out vec4 color;
void main() { color = vec4(1.0); }
"""
_FXAA_FS = """
#version 330
uniform sampler2D frame;
uniform vec2 inv;
out vec4 color;
void main() {
    vec2 p = gl_FragCoord.xy;
    ivec2 q = ivec2(p);
    vec3 m = texelFetch(frame, q, 0).rgb;
    vec3 luma = vec3(0.299, 0.587, 0.114);
    float lnw = dot(texelFetch(frame, q + ivec2(-1, -1), 0).rgb, luma);
    float lne = dot(texelFetch(frame, q + ivec2(1, -1), 0).rgb, luma);
    float lsw = dot(texelFetch(frame, q + ivec2(-1, 1), 0).rgb, luma);
    float lse = dot(texelFetch(frame, q + ivec2(1, 1), 0).rgb, luma);
    float lm = dot(m, luma);
    float lmin = min(lm, min(min(lnw, lne), min(lsw, lse)));
    float lmax = max(lm, max(max(lnw, lne), max(lsw, lse)));
    if (lmax - lmin < max(0.0625, lmax * 0.166)) { color = vec4(m, 1.0); return; }
    vec2 dir = vec2(-((lnw + lne) - (lsw + lse)), (lnw + lsw) - (lne + lse));
    float reduce = max((lnw + lne + lsw + lse) * 0.03125, 1.0 / 128.0);
    float rcp = 1.0 / (min(abs(dir.x), abs(dir.y)) + reduce);
    dir = clamp(dir * rcp, vec2(-8.0), vec2(8.0)) * inv;
    vec3 a = 0.5 * (texture(frame, p * inv + dir * (1.0 / 3.0 - 0.5)).rgb
                  + texture(frame, p * inv + dir * (2.0 / 3.0 - 0.5)).rgb);
    vec3 b = a * 0.5 + 0.25 * (texture(frame, p * inv + dir * -0.5).rgb + texture(frame, p * inv + dir * 0.5).rgb);
    float lb = dot(b, luma);
    color = vec4((lb < lmin || lb > lmax) ? a : b, 1.0);
}
"""


def heightfield(world: World, boxes: tuple[Box, ...], cell: float = HEIGHTFIELD_CELL) -> tuple[np.ndarray, tuple]:
    """The tallest top over each ``cell`` of the world's floor (rows along y), and its rectangle (x0, y0, x1, y1)."""
    from core.sim.meshes import WALL_DISPLAY_HEIGHT

    x0, y0 = world.x_min - 1.0, world.y_min - 1.0
    nx = math.ceil((world.x_max + 1.0 - x0) / cell)
    ny = math.ceil((world.y_max + 1.0 - y0) / cell)
    grid = np.zeros((ny, nx), dtype="f4")
    xs = x0 + (np.arange(nx) + 0.5) * cell
    ys = y0 + (np.arange(ny) + 0.5) * cell
    for box in boxes:
        top = max(box.sz, WALL_DISPLAY_HEIGHT) if box.kind == "wall" else box.sz
        c, s = math.cos(box.yaw), math.sin(box.yaw)
        r = math.hypot(box.sx, box.sy) / 2
        i0, i1 = np.searchsorted(xs, box.x - r), np.searchsorted(xs, box.x + r)
        j0, j1 = np.searchsorted(ys, box.y - r), np.searchsorted(ys, box.y + r)
        dx, dy = xs[None, i0:i1] - box.x, ys[j0:j1, None] - box.y
        inside = (np.abs(c * dx + s * dy) <= box.sx / 2) & (np.abs(-s * dx + c * dy) <= box.sy / 2)
        grid[j0:j1, i0:i1] = np.where(inside, np.maximum(grid[j0:j1, i0:i1], top), grid[j0:j1, i0:i1])
    return grid, (x0, y0, x0 + nx * cell, y0 + ny * cell)


def light_matrix(light: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """An orthographic view from the sun (direction ``light``) over the box lo-hi; its extent (m) and depth (m)."""
    centre = (lo + hi) / 2
    reach = float(np.linalg.norm(hi - lo))
    view = look_at(centre + light * reach, centre, np.array([0.0, 0.0, 1.0]))
    corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    cam = (view @ corners.T).T[:, :3]
    (left, bottom, n), (right, top, f) = cam.min(axis=0), cam.max(axis=0)
    near, far = -f - 0.5, -n + 0.5
    w, h = right - left, top - bottom
    ortho = np.eye(4)
    ortho[0, 0], ortho[1, 1], ortho[2, 2] = 2 / w, 2 / h, -2 / (far - near)
    ortho[0, 3], ortho[1, 3], ortho[2, 3] = -(right + left) / w, -(top + bottom) / h, -(far + near) / (far - near)
    return ortho @ view, np.array([w, h]), far - near


_BAKED: dict[str, np.ndarray] = {}  # this process's light maps by file name
_TEXTURES: dict[str, Any] = {}  # the materials' textures, kept for the process's next scene


def cache_dir() -> Path:
    return Path(tempfile.gettempdir()) / "mentalist-lightmaps"


class Scene:
    """One world (and any boxes added to it) on the GPU: its quads, textures and baked light."""

    def __init__(self, world: World, extra: tuple[Box, ...] = ()) -> None:
        from core.sim.renderer import LIGHT_DIRECTION
        from core.sim.scene import pack

        self.ctx = ctx = context()
        version()  # here, outside `with ctx`: its own `with` would leave no context current inside ours
        self.world, self.extra = world, tuple(extra)
        sets = world_quads(world, self.extra)
        corners = np.concatenate([q.corners for q in sets])
        atlas = pack(corners)
        light_uv = atlas.uv()
        self._light = np.asarray(LIGHT_DIRECTION, dtype=float) / np.linalg.norm(LIGHT_DIRECTION)
        self._resources: list[Any] = []
        with ctx:
            self._lightmap = self._bake(sets, corners, atlas)
            self._draw = self._program(_DRAW_VS, _DRAW_FS)
            self._draw["albedo"].value, self._draw["lightmap"].value = 0, 1
            rows, first = [], 0
            for q in sets:
                n = len(q.corners)
                tints = np.repeat(q.tints[:, None, :], 4, axis=1)
                rows.append((q.material, np.concatenate([q.corners, q.uv, light_uv[first : first + n], tints], axis=2)))
                first += n
            # The floor last: what the walls and furniture hide of it then fails the early depth test
            # instead of being shaded and drawn over (in a bookstore frame 1.24 fragments shaded a pixel, not 1.30).
            floor = world.material("floor")
            self._rows = [r for r in rows if r[0] != floor] + [r for r in rows if r[0] == floor]
            self._groups = self._draw_groups(self._draw)
            self._mark = self._program(_MARK_VS, _MARK_FS)
            edges = np.ascontiguousarray(world_edges(world, self.extra), dtype="f4")
            self._edges = self._keep(
                ctx.vertex_array(self._mark, [(self._keep(ctx.buffer(edges.tobytes())), "3f", "in_pos")])
            )
            quad = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype="f4")[None]  # at depth 0.5
            self._fxaa = self._program(_FULLSCREEN_VS, _FXAA_FS)
            self._fxaa["frame"].value = 0
            self._screen = self._vao(self._fxaa, quad, "2f", "in_pos")
        self._targets: dict[tuple[int, int], tuple[Any, Any, Any]] = {}

    def _keep(self, obj: Any) -> Any:
        self._resources.append(obj)
        return obj

    def _program(self, vs: str, fs: str) -> Any:
        return self._keep(self.ctx.program(vertex_shader=vs, fragment_shader=fs))

    def _vao(self, program: Any, quads: np.ndarray, fmt: str, *names: str) -> Any:
        """A vertex array of quads (n, 4, k): two triangles each, through an index buffer."""
        ctx = self.ctx
        vbo = self._keep(ctx.buffer(np.ascontiguousarray(quads, dtype="f4").tobytes()))
        base = np.arange(len(quads), dtype="i4")[:, None] * 4
        ibo = self._keep(ctx.buffer((base + np.array([0, 1, 2, 0, 2, 3], dtype="i4")).astype("i4").tobytes()))
        arrays = [(vbo, fmt, *names)]  # an input the program does not read is skipped (the benchmark's variants)
        return self._keep(ctx.vertex_array(program, arrays, index_buffer=ibo, index_element_size=4, skip_errors=True))

    def _draw_groups(self, program: Any) -> list[tuple[Any, Any]]:
        """The scene's faces through ``program``, a (texture, vertex array) pair per material, in drawing order."""
        fmt = ("3f 2f 2f 3f", "in_pos", "in_uv", "in_light", "in_tint")
        return [(self._texture(material), self._vao(program, quads, *fmt)) for material, quads in self._rows]

    def through(self, fragment_shader: str) -> tuple[Any, list[tuple[Any, Any]]]:
        """A program of ``fragment_shader`` (after :data:`DRAW_HEAD`, the scene pass's inputs) and the scene's
        draw groups through it; for the benchmark of the scene pass's parts (:mod:`bench.scene_parts`): set
        them as ``_draw`` and ``_groups`` to draw with it."""
        with self.ctx:
            program = self._program(_DRAW_VS, DRAW_HEAD + fragment_shader)
            for name, unit in (("albedo", 0), ("lightmap", 1)):
                if name in program:
                    program[name].value = unit
            return program, self._draw_groups(program)

    def _texture(self, name: str) -> Any:
        """The material's shipped texture with mipmaps (a white texel for flat colours), made once per process."""
        import moderngl

        ctx = self.ctx
        if name in _TEXTURES:
            return _TEXTURES[name]
        if name == FLAT:
            _TEXTURES[name] = ctx.texture((1, 1), 3, b"\xff\xff\xff")
            return _TEXTURES[name]
        from PIL import Image

        from core.sim.textures import material

        with Image.open(material(name).texture_file) as img:
            rgb = np.asarray(img.convert("RGB"))[::-1]  # row 0 is v = 0, the bottom (as OBJ texture coordinates)
        tex = ctx.texture((rgb.shape[1], rgb.shape[0]), 3, np.ascontiguousarray(rgb).tobytes())
        tex.build_mipmaps()
        tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        tex.repeat_x = tex.repeat_y = False
        _TEXTURES[name] = tex
        return tex

    def _bake(self, sets: list[Any], corners: np.ndarray, atlas: Any) -> Any:
        """The light-map texture: baked once per scene and machine, kept in a file named by its inputs.

        The bake is a function of the quads, the furniture's heights, the light and this module's
        constants on one GL driver, so a file of the same name holds the same texels (written once,
        renamed into place: processes that bake at the same time write the same bytes).
        """
        import moderngl

        normals = np.concatenate([q.normals for q in sets])
        grid, rect = heightfield(self.world, (*self.world.boxes, *self.extra))
        digest = hashlib.sha256()
        for part in (corners, normals, grid, atlas.tiles, np.asarray(atlas.size), self._light):
            digest.update(np.ascontiguousarray(part).tobytes())
        constants = (SUN_RGB, SKY_AMBIENT, GROUND_AMBIENT, SUN_RADIUS, SHADOW_MAP, AO_STRENGTH, _BAKE_FS)
        digest.update(repr((BAKE_VERSION, constants, version())).encode())
        path = cache_dir() / f"{digest.hexdigest()[:32]}.npy"
        data = _BAKED.get(path.name)
        if data is None and path.is_file():
            try:
                data = np.load(path, allow_pickle=False)
            except (OSError, ValueError):
                data = None  # a damaged file: bake again
        if data is None or data.shape != (atlas.size[1], atlas.size[0], 4):
            data = self._bake_on_gpu(corners, normals, grid, rect, atlas)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_name(f".{path.stem}.{os.getpid()}.npy")
                np.save(tmp, data, allow_pickle=False)
                os.replace(tmp, path)
            except OSError:
                pass  # no cache: the next scene bakes again
        _BAKED[path.name] = data
        lightmap = self._keep(self.ctx.texture(atlas.size, 4, data.tobytes(), dtype="f2"))
        lightmap.filter = (moderngl.LINEAR, moderngl.LINEAR)
        lightmap.repeat_x = lightmap.repeat_y = False
        return lightmap

    def _bake_on_gpu(
        self, corners: np.ndarray, normals: np.ndarray, grid: np.ndarray, rect: tuple, atlas: Any
    ) -> np.ndarray:
        """The light of every quad's tile (rows x columns x 4, float16): a shadow map from the sun, then a
        pass over the atlas."""
        import moderngl

        ctx = self.ctx
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        top = float(max(grid.max(), 0.1))
        lo = np.array([rect[0], rect[1], 0.0])
        hi = np.array([rect[2], rect[3], top])
        light_mvp, extent, depth = light_matrix(self._light, lo, hi)
        # The sun's view of every quad: the depth of the nearest surface per texel.
        shadow_prog = self._program(_SHADOW_VS, _SHADOW_FS)
        shadow_prog["light_mvp"].write(_mat(light_mvp))
        shadow_vao = self._vao(shadow_prog, corners, "3f", "in_pos")
        shadow_tex = self._keep(ctx.texture((SHADOW_MAP, SHADOW_MAP), 1, dtype="f4"))
        shadow_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        shadow_tex.repeat_x = shadow_tex.repeat_y = False
        shadow_fbo = self._keep(
            ctx.framebuffer([shadow_tex], self._keep(ctx.depth_renderbuffer((SHADOW_MAP, SHADOW_MAP))))
        )
        shadow_fbo.use()
        shadow_fbo.clear(1.0, 1.0, 1.0, 1.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"  # the context's state is shared: a frame drawn before leaves its own
        shadow_vao.render(moderngl.TRIANGLES)
        # The atlas: each tile drawn half a texel beyond its corner texels' centres, so every texel is covered.
        heights = self._keep(
            ctx.texture((grid.shape[1], grid.shape[0]), 1, np.ascontiguousarray(grid).tobytes(), dtype="f4")
        )
        heights.filter = (moderngl.NEAREST, moderngl.NEAREST)
        heights.repeat_x = heights.repeat_y = False
        x, y, w, h = (atlas.tiles[:, k, None].astype(float) for k in range(4))
        texel = np.stack(
            [np.concatenate([x, x + w, x + w, x], axis=1), np.concatenate([y, y, y + h, y + h], axis=1)], axis=-1
        )
        a = (np.array([-0.5, 0.5, 0.5, -0.5])[None, :] + np.array([0, 1, 1, 0])[None, :] * (w - 1)) / (w - 1)
        b = (np.array([-0.5, -0.5, 0.5, 0.5])[None, :] + np.array([0, 0, 1, 1])[None, :] * (h - 1)) / (h - 1)
        origin, across, up = corners[:, 0], corners[:, 1] - corners[:, 0], corners[:, 3] - corners[:, 0]
        world_pos = origin[:, None] + a[..., None] * across[:, None] + b[..., None] * up[:, None]
        rows = np.concatenate([texel, world_pos, np.repeat(normals[:, None, :], 4, axis=1)], axis=2)
        bake = self._program(_BAKE_VS, _BAKE_FS)
        bake_vao = self._vao(bake, rows, "2f 3f 3f", "in_texel", "in_pos", "in_normal")
        values = {
            "atlas": tuple(float(v) for v in atlas.size),
            "light_extent": tuple(float(v) for v in extent),
            "light_depth": float(depth),
            "light_dir": tuple(float(v) for v in self._light),
            "sun": SUN_RGB,
            "sky": SKY_AMBIENT,
            "ground": GROUND_AMBIENT,
            "sun_radius": SUN_RADIUS,
            "height_rect": (rect[0], rect[1], 1.0 / (rect[2] - rect[0]), 1.0 / (rect[3] - rect[1])),
            "ao_strength": AO_STRENGTH,
            "shadow_depth": 0,
            "heights": 1,
        }
        for key, value in values.items():
            bake[key].value = value
        bake["light_mvp"].write(_mat(light_mvp))
        lightmap = self._keep(ctx.texture(atlas.size, 4, dtype="f2"))
        lightmap.filter = (moderngl.LINEAR, moderngl.LINEAR)
        lightmap.repeat_x = lightmap.repeat_y = False
        fbo = self._keep(ctx.framebuffer([lightmap]))
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 1.0)
        ctx.disable(moderngl.DEPTH_TEST)
        shadow_tex.use(0)
        heights.use(1)
        bake_vao.render(moderngl.TRIANGLES)
        data = np.frombuffer(fbo.read(components=4, dtype="f2"), dtype=np.float16).reshape(
            atlas.size[1], atlas.size[0], 4
        )
        for obj in (bake_vao, bake, fbo, lightmap, heights, shadow_fbo, shadow_tex, shadow_vao, shadow_prog):
            self._resources.remove(obj)
            obj.release()
        return data.copy()

    def _target(self, width: int, height: int) -> tuple[Any, Any, Any]:
        """The frame buffers of one image size: the scene's (colour texture + depth) and the output's
        (colour + the edge mark's depth)."""
        import moderngl

        if (width, height) not in self._targets:
            ctx = self.ctx
            colour = self._keep(ctx.texture((width, height), 4))
            colour.filter = (moderngl.LINEAR, moderngl.LINEAR)
            colour.repeat_x = colour.repeat_y = False
            scene = self._keep(ctx.framebuffer([colour], self._keep(ctx.depth_renderbuffer((width, height)))))
            out = self._keep(
                ctx.framebuffer(
                    [self._keep(ctx.renderbuffer((width, height), 4))],
                    self._keep(ctx.depth_renderbuffer((width, height))),  # the edge mark
                )
            )
            self._targets[(width, height)] = (scene, colour, out)
        return self._targets[(width, height)]

    def render(self, view: np.ndarray, proj: np.ndarray, width: int, height: int) -> np.ndarray:
        """The RGB image (height x width x 3, uint8, row 0 at the top) through ``view`` and ``proj``
        (4x4, row-major)."""
        with self.ctx:
            self._scene_pass(view, proj, width, height)
            if not FXAA:
                return self._read(width, height, 0)
            self._copy_pass(width, height)
            self._mark_pass(view, proj, width, height)
            self._fxaa_pass(width, height)
            return self._read(width, height)

    def _scene_pass(self, view: np.ndarray, proj: np.ndarray, width: int, height: int) -> None:
        """The textured, lit scene into the colour texture of this size, upside down (top row first)."""
        import moderngl

        ctx = self.ctx
        scene = self._target(width, height)[0]
        scene.use()
        scene.clear(*SKY_RGB, 1.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)  # back faces unseen, as the EGL plugin draws
        ctx.front_face = "cw"  # the mirror turns every face's winding
        ctx.depth_func = "<"
        self._draw["mvp"].write(_mat(MIRROR @ proj @ view))
        self._lightmap.use(1)
        for texture, vao in self._groups:
            texture.use(0)
            vao.render(moderngl.TRIANGLES)
        ctx.front_face = "ccw"

    def _copy_pass(self, width: int, height: int) -> None:
        """The scene's colour into the output (a blit: llvmpipe copies the memory)."""
        scene, _, out = self._target(width, height)
        self.ctx.copy_framebuffer(out, scene)

    def _mark_pass(self, view: np.ndarray, proj: np.ndarray, width: int, height: int) -> None:
        """The edge mark into the output's depth (its colour untouched): every box edge a wide line at
        depth 0 (hidden ones too: the filter leaves a pixel with no edge as it is), the rest at 1."""
        import moderngl

        ctx = self.ctx
        out = self._target(width, height)[2]
        out.use()
        out.color_mask = (False, False, False, False)
        out.clear(depth=1.0)
        ctx.disable(moderngl.CULL_FACE)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "1"
        ctx.line_width = EDGE_WIDTH
        self._mark["mvp"].write(_mat(MIRROR @ proj @ view))
        self._edges.render(moderngl.LINES)
        out.color_mask = (True, True, True, True)
        out.use()  # moderngl sets a framebuffer's colour mask in GL when it is bound

    def _fxaa_pass(self, width: int, height: int) -> None:
        """The filter over the marked pixels (after :meth:`_mark_pass`, into the same output)."""
        import moderngl

        ctx = self.ctx
        self._target(width, height)[1].use(0)
        self._fxaa["inv"].value = (1.0 / width, 1.0 / height)
        ctx.disable(moderngl.CULL_FACE)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = ">="  # the quad's 0.5 passes where the mark's 0 is
        self._screen.render(moderngl.TRIANGLES)

    def _read(self, width: int, height: int, which: int = 2) -> np.ndarray:
        """The RGB image of the output (``which`` 2) or of the scene pass (0), rows top first (drawn mirrored)."""
        image = np.empty((height, width, 3), dtype=np.uint8)
        self._target(width, height)[which].read_into(image, components=3, alignment=1)
        return image

    def pass_costs(self, view: np.ndarray, proj: np.ndarray, width: int, height: int, repeat: int = 20) -> dict:
        """CPU milliseconds of each pass of a frame through ``view`` and ``proj`` (the mean of ``repeat``,
        each pass finished before its clock stops; the process's CPU, llvmpipe's threads included), and
        two floors of this driver: a clear with its read-back, and one full-screen pass of one texel
        fetch a pixel. For the benchmark: where a frame's time goes, and how low it could go."""
        import time

        import moderngl

        ctx = self.ctx
        self.render(view, proj, width, height)  # compiles every shader variant first (outside `with ctx`: its own)
        with ctx:
            _, colour, out = self._target(width, height)
            copy = self._program(_FULLSCREEN_VS, _COPY_FS)
            quad = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype="f4")[None]
            copy_quad = self._vao(copy, quad, "2f", "in_pos")

            def clear_read() -> None:
                out.use()
                out.clear(*SKY_RGB, 1.0, depth=1.0)
                self._read(width, height)

            def one_fetch() -> None:
                out.use()
                ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
                colour.use(0)
                copy_quad.render(moderngl.TRIANGLES)

            steps = {
                "clear + read-back (floor)": clear_read,
                "full-screen pass, one texel fetch a pixel (floor)": one_fetch,
                "scene pass (albedo x light map)": lambda: self._scene_pass(view, proj, width, height),
                "copy into the output (blit)": lambda: self._copy_pass(width, height),
                "edge mark (box edges as lines)": lambda: self._mark_pass(view, proj, width, height),
                "FXAA pass (marked pixels only)": lambda: self._fxaa_pass(width, height),
                "read-back RGB": lambda: self._read(width, height),
            }
            spent = dict.fromkeys(steps, 0.0)
            for _ in range(repeat):
                for name, step in steps.items():
                    ctx.finish()
                    t0 = time.process_time()
                    step()
                    ctx.finish()
                    spent[name] += time.process_time() - t0
            for obj in (copy_quad, copy):
                self._resources.remove(obj)
                obj.release()
        t0 = time.process_time()
        for _ in range(repeat):
            self.render(view, proj, width, height)
        whole = time.process_time() - t0
        costs = {name: 1000 * value / repeat for name, value in spent.items()}
        costs["whole frame (render)"] = 1000 * whole / repeat
        return costs

    def close(self) -> None:
        """Release this scene's GL objects (the context stays for the process's next scene)."""
        with self.ctx:
            for obj in reversed(self._resources):
                obj.release()
        self._resources.clear()
        self._targets.clear()


__all__ = ["BAKE_VERSION", "GLUnavailable", "Scene", "context", "look_at", "perspective", "probe", "version"]
