"""Headless rendering with moderngl on Mesa's llvmpipe through EGL.

One pass draws the room, the body and the object with flat Lambert shading into an RGBA
target (the surface id in alpha) and a float target holding the camera depth z in metres;
a second pass draws the object alone into a one-byte target for its unoccluded silhouette. Vertices come in the
OpenCV camera frame and are projected with the pinhole intrinsics, so pixels match
``geometry.project`` exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vistracker_ros.errors import VistrackerError
from vistracker_ros.geometry import CameraIntrinsics

__all__ = ["ID_BACKGROUND", "ID_BODY", "ID_OBJECT", "Frame", "Mesh", "Renderer", "RenderError"]

ID_BACKGROUND, ID_BODY, ID_OBJECT = 0, 1, 2
_NEAR, _FAR = 0.05, 60.0

_VERTEX = """
#version 330
uniform mat4 proj;
in vec3 in_pos;
in vec3 in_color;
out vec3 v_pos;
out vec3 v_color;
void main() {
    v_pos = in_pos;
    v_color = in_color;
    gl_Position = proj * vec4(in_pos, 1.0);
}
"""
_FRAGMENT = """
#version 330
uniform vec3 light_dir;   // towards the light, camera frame
uniform float ambient;
uniform float surface_id;
uniform int alone;           // 1: write the id into red (the object-alone pass)
in vec3 v_pos;
in vec3 v_color;
layout(location = 0) out vec4 out_color;   // RGB, surface id / 255 in alpha
layout(location = 1) out float out_depth;  // camera z, metres
void main() {
    vec3 n = normalize(cross(dFdx(v_pos), dFdy(v_pos)));
    if (dot(n, -v_pos) < 0.0) n = -n;   // two-sided
    float diffuse = max(dot(n, normalize(light_dir)), 0.0);
    out_color = vec4(v_color * (ambient + (1.0 - ambient) * diffuse), surface_id / 255.0);
    out_depth = v_pos.z;
    if (alone == 1) out_color = vec4(surface_id / 255.0);
}
"""


class RenderError(VistrackerError, RuntimeError):
    """No OpenGL context could be created (missing EGL/Mesa packages)."""


@dataclass
class Mesh:
    """Triangles in the camera frame: vertices (V, 3) metres, faces (F, 3), colours (V, 3) in [0, 1]."""

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    surface_id: int


@dataclass
class Frame:
    """color (H, W, 3) uint8 RGB, depth (H, W) float32 metres (inf: nothing), ids (H, W) uint8,
    object_alone (H, W) bool: the object's silhouette without occluders."""

    color: np.ndarray
    depth: np.ndarray
    ids: np.ndarray
    object_alone: np.ndarray


def projection_matrix(k: CameraIntrinsics) -> np.ndarray:
    """Column-major-ready (4, 4) OpenGL projection of the OpenCV pinhole camera.

    Rows are not flipped: image row v maps to framebuffer row v, so a read-back buffer is
    already in image order (top row first).
    """
    w, h = k.width, k.height
    a = (_FAR + _NEAR) / (_FAR - _NEAR)
    b = -2 * _FAR * _NEAR / (_FAR - _NEAR)
    return np.array([
        [2 * k.fx / w, 0.0, 2 * k.cx / w - 1, 0.0],
        [0.0, 2 * k.fy / h, 2 * k.cy / h - 1, 0.0],
        [0.0, 0.0, a, b],
        [0.0, 0.0, 1.0, 0.0],
    ], np.float32)


class Renderer:
    """Renders frames of one image size; reuse it for a whole sequence."""

    def __init__(self, width: int, height: int) -> None:
        import moderngl

        try:
            self.ctx = moderngl.create_standalone_context(backend="egl")
        except Exception as exc:
            raise RenderError(
                "cannot create a headless OpenGL context through EGL; install the Debian packages "
                f"libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri ({exc})") from exc
        self.width, self.height = width, height
        self.program = self.ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        self._color = self.ctx.renderbuffer((width, height), components=4)
        self._z = self.ctx.renderbuffer((width, height), components=1, dtype="f4")
        self._depth = self.ctx.depth_renderbuffer((width, height))
        self.fbo = self.ctx.framebuffer(color_attachments=[self._color, self._z], depth_attachment=self._depth)
        # The object-alone pass only needs ids: one byte per pixel to read back.
        self._alone = self.ctx.renderbuffer((width, height), components=1)
        self._alone_depth = self.ctx.depth_renderbuffer((width, height))
        self.alone_fbo = self.ctx.framebuffer(color_attachments=[self._alone], depth_attachment=self._alone_depth)
        self.ctx.enable(self.ctx.DEPTH_TEST)
        self._static: list = []

    def set_static(self, meshes: list[Mesh]) -> None:
        """Geometry that stays put in the camera frame for the whole sequence (the room)."""
        for vao, *_ in self._static:
            vao.release()
        self._static = [self._vao(m) for m in meshes]

    def _vao(self, mesh: Mesh):
        tris = np.asarray(mesh.faces, np.int64).reshape(-1)
        data = np.concatenate([np.asarray(mesh.vertices, np.float32), np.asarray(mesh.colors, np.float32)], 1)
        vbo = self.ctx.buffer(np.ascontiguousarray(data[tris]).tobytes())
        vao = self.ctx.vertex_array(self.program, [(vbo, "3f 3f", "in_pos", "in_color")])
        return vao, vbo, mesh.surface_id

    def _draw(self, items) -> None:
        for vao, _, sid in items:
            self.program["surface_id"].value = float(sid)
            vao.render()

    def render(self, intrinsics: CameraIntrinsics, meshes: list[Mesh], light_dir, ambient: float) -> Frame:
        if (intrinsics.width, intrinsics.height) != (self.width, self.height):
            raise ValueError(f"intrinsics are for {intrinsics.width}x{intrinsics.height}, "
                             f"the renderer for {self.width}x{self.height}")
        self.program["proj"].write(projection_matrix(intrinsics).T.copy().tobytes())
        self.program["light_dir"].value = tuple(float(x) for x in light_dir)
        self.program["ambient"].value = float(ambient)
        dynamic = [self._vao(m) for m in meshes]
        try:
            self.fbo.use()
            self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            self._draw(self._static + dynamic)
            shape = (self.height, self.width)
            rgba = np.frombuffer(self.fbo.read(components=4, attachment=0), np.uint8).reshape(*shape, 4)
            z = np.frombuffer(self.fbo.read(components=1, attachment=1, dtype="f4"), np.float32).reshape(shape)
            ids = rgba[..., 3].copy()
            depth = np.where(z > 0, z, np.inf).astype(np.float32)
            color = rgba[..., :3]
            # The object alone: its red channel holds the ids.
            self.alone_fbo.use()
            self.alone_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            self.program["alone"].value = 1
            self._draw([d for d in dynamic if d[2] == ID_OBJECT])
            self.program["alone"].value = 0
            alone = np.frombuffer(self.alone_fbo.read(components=1), np.uint8).reshape(shape)
            object_alone = alone == ID_OBJECT
        finally:
            for vao, vbo, _ in dynamic:
                vao.release()
                vbo.release()
        return Frame(color=color.copy(), depth=depth, ids=ids, object_alone=object_alone)

    def release(self) -> None:
        self.ctx.release()
