"""Regenerate the pictures in docs/ from real runs of tt3d.

    .venv/bin/python docs/make_figures.py             # method.md and README pictures
    .venv/bin/python docs/make_figures.py --gallery   # docs/gallery.md pictures
    .venv/bin/python docs/make_figures.py --camera    # only the MARV camera beside its map

Scores the bundled demo frame and, when ../shared/data is present, real frames, and writes
docs/images/*.png: top-down maps, per-pixel score images, ground truth, 3D views, sweeps.
"""

import sys
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tt3d import io  # noqa: E402
from tt3d.colors import score_colors  # noqa: E402
from tt3d.engine.score import score_cloud  # noqa: E402
from tt3d.io.mapfiles import OBSTACLE, TRAVERSABLE, render_png  # noqa: E402
from tt3d.maps import top_down_map  # noqa: E402
from tt3d.params import ScoreParams  # noqa: E402

IMAGES = ROOT / "docs" / "images"
FRAMES = {
    "demo": ROOT / "data" / "camcube_container.pcd",
    "pcl_frame": ROOT.parent / "shared" / "data" / "pcl_organized" /
    "frame_20121214T142255.814212.pcd",
}


def save(arr, name, scale=1):
    img = Image.fromarray(np.asarray(arr, np.uint8))
    if scale > 1:
        img = img.resize((img.width * scale, img.height * scale), Image.NEAREST)
    img.save(IMAGES / name)
    print(f"wrote docs/images/{name}")


def main():
    IMAGES.mkdir(parents=True, exist_ok=True)
    for tag, path in FRAMES.items():
        if not path.exists():
            print(f"skip {path}: not present")
            continue
        cloud = io.load(path)
        for method in ("slope", "paper"):
            figures(cloud, tag if method == "slope" else f"{tag}_paper", method)


def figures(cloud, tag, method):
    """Score, labels, truth (simulated frames), map and a strip of them, for one method."""
    result = score_cloud(cloud, ScoreParams(method=method))
    print(f"{tag}: radii {result.radii}, threshold {result.threshold:.4g}, "
          f"obstacle fraction {result.obstacle_fraction:.3f}, timings "
          + ", ".join(f"{k} {v:.3f} s" for k, v in result.timings.items()))
    scale = 2 if cloud.shape[0] < 300 else 1
    save(score_colors(result.score, result.threshold), f"{tag}_score.png", scale)
    labels = np.full(cloud.shape + (3,), 235, np.uint8)
    labels[result.label == 0] = TRAVERSABLE
    labels[result.label == 1] = OBSTACLE
    save(labels, f"{tag}_labels.png", scale)
    if "label" in cloud.fields:  # simulated frames carry ground truth
        truth = np.full(cloud.shape + (3,), 235, np.uint8)
        truth[cloud.fields["label"] == 0] = TRAVERSABLE
        truth[cloud.fields["label"] > 0] = OBSTACLE
        save(truth, f"{tag}_truth.png", scale)
    m = top_down_map(cloud.xyz, result.score, result.valid, cloud.origin, result.threshold,
                     0.05 if tag.startswith("demo") else 0.02)
    save(render_png(m), f"{tag}_map.png")
    parts = [f"{tag}_truth.png"] if "label" in cloud.fields else []
    strip([*parts, f"{tag}_score.png", f"{tag}_labels.png"], f"{tag}_strip.png")


def strip(names, out):
    ims = [Image.open(IMAGES / n) for n in names]
    canvas = Image.new("RGB", (sum(i.width for i in ims) + 10 * (len(ims) - 1),
                               max(i.height for i in ims)), (255, 255, 255))
    x = 0
    for im in ims:
        canvas.paste(im, (x, 0))
        x += im.width + 10
    canvas.save(IMAGES / out)
    print(f"wrote docs/images/{out}")


if __name__ == "__main__" and not {"--gallery", "--camera"} & set(sys.argv):
    main()


GALLERY = {  # tag: (path or scene, reading options, score parameters, sweep scales)
    "sim_ditch": ("data/scenes/ditch_curb_poles.yaml", {}, {}, range(1, 13)),
    "pcl_floor_box": (FRAMES["pcl_frame"], {}, {}, range(2, 12)),
    "azure_kinect": (ROOT.parent / "shared" / "data" / "azure_kinect_pyk4a" /
                     "depth_nfov_unbinned_640x576_mm.png", {}, {}, range(2, 12)),
    "forest_lidar": (ROOT.parent / "shared" / "data" / "monoforce_offroad" /
                     "DERIVED_marv_organized_128x1024_xyzi.pcd", {}, {"radii": (0.5, 30.0)},
                     range(2, 12)),
}


def gallery():
    """docs/gallery.md's pictures: map, 3D view and scale sweep of each frame."""
    import tempfile

    from tt3d.render import sweep, view
    from tt3d.tools.simulate import simulate_to

    with tempfile.TemporaryDirectory() as tmp:
        for tag, (src, _read, kw, scales) in GALLERY.items():
            src = Path(src) if Path(src).is_absolute() else ROOT / src
            if src.suffix == ".yaml":
                rec = simulate_to(src, Path(tmp), force=True)
                src = Path(rec["outputs"][0])
            if not src.exists():
                print(f"skip {tag}: {src} not present")
                continue
            cloud = io.load(src)
            result = score_cloud(cloud, ScoreParams(**kw))
            print(f"gallery {tag}: {cloud.size} points, radii {result.radii}, obstacle "
                  f"fraction {result.obstacle_fraction:.3f}")
            cell = 0.02 if tag in ("pcl_floor_box", "azure_kinect") else 0.05
            m = top_down_map(cloud.xyz, result.score, result.valid, cloud.origin,
                             result.threshold, cell if tag != "forest_lidar" else 0.2)
            save(render_png(m), f"gallery_{tag}_map.png")
            save(view(cloud, result.score, result.threshold, "oblique"),
                 f"gallery_{tag}_view.png")
            save(view(cloud, result.score, result.threshold, "sensor"),
                 f"gallery_{tag}_sensor.png")
            save(sweep(cloud, list(scales), cell=cell if tag != "forest_lidar" else 0.2),
                 f"gallery_{tag}_sweep.png")


MONOFORCE = ROOT.parent / "shared" / "data" / "monoforce_offroad"


def camera_beside_map(robot="marv", stamp="1727353472_601360559"):
    """``gallery_NAME_camera_map.png``: the robot's front camera beside the default map of
    its lidar scan at the same instant (``tt3d score SCAN --map``, no options)."""
    from tt3d.frame import process_frame
    from tt3d.params import MapOptions

    scan = MONOFORCE / f"DERIVED_{robot}_organized_128x1024_xyzi.pcd"
    camera = MONOFORCE / f"{robot}_{stamp}_camera_front.png"
    if not (scan.exists() and camera.exists()):
        print(f"skip {robot}: its scan or camera image is not present")
        return
    products = process_frame(io.load(scan), ScoreParams(), MapOptions())
    view = Image.fromarray(render_png(products.topdown))
    photo = Image.open(camera).convert("RGB")
    photo = photo.resize((round(photo.width * view.height / photo.height), view.height))
    both = Image.new("RGB", (photo.width + view.width + 10, view.height), "white")
    both.paste(photo, (0, 0))
    both.paste(view.convert("RGB"), (photo.width + 10, 0))
    both.save(IMAGES / f"gallery_{robot}_camera_map.png")
    print(f"wrote docs/images/gallery_{robot}_camera_map.png: obstacle share "
          f"{products.result.obstacle_fraction:.3f}")


if __name__ == "__main__" and "--gallery" in sys.argv:
    gallery()
if __name__ == "__main__" and ("--gallery" in sys.argv or "--camera" in sys.argv):
    camera_beside_map()
