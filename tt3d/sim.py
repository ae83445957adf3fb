"""Simulated time-of-flight frames with ground truth, by ray casting (Open3D RaycastingScene).

The default scene follows the paper's setting: a PMD CamCube (204 x 204 pixels, 40 degree
field of view, 0.3 to 7.5 m) 1 m above rough ground, pitched 18 degrees down, looking at a
1.6 x 1.5 x 2.4 m container and five rocks. Range noise by default: 5 mm + 0.2 % of the
range (1 sigma).

Frames: camera frame x right, y down, z forward (optical axis), sensor at the origin.
World: X forward, Y left, Z up, ground near Z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

GROUND, CONTAINER, ROCK = 0, 1, 2
LABEL_NAMES = {GROUND: "ground", CONTAINER: "container", ROCK: "rock"}
INVALID = -1


@dataclass(frozen=True)
class Camera:
    """A pinhole depth camera; ``fov_deg`` is the horizontal and vertical field of view."""

    width: int = 204
    height: int = 204
    fov_deg: float = 40.0
    min_range: float = 0.3
    max_range: float = 7.5
    mount_height: float = 1.0
    pitch_deg: float = 18.0
    noise_floor: float = 0.005  # range noise, 1 sigma: floor (m) + fraction of the range
    noise_rel: float = 0.002

    def rays(self) -> np.ndarray:
        """Unit ray directions, camera frame, (H, W, 3)."""
        f = (self.width / 2) / np.tan(np.radians(self.fov_deg) / 2)
        u = np.arange(self.width) + 0.5 - self.width / 2
        v = np.arange(self.height) + 0.5 - self.height / 2
        d = np.stack(np.broadcast_arrays(u[None, :] / f, v[:, None] / f, 1.0), axis=-1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def camera_to_world(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, t): world = R @ camera + t."""
        p = np.radians(self.pitch_deg)
        # camera axes in world coordinates: x right = -Y, y down, z forward (pitched down)
        z = np.array([np.cos(p), 0.0, -np.sin(p)])
        x = np.array([0.0, -1.0, 0.0])
        y = np.cross(z, x)
        return np.stack([x, y, z], axis=1), np.array([0.0, 0.0, self.mount_height])


@dataclass(frozen=True)
class Scene:
    """Ground undulation and roughness (m), container and rocks (world frame, metres)."""

    undulation: float = 0.05
    roughness: float = 0.01
    container_center: tuple = (4.6, 1.2)
    container_size: tuple = (1.6, 1.5, 2.4)
    container_yaw_deg: float = 20.0
    rocks: tuple = field(default=((2.2, -0.6, 0.18), (3.0, 0.9, 0.12), (3.6, -1.4, 0.25),
                                  (5.5, -0.3, 0.2), (2.8, -1.8, 0.15)))


@dataclass(frozen=True)
class Frame:
    """xyz : (H, W, 3) camera frame, metres, NaN where invalid. distance : (H, W) radial
    range, NaN where invalid. label : (H, W) int8, GROUND / CONTAINER / ROCK / INVALID."""

    xyz: np.ndarray
    distance: np.ndarray
    label: np.ndarray
    camera: Camera
    scene: Scene


def _ground_mesh(scene: Scene, rng, extent=(-0.5, 10.0, -6.0, 6.0), step=0.04):
    import open3d as o3d

    x = np.arange(extent[0], extent[1] + step, step)
    y = np.arange(extent[2], extent[3] + step, step)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    z = scene.undulation * np.sin(0.9 * gx + 0.3) * np.cos(0.6 * gy)
    z += scene.roughness * rng.standard_normal(gx.shape)
    verts = np.stack([gx, gy, z], axis=-1).reshape(-1, 3)
    nx, ny = gx.shape
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                           np.stack([a, c, d], -1).reshape(-1, 3)])
    return o3d.t.geometry.TriangleMesh(o3d.core.Tensor(verts.astype(np.float32)),
                                       o3d.core.Tensor(tris.astype(np.int32)))


def _container_mesh(scene: Scene):
    import open3d as o3d

    w, d, h = scene.container_size
    box = o3d.geometry.TriangleMesh.create_box(w, d, h)
    box.translate((-w / 2, -d / 2, -0.1))
    yaw = np.radians(scene.container_yaw_deg)
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    box.rotate(rot, center=(0, 0, 0))
    box.translate((*scene.container_center, 0.0))
    return o3d.t.geometry.TriangleMesh.from_legacy(box)


def _rock_mesh(x, y, r):
    import open3d as o3d

    rock = o3d.geometry.TriangleMesh.create_sphere(radius=r, resolution=20)
    rock.scale(1.0, center=(0, 0, 0))
    verts = np.asarray(rock.vertices) * np.array([1.3, 1.0, 0.8])
    rock.vertices = o3d.utility.Vector3dVector(verts + [x, y, 0.2 * r])
    return o3d.t.geometry.TriangleMesh.from_legacy(rock)


def simulate(scene: Scene = Scene(), camera: Camera = Camera(), seed: int = 0,
             noise: bool = True) -> Frame:
    """Ray-cast one frame of ``scene`` seen by ``camera``; deterministic for a ``seed``."""
    import open3d as o3d

    rng = np.random.default_rng(seed)
    rc = o3d.t.geometry.RaycastingScene()
    ids = {rc.add_triangles(_ground_mesh(scene, rng)): GROUND,
           rc.add_triangles(_container_mesh(scene)): CONTAINER}
    for x, y, r in scene.rocks:
        ids[rc.add_triangles(_rock_mesh(x, y, r))] = ROCK
    rot, t = camera.camera_to_world()
    dirs_cam = camera.rays()
    dirs = dirs_cam @ rot.T
    rays = np.concatenate([np.broadcast_to(t, dirs.shape), dirs], axis=-1).astype(np.float32)
    hit = rc.cast_rays(o3d.core.Tensor(rays))
    dist = hit["t_hit"].numpy().astype(np.float64)
    gid = hit["geometry_ids"].numpy()
    label = np.full(dist.shape, INVALID, np.int8)
    for g, lab in ids.items():
        label[gid == g] = lab
    hit_any = np.isfinite(dist)
    if noise:
        sigma = camera.noise_floor + camera.noise_rel * np.where(hit_any, dist, 0.0)
        dist = np.where(hit_any, dist + rng.standard_normal(dist.shape) * sigma, np.inf)
    ok = hit_any & (dist >= camera.min_range) & (dist <= camera.max_range)
    label[~ok] = INVALID
    dist = np.where(ok, dist, np.nan)
    xyz = dirs_cam * dist[..., None]
    return Frame(xyz, dist, label, camera, scene)
