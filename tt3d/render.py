"""Pictures of the paper's figures, for any frame, drawn headless with numpy and Pillow.

- :func:`sweep`: the per-scale deviation tau^c (eq. 3) of every scale as a grid of top-down
  panels, as in the paper's Fig. 2. A cell's colour is its points' mean tau^c, the x, y, z
  components as red, green, blue, all panels on one scale (the 99th percentile over all of
  them is full brightness), so panels compare; light grey where a cell holds no point.
- :func:`view`: the scored cloud in 3D (Fig. 4), from the sensor or from an oblique viewpoint
  behind and above it, points coloured blue (traversable) to red (obstacle) by score; a
  z-buffer keeps the nearest point of every pixel.
"""

from __future__ import annotations

import numpy as np

from tt3d.cloud import Cloud
from tt3d.colors import score_colors
from tt3d.maps import grid_of

UNKNOWN = (235, 235, 235)
VIEWS = ("sensor", "oblique")


def sweep_taus(cloud: Cloud, scales, normals: str = "scale", normal_k: int = 16,
               min_points: int = 3):
    """tau^c for each scale c: list of (c, radius m, (M, 3) over the valid points)."""
    from tt3d.engine import kdtree
    from tt3d.engine.score import tau_per_radius
    from tt3d.engine.whole import exact_centre
    from tt3d.params import ScoreParams

    pts = cloud.xyz[cloud.valid]
    centre = exact_centre(pts)
    tree = kdtree.build_tree(pts - centre)
    radii = [2.0 ** c / np.sqrt(cloud.size) for c in scales]
    params = ScoreParams(method="paper", normals=normals, normal_k=normal_k,
                         min_points=min_points)
    taus, _ = tau_per_radius(tree, cloud.origin - centre, radii, params)
    out = []
    for c, r, t in zip(scales, radii, taus):
        tau = np.full(pts.shape, np.nan)
        tau[tree.perm] = t
        out.append((c, r, tau))
    return out


def sweep(cloud: Cloud, scales, normals: str = "scale", cell: float = 0.05, up=None,
          columns: int = 4) -> np.ndarray:
    """The Fig. 2 grid as an (h, w, 3) uint8 picture."""
    from PIL import Image, ImageDraw, ImageFont

    taus = sweep_taus(cloud, scales, normals)
    g = grid_of(cloud.xyz, cloud.valid, cloud.origin, cell, up)
    n_cells = g.rows * g.cols
    stacked = np.concatenate([t for _, _, t in taus])
    top = np.nanpercentile(stacked, 99) if np.isfinite(stacked).any() else 1.0
    top = top if top > 0 else 1.0
    k = int(max(1, min(6, 240 // max(g.rows, g.cols))))
    pw, ph = g.cols * k, g.rows * k
    font = ImageFont.load_default()
    rows = (len(taus) + columns - 1) // columns
    canvas = Image.new("RGB", (columns * (pw + 10) + 10, rows * (ph + 26) + 30), "white")
    draw = ImageDraw.Draw(canvas)
    for i, (c, r, tau) in enumerate(taus):
        ok = np.isfinite(tau).all(axis=1)
        count = np.bincount(g.flat[ok], minlength=n_cells)
        rgb = np.empty((n_cells, 3), np.uint8)
        rgb[:] = UNKNOWN
        known = count > 0
        for ch in range(3):
            mean = np.bincount(g.flat[ok], weights=tau[ok, ch], minlength=n_cells)
            rgb[known, ch] = np.clip(255 * mean[known] / count[known] / top, 0, 255)
        panel = np.kron(rgb.reshape(g.rows, g.cols, 3), np.ones((k, k, 1), np.uint8))
        x = 10 + (i % columns) * (pw + 10)
        y = 22 + (i // columns) * (ph + 26)
        canvas.paste(Image.fromarray(panel), (x, y))
        draw.text((x, y - 14), f"c = {c}, r = {r:.3g} m", fill="black", font=font)
    draw.text((10, canvas.height - 16), f"tau^c (eq. 3) x y z as R G B, full = {top:.3g}; "
              f"top = ahead", fill=(60, 60, 60), font=font)
    return np.asarray(canvas)


def _look_at(eye, target, up):
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)  # image rows grow downward
    return np.stack([x, y, z])


def zbuffer(u: np.ndarray, v: np.ndarray, depth: np.ndarray, colours: np.ndarray,
            width: int, height: int) -> np.ndarray:
    """Draw points as 2 x 2 pixel splats, the nearest point of every pixel on top.

    u, v : (P,) int pixel column and row of each point's splat's top-left pixel.
    depth : (P,) distance along the viewing axis (smaller = nearer). colours : (P, 3) uint8.
    Returns (height, width, 3) uint8, white where no point lands; the drawing order does
    not matter (ties in depth: the later point).
    """
    image = np.full((height, width, 3), 255, np.uint8)
    nearest = np.full(height * width, np.inf)
    splats = []
    for du in (0, 1):
        for dv in (0, 1):
            uu, vv = u + du, v + dv
            inside = (uu >= 0) & (uu < width) & (vv >= 0) & (vv < height)
            splats.append((vv[inside] * width + uu[inside], inside))
            np.minimum.at(nearest, splats[-1][0], depth[inside])
    for flat, inside in splats:
        won = depth[inside] <= nearest[flat]
        image.reshape(-1, 3)[flat[won]] = colours[inside][won]
    return image


def view(cloud: Cloud, score: np.ndarray, threshold: float, kind: str = "oblique",
         width: int = 800, height: int = 600, fov_deg: float = 60.0, up=None,
         label: np.ndarray | None = None) -> np.ndarray:
    """The scored cloud rendered from ``kind`` ('sensor' or 'oblique'): (h, w, 3) uint8.
    ``up`` (3,): the ground's up (the score's; default the dominant plane's). ``label``
    (the cloud's shape): a scored file's labels, which then say what is an obstacle and the
    caption says so; else score > ``threshold``."""
    from PIL import Image, ImageDraw, ImageFont

    from tt3d.maps import ground_frame

    if kind not in VIEWS:
        raise ValueError(f"view must be one of {list(VIEWS)}, got {kind!r}")
    pts = cloud.xyz[cloud.valid]
    if len(pts) < 3:
        from tt3d.errors import GeometryError

        raise GeometryError("too few valid points to view")
    colours = score_colors(score[cloud.valid], threshold,
                           None if label is None else label[cloud.valid] == 1)
    centre = pts.mean(axis=0)
    frame = ground_frame(pts - centre, cloud.origin - centre, up)
    if kind == "sensor":
        eye = cloud.origin.astype(float)
        target = eye + frame.forward
    else:
        extent = float(np.linalg.norm(np.ptp(pts, axis=0)))
        eye = centre - 0.45 * extent * frame.forward + 0.35 * extent * frame.up
        target = centre
    rot = _look_at(eye, target, frame.up)
    cam = (pts - eye) @ rot.T
    front = cam[:, 2] > 1e-3
    cam, colours = cam[front], colours[front]
    f = (width / 2) / np.tan(np.radians(fov_deg) / 2)
    u = np.round(f * cam[:, 0] / cam[:, 2] + width / 2).astype(np.int64)
    v = np.round(f * cam[:, 1] / cam[:, 2] + height / 2).astype(np.int64)
    image = zbuffer(u, v, cam[:, 2], colours, width, height)
    canvas = Image.fromarray(image)
    rule = "the file's labels" if label is not None else f"threshold {threshold:.3g}"
    ImageDraw.Draw(canvas).text((8, height - 16), f"{kind} view; blue traversable, red "
                                f"obstacle ({rule}), grey invalid",
                                fill=(40, 40, 40), font=ImageFont.load_default())
    return np.asarray(canvas)
