"""GeoTIFF maps (rasterio, GDAL in its wheel): one float32 band per layer of a
``tt3d.maps.TopDownMap``, in the cloud's coordinate system where it has one.

Bands, in order (``TopDownMap.BANDS``; each band's description is its name): max_score,
label (1 obstacle, 0 traversable, NaN unknown), mean_score, obstacle_fraction, count,
min_height, max_height. NaN is the nodata value. The transform puts the top-left pixel's
outer corner at ``TopDownMap.west_north`` with square pixels of the cell size: for a world
frame (a LAS tile) the file's own easting and northing, so GIS tools overlay it on the tile.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tt3d.io.atomic import atomic_path


def layers_of(topdown) -> dict[str, np.ndarray]:
    """Every layer (``TopDownMap.bands``) as float32 (rows, cols); unknown label NaN."""
    out = {k: np.asarray(v, np.float32) for k, v in topdown.bands().items()}
    out["label"][topdown.label < 0] = np.nan
    return out


def write(path: Path, topdown, force: bool = False) -> list[Path]:
    """Write the map as a GeoTIFF (deflate-compressed, tiled)."""
    import rasterio
    from affine import Affine
    from rasterio.crs import CRS

    from tt3d.errors import OutputError

    layers = layers_of(topdown)
    rows, cols = topdown.score.shape
    west, north = topdown.west_north
    crs = None
    if topdown.crs:
        try:
            crs = CRS.from_user_input(topdown.crs)
        except rasterio.errors.CRSError as e:
            raise OutputError(path, f"the cloud's coordinate system is not one GDAL knows: "
                                    f"{str(e).splitlines()[0]}") from None
    profile = {"driver": "GTiff", "width": cols, "height": rows, "count": len(layers),
               "dtype": "float32", "nodata": np.nan, "crs": crs,
               # from_origin's product warns with affine >= 3: the same matrix, written out
               "transform": Affine(topdown.cell, 0.0, west, 0.0, -topdown.cell, north),
               "compress": "deflate"}
    if rows >= 256 and cols >= 256:
        profile |= {"tiled": True, "blockxsize": 256, "blockysize": 256}
    with atomic_path(Path(path), force) as tmp, rasterio.open(tmp, "w", **profile) as dst:
        for k, name in enumerate(layers, start=1):
            dst.write(layers[name], k)
            dst.set_band_description(k, name)
        dst.update_tags(software="tt3d", threshold=repr(topdown.threshold),
                        up=" ".join(repr(float(v)) for v in topdown.frame.up),
                        frame=topdown.frame.method)
    return [Path(path)]
