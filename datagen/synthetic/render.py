"""Headless pyrender wrapper: exact planar depth, exact instance ids, shaded RGB.

Intrinsics mapping (derived from ``pyrender.IntrinsicsCamera.get_projection_matrix``, 0.1.45).
For an OpenCV camera point (X, Y, Z), Z > 0, the OpenGL camera point is (X, -Y, -Z) and pyrender's
matrix gives, after the perspective divide and the viewport transform,

    x_win = fx X / Z + cx'            y_win = H - fy Y / Z - cy'        (window origin bottom-left)

OpenGL samples pixel (i, j) at its centre (i + 0.5, j + 0.5) and pyrender flips the rows on read-out
(row r = H - 1 - j), so the pixel at column i, row r sees the ray with

    i = fx X / Z + cx' - 0.5          r = fy Y / Z + cy' - 0.5.

OpenCV's convention is i = fx X / Z + cx, r = fy Y / Z + cy, hence **cx' = cx + 0.5 and
cy' = cy + 0.5** (:func:`pyrender_intrinsics`). The test suite proves it on a tilted plane (median
relative depth error ~2e-6, fitted sub-pixel shift < 0.01 px; unshifted intrinsics give a fitted shift
of 0.5 px and ~1% error).

Depth and ids come from pyrender's segmentation pass, never from the colour pass: pyrender renders
colour into a 4x multisampled framebuffer with GL_MULTISAMPLE on, and resolving its depth buffer
(a GL_NEAREST blit) returns one sub-sample that is not at the pixel centre (about 1e-3 relative
depth error on a tilted plane even with the right intrinsics). The segmentation pass disables
GL_MULTISAMPLE, so every sub-sample holds the pixel-centre value; its flat colours encode
instance ids exactly (id = R + 256 G) and its depth buffer is the one the ids were depth-tested
with, so ids and depth agree per pixel by construction. pyrender culls back faces in that pass
whatever the material says, so every mesh here is closed or one-sided and wound outward, and all
materials are single-sided so the colour pass culls the same faces.

Renderer: one ``OffscreenRenderer`` per process, resized to each call's (width, height) (pyrender
recreates its framebuffer when the size changes; nothing else is size-specific) and deleted at exit.
One renderer rather than one per size, because pyrender's EGL ``delete`` calls ``eglTerminate`` on
the display shared by all contexts, so deleting (or garbage-collecting) any one renderer invalidates
every other; and because pyrender binds a mesh to a single GL context. Code in the same process
must therefore not create and drop its own pyrender ``OffscreenRenderer`` s; render through
:func:`get_offscreen_renderer` instead.

Processes: Mesa's llvmpipe does not survive ``fork``: a child forked after its parent created a GL
context hangs in its first GL call, even if the parent deleted its renderers first. Rendering in
such a child raises RuntimeError instead; use the ``spawn`` or ``forkserver`` start method for
worker pools that render (children forked before any rendering are fine).
"""

from __future__ import annotations

import atexit
import os
from dataclasses import dataclass

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402

# numpy 2 removed the ``np.infty`` alias; pyrender 0.1.45 still uses it in ``Mesh.bounds`` (reached
# through ``Scene.bounds`` / ``Scene.scale`` / ``Scene.centroid``, e.g. for directional-light shadows).
# Restore the alias in this one place rather than patching pyrender.
if not hasattr(np, "infty"):
    np.infty = np.inf

import pyrender  # noqa: E402

from datagen.geometry import opencv_to_opengl_world_from_cam  # noqa: E402
from datagen.synthetic.meshes import TexturedMesh  # noqa: E402

__all__ = [
    "ZNEAR",
    "ZFAR",
    "SKY_RGB",
    "RenderedView",
    "pyrender_intrinsics",
    "get_offscreen_renderer",
    "close_renderer",
    "GLScene",
    "encode_seg_color",
    "decode_seg",
]

ZNEAR = 0.05  # metres
ZFAR = 100.0  # metres
SKY_RGB = (0.55, 0.70, 0.90)  # background colour of the RGB pass (depth 0 there)
AMBIENT = (0.45, 0.45, 0.45)
LIGHT_INTENSITY = 2.5  # directional light, lux-like units of pyrender
LIGHT_DIRECTION = np.array([0.35, 0.25, -0.9])  # world direction the light travels (down, slanted)


@dataclass
class RenderedView:
    """One rendering: rgb (H, W, 3) uint8; depth_z (H, W) float32 planar metres, 0 = nothing hit;
    inst (H, W) uint16 instance id (0 = static world or sky; sky is where depth_z == 0)."""

    rgb: np.ndarray
    depth_z: np.ndarray
    inst: np.ndarray


def pyrender_intrinsics(K_pix: np.ndarray) -> tuple[float, float, float, float]:
    """(fx, fy, cx', cy') for ``pyrender.IntrinsicsCamera`` from an OpenCV K (3, 3) without skew:
    cx' = cx + 0.5, cy' = cy + 0.5 (derivation in the module docstring)."""
    K = np.asarray(K_pix, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K_pix: expected shape (3, 3), got {K.shape}")
    if K[0, 1] != 0.0 or K[1, 0] != 0.0 or tuple(K[2]) != (0.0, 0.0, 1.0):
        raise ValueError(f"K_pix: pyrender supports a pinhole K without skew, got {K.tolist()}")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise ValueError(f"K_pix: focal lengths must be > 0, got fx={K[0, 0]}, fy={K[1, 1]}")
    return float(K[0, 0]), float(K[1, 1]), float(K[0, 2] + 0.5), float(K[1, 2] + 0.5)


# ----------------------------------------------------------------------------------------------------
# The process's offscreen renderer
# ----------------------------------------------------------------------------------------------------

_RENDERER: list = [None]  # [pyrender.OffscreenRenderer | None]
_GL_PID: list = [None]  # the process that created the GL context (None: none yet)


def get_offscreen_renderer(width: int, height: int) -> pyrender.OffscreenRenderer:
    """The process's renderer, sized width x height (created on first use)."""
    if _GL_PID[0] is None:
        _GL_PID[0] = os.getpid()
    elif _GL_PID[0] != os.getpid():
        raise RuntimeError(
            "datagen.synthetic cannot render in a process forked after its parent used OpenGL (Mesa "
            "hangs); start worker processes with the 'spawn' or 'forkserver' method"
        )
    r = _RENDERER[0]
    if r is None:
        r = _RENDERER[0] = pyrender.OffscreenRenderer(viewport_width=int(width), viewport_height=int(height))
    else:
        r.viewport_width, r.viewport_height = int(width), int(height)
    return r


def close_renderer() -> None:
    """Delete the process's renderer (GL context and everything uploaded to it); runs at exit. A later
    render creates a new one (meshes are uploaded again)."""
    r, _RENDERER[0] = _RENDERER[0], None
    if r is None or _GL_PID[0] != os.getpid():
        return  # inherited through fork: the context is the parent's, never delete it here
    try:
        r.delete()  # also resets the GL state of every mesh it held, so they can be uploaded again
    except Exception:  # noqa: BLE001 - at interpreter exit EGL may already be gone; nothing to free then
        pass


atexit.register(close_renderer)


# ----------------------------------------------------------------------------------------------------
# Segmentation colours
# ----------------------------------------------------------------------------------------------------


def encode_seg_color(inst_id: int) -> tuple[int, int, int]:
    """Flat colour (R, G, B) 0..255 encoding an instance id 0..65535 (id = R + 256 G)."""
    if not 0 <= inst_id <= 0xFFFF:
        raise ValueError(f"instance id must be in [0, 65535], got {inst_id}")
    return (inst_id & 0xFF, (inst_id >> 8) & 0xFF, 0)


def decode_seg(seg_rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 segmentation colours -> (H, W) uint16 instance ids."""
    return (seg_rgb[..., 0].astype(np.uint16) | (seg_rgb[..., 1].astype(np.uint16) << 8)).astype(np.uint16)


# ----------------------------------------------------------------------------------------------------
# A pyrender scene for one image size
# ----------------------------------------------------------------------------------------------------


class GLScene:
    """pyrender meshes of one scene, rendered by the process's renderer at any size.

    Meshes are registered under a key with an instance id; ``set_pose`` moves one (rigid objects),
    ``set_mesh`` with the same key replaces it (deforming objects; materials and textures are kept, so
    only the vertices are uploaded again).
    """

    def __init__(self):
        self._scene = pyrender.Scene(bg_color=(*SKY_RGB, 1.0), ambient_light=AMBIENT)
        self._camera = pyrender.IntrinsicsCamera(1.0, 1.0, 0.0, 0.0, znear=ZNEAR, zfar=ZFAR)
        self._camera_node = self._scene.add(self._camera, pose=np.eye(4))
        d = LIGHT_DIRECTION / np.linalg.norm(LIGHT_DIRECTION)
        # a directional light shines along its node's -z axis
        z = -d
        x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        light_pose = np.eye(4)
        light_pose[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
        self._scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=LIGHT_INTENSITY), pose=light_pose)
        self._nodes: dict[object, pyrender.Node] = {}
        self._ids: dict[object, int] = {}
        self._materials: dict[tuple[object, int], pyrender.MetallicRoughnessMaterial] = {}

    def _material(self, key: object, i: int, texture: np.ndarray) -> pyrender.MetallicRoughnessMaterial:
        m = self._materials.get((key, i))
        if m is None:
            tex = pyrender.Texture(source=np.ascontiguousarray(texture), source_channels="RGB")
            m = pyrender.MetallicRoughnessMaterial(
                baseColorTexture=tex, metallicFactor=0.0, roughnessFactor=1.0, doubleSided=False
            )
            self._materials[(key, i)] = m
        return m

    def set_mesh(
        self,
        key: object,
        inst_id: int,
        meshes: list[TexturedMesh],
        vertices: list[np.ndarray] | None = None,
        pose: np.ndarray | None = None,
    ) -> None:
        """Add or replace the mesh under ``key``: parts ``meshes`` (one primitive each), optionally with
        replacement ``vertices`` per part (same topology), placed at ``pose`` (4, 4) world_from_object."""
        encode_seg_color(inst_id)  # validates the id
        prims = []
        for i, m in enumerate(meshes):
            V = m.vertices if vertices is None else vertices[i]
            prims.append(
                pyrender.Primitive(
                    positions=np.asarray(V, dtype=np.float32),
                    normals=m.normals(V).astype(np.float32),
                    texcoord_0=np.asarray(m.uv, dtype=np.float32),
                    indices=np.asarray(m.faces, dtype=np.uint32),
                    material=self._material(key, i, m.texture),
                    mode=pyrender.constants.GLTF.TRIANGLES,
                )
            )
        old = self._nodes.pop(key, None)
        if old is not None:
            self._scene.remove_node(old)  # its GL buffers are freed by the renderer at the next render
        node = self._scene.add(pyrender.Mesh(primitives=prims), pose=np.eye(4) if pose is None else pose)
        self._nodes[key] = node
        self._ids[key] = int(inst_id)

    def set_pose(self, key: object, pose: np.ndarray) -> None:
        """Move the mesh under ``key`` to world_from_object ``pose`` (4, 4)."""
        self._scene.set_pose(self._nodes[key], pose=np.asarray(pose, dtype=np.float64))

    def render(self, world_from_cam: np.ndarray, K_pix: np.ndarray, width: int, height: int) -> RenderedView:
        """Render width x height from an OpenCV camera: world_from_cam (4, 4) camera-to-world, K_pix
        (3, 3)."""
        fx, fy, cx, cy = pyrender_intrinsics(K_pix)
        self._camera.fx, self._camera.fy, self._camera.cx, self._camera.cy = fx, fy, cx, cy
        self._scene.set_pose(self._camera_node, pose=opencv_to_opengl_world_from_cam(world_from_cam))
        r = get_offscreen_renderer(width, height)
        rgb, _ = r.render(self._scene, flags=pyrender.RenderFlags.NONE)
        seg_map = {node: encode_seg_color(self._ids[k]) for k, node in self._nodes.items()}
        seg, depth = r.render(self._scene, flags=pyrender.RenderFlags.SEG, seg_node_map=seg_map)
        depth = np.ascontiguousarray(depth, dtype=np.float32)
        inst = decode_seg(seg)
        inst[depth <= 0] = 0
        depth[depth < 0] = 0.0
        return RenderedView(rgb=np.ascontiguousarray(rgb[..., :3], dtype=np.uint8), depth_z=depth, inst=inst)
