"""Map files: a PNG picture with a legend, the NPY grid and a JSON sidecar beside it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tt3d.io.atomic import atomic_path, check_writable

TRAVERSABLE = (59, 76, 192)
OBSTACLE = (180, 4, 38)
UNKNOWN = (235, 235, 235)


def map_paths(png: Path) -> tuple[Path, Path, Path]:
    """``x.png`` -> (x.png, x.npy, x.json)."""
    png = Path(png)
    return png, png.with_suffix(".npy"), png.with_suffix(".json")


def check_map_writable(png: Path, force: bool) -> None:
    for p in map_paths(png):
        check_writable(p, force)


def render_png(topdown) -> np.ndarray:
    """A map (``label`` (rows, cols), ``caption()``) -> uint8 RGB picture with a legend
    strip, as an (h, w, 3) array. Maps: maps.TopDownMap, batch.fuse.FusedMap."""
    from PIL import Image, ImageDraw, ImageFont

    rows, cols = topdown.label.shape
    rgb = np.empty((rows, cols, 3), np.uint8)
    rgb[:] = UNKNOWN
    rgb[topdown.label == 0] = TRAVERSABLE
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
    for name, colour in (("traversable", TRAVERSABLE), ("obstacle", OBSTACLE),
                         ("unknown (no points)", UNKNOWN)):
        draw.rectangle([x, y, x + 12, y + 12], fill=colour, outline=(0, 0, 0))
        draw.text((x + 17, y), name, fill=(0, 0, 0), font=font)
        x += 22 + int(draw.textlength(name, font=font)) + 14
    draw.text((6, y + 18), topdown.caption(), fill=(60, 60, 60), font=font)
    return np.asarray(canvas)


def write_png(path: Path, image: np.ndarray, force: bool = False) -> None:
    """Write an (h, w, 3) uint8 picture as PNG, atomically; the path must end in .png."""
    from PIL import Image

    from tt3d.errors import OutputError

    if Path(path).suffix.lower() != ".png":
        raise OutputError(path, "the picture must be a .png path")
    with atomic_path(Path(path), force) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")


def write_map(png: Path, topdown, force: bool = False) -> list[Path]:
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
