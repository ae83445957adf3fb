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
from pathlib import Path

import numpy as np

GROUND, CONTAINER, ROCK, DITCH, STEP, POLE = 0, 1, 2, 3, 4, 5
INVALID = -1
#: truth only: the flat ground within ``BORDER`` of an obstacle's foot or rim, where the
#: boundary between the classes lies (left out by ``tt3d eval``, as benchmarks' void borders)
IGNORE = -2
LABEL_NAMES = {GROUND: "ground", CONTAINER: "box", ROCK: "rock", DITCH: "ditch",
               STEP: "step", POLE: "pole", IGNORE: "ignore"}
BORDER = 0.05  # metres either side of an obstacle's foot and rim: IGNORE in the truth
MESH_STEP = 0.04  # metres between the ground mesh's vertices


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
    # ToF artefacts (simulate(..., artefacts=True)): sub-rays per pixel side, amplitude at
    # 1 m for a white surface seen square-on, the amplitude below which a pixel drops out,
    # and the unambiguous range (20 MHz modulation: 7.5 m; farther surfaces wrap around)
    supersample: int = 3
    amplitude_1m: float = 2000.0
    min_amplitude: float = 15.0
    unambiguous_range: float = 7.5
    x: float = 0.0  # position along world x, metres (sequences drive forward along x)

    def model(self):
        """This camera as a ``tt3d.camera.CameraModel`` (radial distance, no distortion)."""
        from tt3d.camera import CameraModel

        f = (self.width / 2) / np.tan(np.radians(self.fov_deg) / 2)
        return CameraModel(self.width, self.height, f, f, self.width / 2 - 0.5,
                           self.height / 2 - 0.5, (), "radial", 0.001, self.max_range,
                           "simulated", "tt3d.sim")

    def rays(self, du: float = 0.0, dv: float = 0.0) -> np.ndarray:
        """Unit ray directions, camera frame, (H, W, 3), through pixel centres + (du, dv)."""
        f = (self.width / 2) / np.tan(np.radians(self.fov_deg) / 2)
        u = np.arange(self.width) + 0.5 + du - self.width / 2
        v = np.arange(self.height) + 0.5 + dv - self.height / 2
        d = np.stack(np.broadcast_arrays(u[None, :] / f, v[:, None] / f, 1.0), axis=-1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def camera_to_world(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, t): world = R @ camera + t."""
        p = np.radians(self.pitch_deg)
        # camera axes in world coordinates: x right = -Y, y down, z forward (pitched down)
        z = np.array([np.cos(p), 0.0, -np.sin(p)])
        x = np.array([0.0, -1.0, 0.0])
        y = np.cross(z, x)
        return np.stack([x, y, z], axis=1), np.array([self.x, 0.0, self.mount_height])


@dataclass(frozen=True)
class Scene:
    """World frame, metres. Ground: undulation and roughness (1 sigma), a slope rising
    ahead; a container (``container_size`` None: none) and more ``boxes`` (cx, cy, w, d, h,
    yaw_deg); ``rocks`` (x, y, radius); a ``ditch`` across the view (x_from, x_to, depth);
    a ``step`` (x, height: the ground is higher beyond x); ``poles`` (x, y, radius, height)."""

    undulation: float = 0.05
    roughness: float = 0.01
    container_center: tuple = (4.6, 1.2)
    container_size: tuple | None = (1.6, 1.5, 2.4)
    container_yaw_deg: float = 20.0
    rocks: tuple = field(default=((2.2, -0.6, 0.18), (3.0, 0.9, 0.12), (3.6, -1.4, 0.25),
                                  (5.5, -0.3, 0.2), (2.8, -1.8, 0.15)))
    boxes: tuple = ()
    slope_deg: float = 0.0
    ditch: tuple | None = None
    step: tuple | None = None
    poles: tuple = ()


ALBEDO = {GROUND: 0.5, CONTAINER: 0.8, ROCK: 0.3, DITCH: 0.5, STEP: 0.5, POLE: 0.6}


@dataclass(frozen=True)
class Robot:
    """The robot the truth is for (a scene file's ``robot``): a feature is an obstacle when
    it stands more than ``step_limit`` metres above the ground (a ditch or a step: deeper or
    higher than that); lower ones are rough ground it drives over. The defaults are the
    score's (``ScoreParams``): annotators of real scans switch at about the robot's step
    limit. ``slope_limit`` (degrees) is kept with the scene; no scene's ground is that
    steep, and every object's sides are steeper over its whole height."""

    step_limit: float = 0.2
    slope_limit: float = 30.0


@dataclass(frozen=True)
class Frame:
    """xyz : (H, W, 3) camera frame, metres, NaN where invalid. distance : (H, W) radial
    range as measured, NaN where invalid. label : (H, W) int8, the truth for the scene's
    ``Robot``: an obstacle's kind (CONTAINER, ROCK, DITCH, STEP, POLE) where it stands above
    the step limit, GROUND where the robot may drive (ground, and features no higher than
    the step limit), IGNORE on the ground within ``BORDER`` of an obstacle's foot or rim,
    INVALID (each by the majority of a pixel's sub-rays). kind : (H, W) int8, the surface
    each pixel sees (GROUND, CONTAINER, ...; the ditch's and step's bands as DITCH and STEP)
    whatever the robot. With artefacts: amplitude (H, W), true_distance (H, W, the
    noise-free range of the label's surface), mixed (H, W) bool (the pixel's sub-rays hit
    surfaces more than 10 cm apart, or some missed)."""

    xyz: np.ndarray
    distance: np.ndarray
    label: np.ndarray
    camera: Camera
    scene: Scene
    amplitude: np.ndarray | None = None
    true_distance: np.ndarray | None = None
    mixed: np.ndarray | None = None
    kind: np.ndarray | None = None


def _ground_mesh(scene: Scene, rng, extent=(-0.5, 10.0, -6.0, 6.0), step=0.04):
    import open3d as o3d

    x = np.arange(extent[0], extent[1] + step, step)
    y = np.arange(extent[2], extent[3] + step, step)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    z = scene.undulation * np.sin(0.9 * gx + 0.3) * np.cos(0.6 * gy)
    z += scene.roughness * rng.standard_normal(gx.shape)
    z += np.tan(np.radians(scene.slope_deg)) * gx
    if scene.ditch is not None:
        x0, x1, depth = scene.ditch
        z -= np.where((gx > x0) & (gx < x1), depth, 0.0)
    if scene.step is not None:
        xs, height = scene.step
        z += np.where(gx > xs, height, 0.0)
    verts = np.stack([gx, gy, z], axis=-1).reshape(-1, 3)
    nx, ny = gx.shape
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                           np.stack([a, c, d], -1).reshape(-1, 3)])
    return o3d.t.geometry.TriangleMesh(o3d.core.Tensor(verts.astype(np.float32)),
                                       o3d.core.Tensor(tris.astype(np.int32)))


def _base(scene: Scene, x: float) -> float:
    """The ground's deterministic height at forward position x: slope, ditch and step."""
    z = np.tan(np.radians(scene.slope_deg)) * x
    if scene.ditch is not None and scene.ditch[0] < x < scene.ditch[1]:
        z -= scene.ditch[2]
    if scene.step is not None and x > scene.step[0]:
        z += scene.step[1]
    return float(z)


def _box_mesh(cx, cy, w, d, h, yaw_deg, z0=0.0):
    import open3d as o3d

    box = o3d.geometry.TriangleMesh.create_box(w, d, h)
    box.translate((-w / 2, -d / 2, -0.1))
    yaw = np.radians(yaw_deg)
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    box.rotate(rot, center=(0, 0, 0))
    box.translate((cx, cy, z0))
    return o3d.t.geometry.TriangleMesh.from_legacy(box)


def _pole_mesh(x, y, radius, height, z0=0.0):
    import open3d as o3d

    pole = o3d.geometry.TriangleMesh.create_cylinder(radius=radius, height=height + 0.2,
                                                     resolution=24)
    pole.translate((x, y, z0 + height / 2 - 0.1))
    return o3d.t.geometry.TriangleMesh.from_legacy(pole)


def _rock_mesh(x, y, r, z0=0.0):
    import open3d as o3d

    rock = o3d.geometry.TriangleMesh.create_sphere(radius=r, resolution=20)
    rock.scale(1.0, center=(0, 0, 0))
    verts = np.asarray(rock.vertices) * np.array([1.3, 1.0, 0.8])
    rock.vertices = o3d.utility.Vector3dVector(verts + [x, y, z0 + 0.2 * r])
    return o3d.t.geometry.TriangleMesh.from_legacy(rock)


def _scene(scene: Scene, rng):
    """The ray-casting scene, {geometry id: kind}, and {geometry id: (height above the
    ground in metres, the horizontal distance (x, y) -> metres from its footprint)} of
    every object on the ground (boxes sit 0.1 m deep, poles stand 0.1 m taller than
    stated: their meshes)."""
    import open3d as o3d

    rc = o3d.t.geometry.RaycastingScene()
    ids = {rc.add_triangles(_ground_mesh(scene, rng)): GROUND}
    objects = {}
    boxes = list(scene.boxes)
    if scene.container_size is not None:
        boxes.insert(0, (*scene.container_center, *scene.container_size,
                         scene.container_yaw_deg))
    for b in boxes:
        g = rc.add_triangles(_box_mesh(*b, z0=_base(scene, b[0])))
        ids[g], objects[g] = CONTAINER, (b[4] - 0.1, _box_footprint(*b))
    for x, y, r in scene.rocks:
        g = rc.add_triangles(_rock_mesh(x, y, r, _base(scene, x)))
        ids[g], objects[g] = ROCK, (r, _rock_footprint(x, y, r))
    for p in scene.poles:
        g = rc.add_triangles(_pole_mesh(*p, z0=_base(scene, p[0])))
        ids[g], objects[g] = POLE, (p[3] + 0.1, _pole_footprint(*p[:3]))
    return rc, ids, objects


def _box_footprint(cx, cy, w, d, h, yaw_deg):
    yaw = np.radians(yaw_deg)

    def away(x, y):
        lx = np.cos(yaw) * (x - cx) + np.sin(yaw) * (y - cy)
        ly = -np.sin(yaw) * (x - cx) + np.cos(yaw) * (y - cy)
        return np.hypot(np.maximum(np.abs(lx) - w / 2, 0), np.maximum(np.abs(ly) - d / 2, 0))
    return away


def _rock_footprint(cx, cy, r):
    """A rock's footprint at the ground: its ellipsoid (1.3 r, r, 0.8 r, centred 0.2 r up)
    cut at its base, semi-axes 0.968 x (1.3 r, r); the distance from it, approximately (the
    ellipse's radius along the direction)."""
    a, b = 1.3 * 0.968 * r, 0.968 * r

    def away(x, y):
        q = np.hypot((x - cx) / a, (y - cy) / b)
        return np.maximum(q - 1.0, 0.0) * np.hypot(x - cx, y - cy) / np.maximum(q, 1e-12)
    return away


def _pole_footprint(cx, cy, radius):
    def away(x, y):
        return np.maximum(np.hypot(x - cx, y - cy) - radius, 0.0)
    return away


def _mesh_span(x_from: float, x_to: float) -> tuple[float, float]:
    """The ground mesh's span (a, b) of a band x_from..x_to where its height changes (a
    ditch, a step): from the last vertex at or before x_from to the first after x_to (the
    wall's or face's slanted triangles included)."""
    x0 = -0.5  # _ground_mesh's extent
    a = x0 + np.floor((x_from - x0) / MESH_STEP) * MESH_STEP
    b = x0 + np.floor((x_to - x0) / MESH_STEP + 1.0) * MESH_STEP
    return float(a), float(b)


def _truth(scene: Scene, robot: Robot, kind, gid, ids, objects, hit_world):
    """The truth (``Frame.label``) of rays that hit the surface ``kind`` (the ditch's and
    step's bands relabelled, ``_ground_labels``) of geometry ``gid`` at ``hit_world``
    (..., 3), world frame."""
    truth = kind.copy()
    x, y = hit_world[..., 0], hit_world[..., 1]
    ground = np.zeros(kind.shape, bool)
    for g, k in ids.items():
        if k == GROUND:
            ground |= gid == g
    truth[ground] = GROUND
    border = np.zeros(kind.shape, bool)
    for g, (height, away) in objects.items():
        tall = height > robot.step_limit
        truth[gid == g] = ids[g] if tall else GROUND
        if tall:
            border |= ground & (away(x, y) <= BORDER)
    bands = []
    if scene.ditch is not None:
        bands.append((DITCH, scene.ditch[2], *_mesh_span(scene.ditch[0], scene.ditch[1])))
    if scene.step is not None:
        bands.append((STEP, scene.step[1], *_mesh_span(scene.step[0], scene.step[0])))
    for k, height, a, b in bands:
        if height > robot.step_limit:
            truth[ground & (x > a) & (x < b)] = k
            border |= ground & (((x > a - BORDER) & (x <= a)) | ((x >= b) & (x < b + BORDER)))
    truth[border & (truth == GROUND)] = IGNORE
    return truth


def _ground_labels(scene: Scene, label, hit_world):
    """Relabel ground hits in the ditch (walls and rim) and on the step's face."""
    x = hit_world[..., 0]
    ground = label == GROUND
    if scene.ditch is not None:
        x0, x1, _ = scene.ditch
        label[ground & (x > x0 - 0.05) & (x < x1 + 0.05)] = DITCH
    if scene.step is not None:
        xs, _ = scene.step
        label[ground & (np.abs(x - xs) < 0.05)] = STEP
    return label


def simulate(scene: Scene = Scene(), camera: Camera = Camera(), seed: int = 0,
             noise: bool = True, artefacts: bool = False, robot: Robot = Robot()) -> Frame:
    """Ray-cast one frame of ``scene`` seen by ``camera``; deterministic for a ``seed``;
    its truth for ``robot`` (``Frame.label``).

    ``artefacts=True`` simulates the time-of-flight effects the paper blamed for false
    obstacles: each pixel integrates ``supersample``^2 sub-rays, so pixels on a depth step
    mix both surfaces (amplitude-weighted range: flying pixels in the obstacle's shadow);
    amplitude falls with albedo x cos(incidence) / range^2 and the range noise grows as
    1 / sqrt(amplitude); pixels below ``min_amplitude`` drop out; ranges beyond the
    unambiguous range wrap around (phase ambiguity), weak but present.
    """
    if artefacts:
        return _simulate_tof(scene, camera, seed, noise, robot)
    import open3d as o3d

    rng = np.random.default_rng(seed)
    rc, ids, objects = _scene(scene, rng)
    rot, t = camera.camera_to_world()
    dirs_cam = camera.rays()
    dirs = dirs_cam @ rot.T
    rays = np.concatenate([np.broadcast_to(t, dirs.shape), dirs], axis=-1).astype(np.float32)
    hit = rc.cast_rays(o3d.core.Tensor(rays))
    dist = hit["t_hit"].numpy().astype(np.float64)
    gid = hit["geometry_ids"].numpy()
    kind = np.full(dist.shape, INVALID, np.int8)
    for g, lab in ids.items():
        kind[gid == g] = lab
    hit_world = t + dirs * np.where(np.isfinite(dist), dist, 0.0)[..., None]
    kind = _ground_labels(scene, kind, hit_world)
    label = _truth(scene, robot, kind, gid, ids, objects, hit_world)
    hit_any = np.isfinite(dist)
    if noise:
        sigma = camera.noise_floor + camera.noise_rel * np.where(hit_any, dist, 0.0)
        dist = np.where(hit_any, dist + rng.standard_normal(dist.shape) * sigma, np.inf)
    ok = hit_any & (dist >= camera.min_range) & (dist <= camera.max_range)
    label[~ok] = INVALID
    kind[~ok] = INVALID
    dist = np.where(ok, dist, np.nan)
    xyz = dirs_cam * dist[..., None]
    return Frame(xyz, dist, label, camera, scene, kind=kind)


def simulate_sequence(spec: SimSpec, frames: int, step: float):
    """Frames of ``spec`` with the camera driving forward ``step`` metres along world x per
    frame (seeds ``spec.seed + k``): yields (Frame, (4, 4) world-from-camera pose)."""
    from dataclasses import replace

    for k in range(frames):
        cam = replace(spec.camera, x=spec.camera.x + k * step)
        rot, t = cam.camera_to_world()
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rot, t
        yield simulate(spec.scene, cam, spec.seed + k, spec.noise, spec.artefacts,
                       spec.robot), pose


def _simulate_tof(scene: Scene, camera: Camera, seed: int, noise: bool,
                  robot: Robot) -> Frame:
    import open3d as o3d

    rng = np.random.default_rng(seed)
    rc, ids, objects = _scene(scene, rng)
    rot, t = camera.camera_to_world()
    ss = camera.supersample
    offsets = (np.arange(ss) + 0.5) / ss - 0.5
    subs = [(du, dv) for dv in offsets for du in offsets]
    h, w = camera.height, camera.width
    dist = np.full((len(subs), h, w), np.inf)
    amp = np.zeros((len(subs), h, w))
    lab = np.full((len(subs), h, w), INVALID, np.int8)
    truth = np.full((len(subs), h, w), INVALID, np.int8)
    albedo = np.zeros(max(ids) + 2)
    for g, k in ids.items():
        albedo[g] = ALBEDO[k]
    albedo[-1] = 0.0
    for s, (du, dv) in enumerate(subs):
        dirs = camera.rays(du, dv) @ rot.T
        rays = np.concatenate([np.broadcast_to(t, dirs.shape), dirs], -1).astype(np.float32)
        hit = rc.cast_rays(o3d.core.Tensor(rays))
        d = hit["t_hit"].numpy().astype(np.float64)
        gid = hit["geometry_ids"].numpy().astype(np.int64)
        ok = np.isfinite(d)
        normal = hit["primitive_normals"].numpy().astype(np.float64)
        cos = np.abs(np.einsum("hwk,hwk->hw", normal, dirs))
        gid = np.where(ok, gid, len(albedo) - 1)
        dist[s] = d
        amp[s] = np.where(ok, camera.amplitude_1m * albedo[gid] * cos / np.maximum(d, 1e-6)
                          ** 2, 0.0)
        for g, k in ids.items():
            lab[s][gid == g] = k
        hit_world = t + dirs * np.where(ok, d, 0.0)[..., None]
        lab[s] = _ground_labels(scene, lab[s], hit_world)
        truth[s] = _truth(scene, robot, lab[s], gid, ids, objects, hit_world)
    total = amp.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        measured = np.where(np.isfinite(dist), dist, 0.0)
        mix = (amp * measured).sum(axis=0) / total  # amplitude-weighted range (phase mixing)
    pixel_amp = total / len(subs)
    hits = np.isfinite(dist)
    span = np.where(hits, dist, np.nan)
    none = ~hits.any(axis=0)
    span[:, none] = 0.0  # pixels with no hit at all: keep nan-reductions quiet
    spread = np.nanmax(span, axis=0) - np.nanmin(span, axis=0)
    mixed = (hits.any(axis=0) & ~hits.all(axis=0)) | (spread > 0.1)
    kinds = np.array(sorted(LABEL_NAMES))
    kind = _majority(lab, kinds, hits)
    label = _majority(truth, kinds, hits)
    true = np.where(none, np.nan, np.nanmedian(span, axis=0))
    d = mix.copy()
    if noise:
        nominal = camera.amplitude_1m * ALBEDO[GROUND] / 4.0  # ground at 2 m, square-on
        with np.errstate(divide="ignore", invalid="ignore"):
            gain = np.clip(np.sqrt(nominal / pixel_amp), 0.5, 30.0)
        sigma = (camera.noise_floor + camera.noise_rel * np.nan_to_num(d)) * gain
        d = d + rng.standard_normal(d.shape) * np.nan_to_num(sigma)
    d = np.where(d > camera.unambiguous_range, d % camera.unambiguous_range, d)  # wraps
    ok = (pixel_amp >= camera.min_amplitude) & np.isfinite(d) & (d >= camera.min_range)
    label[~ok] = INVALID
    kind[~ok] = INVALID
    d = np.where(ok, d, np.nan)
    xyz = camera.rays() * d[..., None]
    return Frame(xyz, d, label, camera, scene, np.where(ok, pixel_amp, 0.0), true, mixed,
                 kind)


def _majority(codes: np.ndarray, values: np.ndarray, hits: np.ndarray) -> np.ndarray:
    """(H, W) int8 the most frequent of ``values`` among a pixel's sub-ray ``codes`` (S, H,
    W) (the first of equals), INVALID where no sub-ray hit."""
    counts = np.stack([(codes == k).sum(axis=0) for k in values])
    return np.where(hits.any(axis=0), values[counts.argmax(0)], INVALID).astype(np.int8)


@dataclass(frozen=True)
class SimSpec:
    """A scene file: what to simulate and how (see ``load_spec``)."""

    name: str
    scene: Scene
    camera: Camera
    seed: int = 0
    noise: bool = True
    artefacts: bool = True
    robot: Robot = Robot()


_SPEC_KEYS = {"name", "seed", "noise", "artefacts", "camera", "ground", "boxes", "rocks",
              "ditch", "step", "poles", "robot"}
_ROBOT_KEYS = {"step_limit", "slope_limit"}
_CAMERA_KEYS = {"width", "height", "fov_deg", "min_range", "max_range", "mount_height",
                "pitch_deg", "noise_floor", "noise_rel", "supersample", "amplitude_1m",
                "min_amplitude", "unambiguous_range"}
_GROUND_KEYS = {"undulation", "roughness", "slope_deg"}


def spec_from_dict(d: dict, where: str = "scene") -> SimSpec:
    """Build a SimSpec from a scene file's mapping; ParameterError names unknown keys."""
    from tt3d.errors import ParameterError

    def check(obj, allowed, what):
        if not isinstance(obj, dict):
            raise ParameterError(f"{where}: {what} must be a mapping")
        bad = sorted(set(obj) - allowed)
        if bad:
            raise ParameterError(f"{where}: unknown {what} key(s) {bad}; allowed: "
                                 f"{sorted(allowed)}")

    check(d, _SPEC_KEYS, "scene")
    cam = d.get("camera", {})
    check(cam, _CAMERA_KEYS, "camera")
    ground = d.get("ground", {})
    check(ground, _GROUND_KEYS, "ground")
    robot = d.get("robot", {})
    check(robot, _ROBOT_KEYS, "robot")
    try:
        boxes = tuple((*b["center"], *b["size"], float(b.get("yaw_deg", 0.0)))
                      for b in d.get("boxes", []))
        rocks = tuple((*r["center"], float(r["radius"])) for r in d.get("rocks", []))
        poles = tuple((*p["center"], float(p["radius"]), float(p["height"]))
                      for p in d.get("poles", []))
        ditch = d.get("ditch")
        ditch = None if ditch is None else (float(ditch["from"]), float(ditch["to"]),
                                            float(ditch["depth"]))
        step = d.get("step")
        step = None if step is None else (float(step["at"]), float(step["height"]))
    except (KeyError, TypeError, ValueError) as e:
        raise ParameterError(f"{where}: an object lacks or mangles a key ({e})") from None
    scene = Scene(undulation=float(ground.get("undulation", 0.05)),
                  roughness=float(ground.get("roughness", 0.01)),
                  slope_deg=float(ground.get("slope_deg", 0.0)), container_size=None,
                  rocks=rocks, boxes=boxes, ditch=ditch, step=step, poles=poles)
    camera = Camera(**{k: (int(v) if k in ("width", "height", "supersample") else float(v))
                       for k, v in cam.items()})
    try:
        limits = {k: float(v) for k, v in robot.items()}
    except (TypeError, ValueError):
        limits = {"": float("nan")}
    if not all(np.isfinite(v) and v > 0 for v in limits.values()):
        raise ParameterError(f"{where}: robot limits must be positive numbers, got {robot}")
    return SimSpec(str(d.get("name", "scene")), scene, camera, int(d.get("seed", 0)),
                   bool(d.get("noise", True)), bool(d.get("artefacts", True)),
                   Robot(**limits))


def load_spec(path) -> SimSpec:
    """Read a scene file (YAML)."""
    import yaml

    from tt3d.errors import InputError

    try:
        data = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as e:
        raise InputError(path, f"not valid YAML: {str(e).splitlines()[0]}") from None
    return spec_from_dict(data or {}, str(path))
