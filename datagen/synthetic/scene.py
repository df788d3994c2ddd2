"""Synthetic dynamic scenes with exact ground truth: :class:`SceneModel` (geometry and motion, renderable
from any camera at any frame time), :class:`SyntheticScene` (one camera's video of it) and
:func:`generate_scene`.

World frame: metres, z up, ground plane z = 0. Cameras: ``world_from_cam`` (4, 4) camera-to-world with
OpenCV axes; ``K_pix`` (3, 3) with pixel (col, row) centred at (col, row). Frame t is at time
t / fps seconds; frame arguments may be fractional (motion is analytic in time). Instance ids: 0 =
static world, rigid objects 1..R, deforming objects R+1..R+N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from datagen.geometry import check_rigid, make_K, rigid_scene_flow, transform_points, unproject_depth_z
from datagen.synthetic.config import MAX_OBJECTS, SceneConfig
from datagen.synthetic.meshes import (
    TexturedMesh,
    box_mesh,
    concat_meshes,
    cylinder_mesh,
    grid_surface,
    procedural_texture,
    sample_texture,
    sphere_mesh,
    tube_rest_mesh,
    weld_index,
)
from datagen.synthetic.motion import BlobDeformation, CameraPath, RigidMotion, TubeDeformation, axis_angle_to_rotmat
from datagen.synthetic.raycast import raycast_camera_pixels
from datagen.synthetic.render import GLScene, RenderedView
from datagen.synthetic.tracks import OCCLUSION_REL_MARGIN, Tracks, depth_visibility, project_tracks

__all__ = ["SceneModel", "SyntheticScene", "generate_scene"]

# Independent random streams (np.random.default_rng((seed, stream))): changing the number of objects
# leaves the background and the camera of a seed unchanged.
_STREAM_BACKGROUND, _STREAM_CAMERA, _STREAM_LAYOUT = 1, 2, 3
_STREAM_OBJECT, _STREAM_TRACKS = 1000, 5000

_SLOT_SPACING = 1.6  # metres between object slots (4 x 4 grid in the camera-facing frame)
_MAX_OFFSET = 0.25  # rigid objects wander at most this far from their slot (x, y)
_STATIC_TRACK_RADIUS = 7.0  # static tracks are drawn among vertices this close (horizontally) to the centre


def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng((seed, stream))


def _placed(mesh: TexturedMesh, yaw: float, centre) -> TexturedMesh:
    """Copy of ``mesh`` rotated about z by ``yaw`` and translated to ``centre`` (rigid: winding kept)."""
    T = np.eye(4)
    T[:3, :3] = axis_angle_to_rotmat(np.array([0.0, 0.0, 1.0]), yaw)
    T[:3, 3] = centre
    return TexturedMesh(transform_points(T, mesh.vertices), mesh.faces, mesh.uv, mesh.texture, mesh.weld, mesh.smooth)


def _ground(rng: np.random.Generator, size: float = 20.0, n: int = 32) -> TexturedMesh:
    s = np.linspace(-size / 2, size / 2, n + 1)
    X, Y = np.meshgrid(s, s, indexing="ij")  # d/dx x d/dy = +z: faces up
    P = np.stack([X, Y, np.zeros_like(X)], axis=-1)
    V, F, UV = grid_surface(P, np.stack([X / 2.0, Y / 2.0], axis=-1))  # texture repeats every 2 m
    tex = procedural_texture(rng, 512, checks=8, base_rgb=rng.uniform([0.45, 0.4, 0.3], [0.8, 0.75, 0.6]))
    return TexturedMesh(V, F, UV, tex, weld_index(V), smooth=False)


class SceneModel:
    """Geometry and motion of a scene, deterministic in ``cfg.seed``; no rendering state beyond a
    private cache of its pyrender meshes (dropped when pickled)."""

    def __init__(self, cfg: SceneConfig):
        if not isinstance(cfg, SceneConfig):
            raise TypeError(f"cfg: expected SceneConfig, got {type(cfg).__name__}")
        self.cfg = cfg
        self.num_frames = cfg.num_frames
        self.fps = cfg.fps
        self.timestamps = np.arange(cfg.num_frames, dtype=np.float64) / cfg.fps
        self.rigid_ids = list(range(1, cfg.num_rigid + 1))
        self.nonrigid_ids = list(range(cfg.num_rigid + 1, cfg.num_rigid + cfg.num_nonrigid + 1))
        self.instance_kinds: dict[int, str] = {0: "static"}

        cam_rng = _rng(cfg.seed, _STREAM_CAMERA)
        azimuth = float(cam_rng.uniform(0.0, 2 * np.pi))
        self._camera_path = CameraPath.sample(
            cam_rng, azimuth, extra_radius=0.0 if cfg.num_rigid + cfg.num_nonrigid <= 4 else 1.6
        )
        # scene frame aligned with the camera's mean viewing direction: radial axis toward the camera
        radial = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        tangent = np.array([-np.sin(azimuth), np.cos(azimuth), 0.0])

        self._static_parts = self._build_background(_rng(cfg.seed, _STREAM_BACKGROUND), azimuth, radial, tangent)
        self._static_vertices, self._static_faces = concat_meshes(self._static_parts)

        # object slots: 4 x 4 grid (radial, tangent), nearest the centre first (random tie-break)
        lay = _rng(cfg.seed, _STREAM_LAYOUT)
        g = (np.arange(4) - 1.5) * _SLOT_SPACING
        slots = np.array([a * radial + b * tangent for a in g for b in g])[:, :2]
        order = np.lexsort((lay.random(len(slots)), np.round(np.linalg.norm(slots, axis=1), 6)))
        chosen = slots[order[: cfg.num_rigid + cfg.num_nonrigid]]
        chosen = chosen[lay.permutation(len(chosen))]
        assert len(slots) >= MAX_OBJECTS

        self._rigid_mesh: dict[int, TexturedMesh] = {}
        self._rigid_motion: dict[int, RigidMotion] = {}
        for i, k in enumerate(self.rigid_ids):
            self._build_rigid(k, _rng(cfg.seed, _STREAM_OBJECT + k), chosen[i])
        self._nonrigid_mesh: dict[int, TexturedMesh] = {}
        self._nonrigid_rest: dict[int, np.ndarray] = {}
        self._nonrigid_motion: dict[int, TubeDeformation | BlobDeformation] = {}
        for j, k in enumerate(self.nonrigid_ids):
            self._build_nonrigid(k, j, _rng(cfg.seed, _STREAM_OBJECT + k), chosen[cfg.num_rigid + j])

        self._track_groups = self._choose_tracks()
        self._gl: GLScene | None = None

    # ------------------------------------------------------------------------------------------------
    # construction
    # ------------------------------------------------------------------------------------------------

    @staticmethod
    def _build_background(rng, azimuth, radial, tangent) -> list[TexturedMesh]:
        """Ground (20 x 20 m), a back wall and a side wall opposite the camera, and a few boxes. The
        walls are low enough that the sky shows above them, and the ground ends, so some pixels see
        nothing (depth 0)."""
        parts = [_ground(rng)]

        def tex():
            return procedural_texture(rng, 256, checks=int(rng.integers(4, 10)))

        back = box_mesh((0.3, 9.0, 2.2), tex(), n=8, texel_metres=1.5)
        parts.append(_placed(back, azimuth, -5.5 * radial + np.array([0, 0, 1.1])))
        side = rng.choice([-1.0, 1.0])
        wall = box_mesh((5.0, 0.3, 1.4), tex(), n=8, texel_metres=1.5)
        parts.append(_placed(wall, azimuth, -2.8 * radial + side * 4.8 * tangent + np.array([0, 0, 0.7])))
        for _ in range(int(rng.integers(2, 4))):
            ext = rng.uniform(0.4, 0.9, size=3)
            c = rng.uniform(-4.4, -4.0) * radial + rng.uniform(-3.0, 3.0) * tangent + np.array([0, 0, ext[2] / 2])
            parts.append(_placed(box_mesh(ext, tex(), n=4), azimuth + rng.uniform(0, np.pi / 2), c))
        return parts

    def _build_rigid(self, k: int, rng: np.random.Generator, slot_xy: np.ndarray) -> None:
        kind = ("box", "sphere", "cylinder")[int(rng.integers(3))]
        texture = procedural_texture(rng, 256, checks=int(rng.integers(4, 10)))
        if kind == "box":
            ext = rng.uniform(0.25, 0.55, size=3)
            mesh, bound = box_mesh(ext, texture, n=8), float(np.linalg.norm(ext) / 2)
        elif kind == "sphere":
            r = rng.uniform(0.15, 0.3)
            mesh, bound = sphere_mesh(r, texture, 16, 24), float(r)
        else:
            r, h = rng.uniform(0.12, 0.25), rng.uniform(0.3, 0.7)
            mesh, bound = cylinder_mesh(r, h, texture), float(math.hypot(r, h / 2))
        self._rigid_mesh[k] = mesh
        self._rigid_motion[k] = RigidMotion.sample(rng, slot_xy, base_z=bound + 0.03, max_offset=_MAX_OFFSET)
        self.instance_kinds[k] = kind

    def _build_nonrigid(self, k: int, j: int, rng: np.random.Generator, slot_xy: np.ndarray) -> None:
        texture = procedural_texture(rng, 256, checks=int(rng.integers(4, 10)))
        if j % 2 == 0:
            mesh, params = tube_rest_mesh(texture, n_along=32, n_around=24)
            self._nonrigid_motion[k] = TubeDeformation.sample(rng, slot_xy)
            self._nonrigid_rest[k] = params
            self.instance_kinds[k] = "tube"
        else:
            mesh = sphere_mesh(1.0, texture, 24, 32)  # unit sphere: vertices are the rest directions
            self._nonrigid_motion[k] = BlobDeformation.sample(rng, slot_xy)
            self._nonrigid_rest[k] = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
            self.instance_kinds[k] = "blob"
        self._nonrigid_mesh[k] = mesh

    def _choose_tracks(self) -> list[tuple[int, np.ndarray]]:
        """Seeded vertex subsets per instance: [(inst_id, vertex indices)], static world first. Only one
        vertex per position is eligible (seams and poles duplicate positions)."""
        cfg = self.cfg
        groups = []
        rep = np.nonzero(weld_index(self._static_vertices) == np.arange(len(self._static_vertices)))[0]
        rep = rep[np.linalg.norm(self._static_vertices[rep, :2], axis=1) <= _STATIC_TRACK_RADIUS]
        rng = _rng(cfg.seed, _STREAM_TRACKS)
        groups.append((0, np.sort(rng.choice(rep, size=min(cfg.static_tracks, len(rep)), replace=False))))
        for k in self.rigid_ids + self.nonrigid_ids:
            mesh = self._mesh(k)
            rep = np.nonzero(mesh.weld == np.arange(len(mesh.weld)))[0]
            rng = _rng(cfg.seed, _STREAM_TRACKS + k)
            groups.append((k, np.sort(rng.choice(rep, size=min(cfg.tracks_per_object, len(rep)), replace=False))))
        return groups

    def _mesh(self, k: int) -> TexturedMesh:
        return self._rigid_mesh[k] if k in self._rigid_mesh else self._nonrigid_mesh[k]

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_gl"] = None  # GL objects belong to this process's context
        return state

    # ------------------------------------------------------------------------------------------------
    # geometry and motion
    # ------------------------------------------------------------------------------------------------

    def _tau(self, t: float) -> float:
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"frame time must be finite, got {t}")
        return t / self.fps

    def _check_id(self, inst_id: int, allow_static: bool = True) -> int:
        k = int(inst_id)
        if (k == 0 and allow_static) or k in self._rigid_motion or k in self._nonrigid_motion:
            return k
        raise ValueError(f"unknown instance id {inst_id} (rigid {self.rigid_ids}, non-rigid {self.nonrigid_ids})")

    def instance_pose(self, inst_id: int, t: float) -> np.ndarray:
        """world_from_object (4, 4) of rigid instance ``inst_id`` at frame t."""
        if int(inst_id) not in self._rigid_motion:
            raise ValueError(f"instance {inst_id} is not a rigid object (rigid ids {self.rigid_ids})")
        return self._rigid_motion[int(inst_id)].pose(self._tau(t))

    def vertices(self, inst_id: int, t: float) -> np.ndarray:
        """World vertices (V, 3) float64 of instance ``inst_id`` at frame t (0 = static background)."""
        k = self._check_id(inst_id)
        if k == 0:
            return self._static_vertices.copy()
        if k in self._rigid_motion:
            return transform_points(self.instance_pose(k, t), self._rigid_mesh[k].vertices)
        return self._nonrigid_motion[k].positions(self._nonrigid_rest[k], self._tau(t))

    def faces(self, inst_id: int) -> np.ndarray:
        """Faces (F, 3) int64 of instance ``inst_id`` (counter-clockwise seen from outside)."""
        k = self._check_id(inst_id)
        if k == 0:
            return self._static_faces.copy()
        return self._mesh(k).faces.copy()

    def moving_ids(self, t: float) -> list[int]:
        """Instances that move in the world between frame t and t - 1 or t + 1."""
        out = []
        for k in self.rigid_ids:
            P = self.instance_pose(k, t)
            if any(np.abs(self.instance_pose(k, t + d) - P).max() > 1e-12 for d in (-1, 1)):
                out.append(k)
        for k in self.nonrigid_ids:
            V = self.vertices(k, t)
            if any(np.abs(self.vertices(k, t + d) - V).max() > 1e-12 for d in (-1, 1)):
                out.append(k)
        return out

    def default_trajectory(self) -> np.ndarray:
        """(T, 4, 4) world_from_cam (OpenCV axes) of the default camera, looking at the objects."""
        taus = np.zeros(self.num_frames) if self.cfg.static_camera else self.timestamps
        return np.stack([self._camera_path.world_from_cam(float(tau)) for tau in taus])

    def default_K(self, width: int, height: int) -> np.ndarray:
        """(3, 3) K_pix of the default camera: horizontal FOV ``cfg.fov_deg``, square pixels, principal
        point at the image centre ((W - 1) / 2, (H - 1) / 2) in OpenCV's convention."""
        f = (width / 2.0) / math.tan(math.radians(self.cfg.fov_deg) / 2.0)
        return make_K(f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    def static_mesh(self) -> trimesh.Trimesh:
        """The static world (ground, walls, boxes) in world coordinates, vertex colours from its textures."""
        colours = np.concatenate([sample_texture(p.texture, p.uv) for p in self._static_parts])
        alpha = np.full((len(colours), 1), 255, np.uint8)
        return trimesh.Trimesh(
            self._static_vertices.copy(),
            self._static_faces.copy(),
            vertex_colors=np.concatenate([colours, alpha], axis=1),
            process=False,
        )

    # ------------------------------------------------------------------------------------------------
    # rendering and ground truth
    # ------------------------------------------------------------------------------------------------

    def _gl_scene(self) -> GLScene:
        if self._gl is None:
            gl = GLScene()
            gl.set_mesh(0, 0, self._static_parts)
            for k in self.rigid_ids:
                gl.set_mesh(k, k, [self._rigid_mesh[k]])
            self._gl = gl
        return self._gl

    def render(self, t: float, world_from_cam: np.ndarray, K_pix: np.ndarray, width: int, height: int) -> RenderedView:
        """Render frame t from a camera (world_from_cam (4, 4) OpenCV camera-to-world, K_pix (3, 3))
        at width x height: rgb (H, W, 3) uint8, depth_z (H, W) float32 (0 = no surface), inst (H, W)
        uint16, exact per pixel and consistent with the depth."""
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or int(v) != v or not 1 <= int(v) <= 8192:
                raise ValueError(f"{name}: expected an int in [1, 8192], got {v!r}")
        world_from_cam = np.asarray(world_from_cam, dtype=np.float64)
        check_rigid(world_from_cam, "world_from_cam")
        gl = self._gl_scene()
        for k in self.rigid_ids:
            gl.set_pose(k, self.instance_pose(k, t))
        for k in self.nonrigid_ids:
            gl.set_mesh(k, k, [self._nonrigid_mesh[k]], vertices=[self.vertices(k, t)])
        return gl.render(world_from_cam, K_pix, int(width), int(height))

    def render_video(
        self, world_from_cam: np.ndarray, K_pix: np.ndarray, width: int, height: int, frames=None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Render one camera's video: world_from_cam (T, 4, 4), K_pix (3, 3) or (T, 3, 3), ``frames``
        (T,) frame times (default 0..T-1). Returns (rgb (T, H, W, 3) uint8, depth_z (T, H, W) float32,
        inst (T, H, W) uint16), each frame as :meth:`render` gives it."""
        T = len(world_from_cam)
        K = np.broadcast_to(np.asarray(K_pix, dtype=np.float64), (T, 3, 3))
        frames = np.arange(T) if frames is None else np.asarray(frames)
        if frames.shape != (T,):
            raise ValueError(f"frames: expected shape ({T},), got {frames.shape}")
        views = [self.render(float(frames[t]), world_from_cam[t], K[t], width, height) for t in range(T)]
        return (
            np.stack([v.rgb for v in views]),
            np.stack([v.depth_z for v in views]),
            np.stack([v.inst for v in views]),
        )

    def scene_flow(
        self,
        src: float,
        tgt: float,
        depth_z_src: np.ndarray,
        inst_src: np.ndarray,
        world_from_cam_src: np.ndarray,
        K_pix: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Analytic dense allocentric scene flow from frame src to frame tgt for a rendering of frame src
        by any camera (depth_z_src (H, W), inst_src (H, W), world_from_cam_src (4, 4), K_pix (3, 3)).

        Returns (flow (H, W, 3) float64 metres in world, valid (H, W) bool). Static pixels: exactly 0.
        Rigid instance k: T_k(tgt) T_k(src)^-1 X - X with X unprojected from the depth. Deforming
        instances: the pixel ray is cast against the mesh at src; the flow is the same barycentric
        combination of the hit face's vertices at tgt minus the hit at src (invalid if the ray misses).
        Invalid where depth is 0 or the id is unknown; flow is 0 where invalid."""
        depth = np.asarray(depth_z_src, dtype=np.float64)
        inst = np.asarray(inst_src)
        if depth.ndim != 2 or inst.shape != depth.shape:
            raise ValueError(f"depth_z_src {depth.shape} and inst_src {inst.shape} must be the same (H, W)")
        valid = depth > 0
        X = unproject_depth_z(depth, K_pix, world_from_cam_src)
        poses_src = {k: self.instance_pose(k, src) for k in self.rigid_ids}
        poses_tgt = {k: self.instance_pose(k, tgt) for k in self.rigid_ids}
        flow, flow_valid = rigid_scene_flow(X, inst, valid, poses_src, poses_tgt)
        for k in self.nonrigid_ids:
            rows, cols = np.nonzero(valid & (inst == k))
            if len(rows) == 0:
                continue
            F = self.faces(k)
            hits = raycast_camera_pixels(
                np.stack([cols, rows], axis=1).astype(np.float64), K_pix, world_from_cam_src, self.vertices(k, src), F
            )
            h = hits.hit
            flow[rows[h], cols[h]] = hits.points(self.vertices(k, tgt), F)[h] - hits.points(self.vertices(k, src), F)[h]
            flow_valid[rows[h], cols[h]] = True
        return flow, flow_valid

    def track_instances(self) -> np.ndarray:
        """(N,) int instance id of each track (static world first, then objects in id order)."""
        return np.concatenate([np.full(len(idx), k, dtype=np.int64) for k, idx in self._track_groups])

    def track_points(self, t: float) -> np.ndarray:
        """(N, 3) world positions of the tracked vertices at frame t."""
        return np.concatenate([self.vertices(k, t)[idx] for k, idx in self._track_groups])

    def unoccluded(
        self, t: float, world_from_cam: np.ndarray, K_pix: np.ndarray, uv: np.ndarray, z: np.ndarray
    ) -> np.ndarray:
        """(N,) bool: no mesh (back faces culled, as rendered) lies on the exact ray from the camera to
        the points at pixel positions uv (N, 2), planar depth z (N,), nearer than the point itself."""
        ok = np.isfinite(uv).all(axis=-1) & (z > 0)
        first = np.full(len(z), np.inf)
        idx = np.nonzero(ok)[0]
        for k in [0, *self.rigid_ids, *self.nonrigid_ids]:
            h = raycast_camera_pixels(uv[idx], K_pix, world_from_cam, self.vertices(k, t), self.faces(k))
            first[idx] = np.minimum(first[idx], h.t)
        return ok & (first >= z * (1.0 - OCCLUSION_REL_MARGIN))

    def tracks(
        self,
        world_from_cam: np.ndarray,
        K_pix: np.ndarray,
        width: int,
        height: int,
        depth_z: np.ndarray,
        inst: np.ndarray | None = None,
        frames=None,
    ) -> Tracks:
        """Vertex tracks seen by a camera: world_from_cam (T, 4, 4), K_pix (3, 3) or (T, 3, 3), the
        camera's renderings' depth_z (T, H, W) and optionally inst (T, H, W); ``frames`` (T,) frame
        times (default 0..T-1).

        visible = valid, inside the image, unoccluded along the exact ray to the vertex (ray cast
        against every mesh, :meth:`unoccluded`), and consistent with the rendering at the nearest
        pixel: depth agreement (:func:`~datagen.synthetic.tracks.depth_visibility`) and, with
        ``inst``, the pixel shows the vertex's instance. The ray cast settles occlusion exactly; the
        pixel test drops vertices on a silhouette whose pixel centre sees past them."""
        world_from_cam = np.asarray(world_from_cam, dtype=np.float64)
        T = len(world_from_cam)
        K = np.broadcast_to(np.asarray(K_pix, dtype=np.float64), (T, 3, 3))
        depth_z = np.asarray(depth_z)
        if depth_z.shape != (T, height, width):
            raise ValueError(f"depth_z: expected shape {(T, height, width)}, got {depth_z.shape}")
        if inst is not None and np.shape(inst) != depth_z.shape:
            raise ValueError(f"inst: expected shape {depth_z.shape}, got {np.shape(inst)}")
        frames = np.arange(T) if frames is None else np.asarray(frames, dtype=np.float64)
        if frames.shape != (T,):
            raise ValueError(f"frames: expected shape ({T},), got {frames.shape}")
        xyz = np.stack([self.track_points(f) for f in frames])
        instance = self.track_instances()
        N = xyz.shape[1]
        uv = np.full((T, N, 2), np.nan)
        valid = np.zeros((T, N), dtype=bool)
        visible = np.zeros((T, N), dtype=bool)
        for i in range(T):
            uv[i], z = project_tracks(xyz[i], world_from_cam[i], K[i])
            valid[i] = z > 0
            agree = depth_visibility(uv[i], z, depth_z[i], inst=None if inst is None else inst[i], point_inst=instance)
            cand = np.nonzero(agree & valid[i])[0]
            visible[i, cand] = self.unoccluded(frames[i], world_from_cam[i], K[i], uv[i, cand], z[cand])
        return Tracks(xyz=xyz, uv=uv, visible=visible, valid=valid, instance=instance)


@dataclass
class SyntheticScene:
    """One camera's video of a :class:`SceneModel` with its exact ground truth.

    K_pix (T, 3, 3) float64; world_from_cam (T, 4, 4) float64 (OpenCV, camera-to-world); timestamps
    (T,) seconds; rgb (T, H, W, 3) uint8; depth_z (T, H, W) float32 planar metres (0 = no surface);
    inst (T, H, W) uint16; dynamic (T, H, W) bool: the pixel shows an instance that moves in the world
    around frame t; sky (T, H, W) bool: no surface (depth 0); instance_poses {rigid id: (T, 4, 4)
    world_from_object}; tracks: vertex tracks of this camera.
    """

    name: str
    model: SceneModel
    K_pix: np.ndarray
    world_from_cam: np.ndarray
    timestamps: np.ndarray
    rgb: np.ndarray
    depth_z: np.ndarray
    inst: np.ndarray
    dynamic: np.ndarray
    sky: np.ndarray
    instance_poses: dict
    tracks: Tracks

    def scene_flow(self, src: int, tgt: int) -> tuple[np.ndarray, np.ndarray]:
        """Dense allocentric flow (H, W, 3) float64 metres and valid (H, W) bool, frame src -> tgt, on
        frame src's pixels (see :meth:`SceneModel.scene_flow`)."""
        return self.model.scene_flow(
            src, tgt, self.depth_z[src], self.inst[src], self.world_from_cam[src], self.K_pix[src]
        )


def generate_scene(cfg: SceneConfig = SceneConfig(), name: str | None = None) -> SyntheticScene:
    """Build the scene of ``cfg`` and render its default camera's video (``cfg.width`` x ``cfg.height``,
    ``cfg.num_frames`` frames). The default name is ``synth{seed:04d}``."""
    model = SceneModel(cfg)
    T, W, H = cfg.num_frames, cfg.width, cfg.height
    world_from_cam = model.default_trajectory()
    K = np.broadcast_to(model.default_K(W, H), (T, 3, 3)).copy()
    rgb, depth, inst = model.render_video(world_from_cam, K, W, H)
    dynamic = np.stack([np.isin(inst[t], model.moving_ids(t)) & (depth[t] > 0) for t in range(T)])
    return SyntheticScene(
        name=f"synth{cfg.seed:04d}" if name is None else name,
        model=model,
        K_pix=K,
        world_from_cam=world_from_cam,
        timestamps=model.timestamps.copy(),
        rgb=rgb,
        depth_z=depth,
        inst=inst,
        dynamic=dynamic,
        sky=depth <= 0,
        instance_poses={k: np.stack([model.instance_pose(k, t) for t in range(T)]) for k in model.rigid_ids},
        tracks=model.tracks(world_from_cam, K, W, H, depth, inst),
    )
