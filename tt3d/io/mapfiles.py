"""Map files, the product picked by the path's suffix (``MAP_PRODUCTS``):

- ``.png``: a picture with a legend, the NPY grid (max score) and a JSON sidecar beside it;
- ``.yaml``: a ROS map_server map, PGM + YAML (``tt3d.io.rosmap``);
- ``.tif``: a GeoTIFF of every layer, in the cloud's coordinate system (``tt3d.io.geotiff``);
- ``.npz``: every layer as arrays, with the frame and the coordinate system (``write_npz``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tt3d.io.atomic import atomic_path, check_writable

TRAVERSABLE = (59, 76, 192)
OBSTACLE = (180, 4, 38)
UNKNOWN = (235, 235, 235)
FREE_BY_RAY = (150, 172, 230)


#: the map products by name (``--map-format``), each its path suffix
MAP_FORMATS = {"png": ".png", "yaml": ".yaml", "tif": ".tif", "npz": ".npz"}

#: map path suffix -> what is written
MAP_PRODUCTS = {".png": "picture with legend + grid (.npy) + sidecar (.json)",
                ".yaml": "ROS map_server: occupancy .pgm + .yaml",
                ".tif": "GeoTIFF, one band per layer, the cloud's coordinate system",
                ".npz": "every layer as arrays, with the frame and coordinate system"}
_ALIASES = {".yml": ".yaml", ".tiff": ".tif"}


def product_of(path: Path) -> str:
    """The map product (a key of ``MAP_PRODUCTS``) a path's suffix asks for; OutputError for
    any other suffix."""
    from tt3d.errors import OutputError

    suffix = Path(path).suffix.lower()
    suffix = _ALIASES.get(suffix, suffix)
    if suffix not in MAP_PRODUCTS:
        raise OutputError(path, "a map path ends in .png (picture + grid), .yaml (ROS "
                                "map_server), .tif (GeoTIFF) or .npz (layers)")
    return suffix


def map_paths(path: Path) -> tuple[Path, ...]:
    """Every file a map path stands for: ``x.png`` -> (x.png, x.npy, x.json); ``x.yaml`` ->
    (x.yaml, x.pgm); ``x.tif``, ``x.npz`` -> themselves."""
    path = Path(path)
    product = product_of(path)
    if product == ".png":
        return path, path.with_suffix(".npy"), path.with_suffix(".json")
    if product == ".yaml":
        return path, path.with_suffix(".pgm")
    return (path,)


def render_png(topdown) -> np.ndarray:
    """A map (``label`` (rows, cols), ``caption()``) -> uint8 RGB picture with a legend
    strip, as an (h, w, 3) array. Maps: maps.TopDownMap, batch.fuse.FusedMap."""
    from PIL import Image, ImageDraw, ImageFont

    rows, cols = topdown.label.shape
    rgb = np.empty((rows, cols, 3), np.uint8)
    rgb[:] = UNKNOWN
    rgb[topdown.label == 0] = TRAVERSABLE
    by_ray = _free_by_ray(topdown)
    rgb[by_ray] = FREE_BY_RAY
    rgb[topdown.label == 1] = OBSTACLE
    k = int(max(1, min(8, 640 // max(rows, cols, 1))))
    img = Image.fromarray(np.kron(rgb, np.ones((k, k, 1), np.uint8)))
    width = max(img.width, 420)
    canvas = Image.new("RGB", (width, img.height + 46), (255, 255, 255))
    canvas.paste(img, (0, 0))
    draw = ImageDraw.Draw(canvas)
    font = ImageFont.load_default()
    y = img.height + 6
    x = 6
    legend = [("traversable", TRAVERSABLE), ("obstacle", OBSTACLE),
              ("unknown (no points)", UNKNOWN)]
    if by_ray.any():
        legend[1:1] = [("free (rays)", FREE_BY_RAY)]
    for name, colour in legend:
        draw.rectangle([x, y, x + 12, y + 12], fill=colour, outline=(0, 0, 0))
        draw.text((x + 17, y), name, fill=(0, 0, 0), font=font)
        x += 22 + int(draw.textlength(name, font=font)) + 14
    draw.text((6, y + 18), topdown.caption(), fill=(60, 60, 60), font=font)
    return np.asarray(canvas)


def _free_by_ray(topdown) -> np.ndarray:
    """(rows, cols) bool: the cells free by ray (a frame map's ``known_by`` 2)."""
    layers = getattr(topdown, "layers", {})
    if "known_by" not in layers:
        return np.zeros(topdown.label.shape, bool)
    return layers["known_by"] == 2


def write_png(path: Path, image: np.ndarray, force: bool = False) -> None:
    """Write an (h, w, 3) uint8 picture as PNG, atomically; the path must end in .png."""
    from PIL import Image

    from tt3d.errors import OutputError

    if Path(path).suffix.lower() != ".png":
        raise OutputError(path, "the picture must be a .png path")
    with atomic_path(Path(path), force) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")


def write_map(path: Path, topdown, force: bool = False) -> list[Path]:
    """Write the map product ``path``'s suffix asks for (module doc); return its files."""
    from tt3d.errors import OutputError

    product = product_of(path)
    for p in map_paths(path):
        check_writable(p, force)
    if product == ".png":
        return write_png_map(path, topdown, force)
    if product == ".yaml":  # any map with a label grid, a cell and its west/north edges
        from tt3d.io import rosmap

        return rosmap.write(path, topdown, force)
    if not hasattr(topdown, "layers"):
        raise OutputError(path, "the fused map is written as .png or .yaml")
    if topdown.missing_bands():
        raise OutputError(path, f"this map has no {', '.join(topdown.missing_bands())} "
                                "(kept by an earlier tt3d); write it as .png or .yaml")
    if product == ".tif":
        from tt3d.io import geotiff

        return geotiff.write(path, topdown, force)
    return write_npz(path, topdown, force)


def write_npz(path: Path, topdown, force: bool = False) -> list[Path]:
    """Every layer (``TopDownMap.BANDS``: max_score, label, mean_score, obstacle_fraction,
    count, min_height, max_height; label int8, count int64, the rest float32) and where
    the grid lies: cell_m, corner (3,), col_axis, row_axis, up (3,), west_north (2,), crs
    (WKT or EPSG:n, '' none), threshold, sidecar (the PNG sidecar's JSON)."""
    from tt3d.io.npy import savez

    layers = {k: v if v.dtype.kind in "iu" else v.astype(np.float32)
              for k, v in topdown.bands().items()}
    with atomic_path(Path(path), force) as tmp:
        savez(tmp, dict(**layers, cell_m=np.float64(topdown.cell), corner=topdown.corner,
                        col_axis=topdown.frame.right, row_axis=-topdown.frame.forward,
                        up=topdown.frame.up, west_north=np.array(topdown.west_north),
                        crs=np.array(topdown.crs or ""),
                        threshold=np.float64(topdown.threshold),
                        sidecar=np.array(json.dumps(topdown.sidecar()))),
              compress=True)  # grids of mostly unknown cells deflate well and fast
    return [Path(path)]


def write_png_map(png: Path, topdown, force: bool = False) -> list[Path]:
    """Write the PNG, the NPY grid (``topdown.npy()``: for a frame, float32 max score, NaN
    unknown) and the JSON sidecar."""
    png_path, npy_path, json_path = map_paths(png)
    for p in (png_path, npy_path, json_path):
        check_writable(p, force)
    with atomic_path(npy_path, force) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, topdown.npy())
    with atomic_path(json_path, force) as tmp:
        side = topdown.sidecar() | {"grid": npy_path.name, "picture": png_path.name}
        tmp.write_text(json.dumps(side, indent=2) + "\n")
    write_png(png_path, render_png(topdown), force)
    return [png_path, npy_path, json_path]
