"""``tt3d simulate-survey``: simulated survey tiles (``tt3d.survey``) written as LAS/LAZ with
their coordinate system and ground truth, one tile at a time (memory bounded by a tile)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from tt3d.errors import ParameterError
from tt3d.io.atomic import atomic_path, check_folder
from tt3d.survey import BUILDING, GROUND, LAS_CLASS, ROCK, SurveySpec, tile

#: metres per LAS integer step of the tiles
SCALE = 0.001


def tile_paths(outdir: Path, tiles: tuple[int, int], fmt: str = "laz") -> list[Path]:
    """``tile_I_J.laz`` for every tile, row by row (I east, J north)."""
    nx, ny = tiles
    return [Path(outdir) / f"tile_{i:03d}_{j:03d}.{fmt}" for j in range(ny) for i in range(nx)]


def simulate_survey_to(outdir: Path, spec: SurveySpec = SurveySpec(),
                       tiles: tuple[int, int] = (2, 2), fmt: str = "laz",
                       force: bool = False) -> dict:
    """Write ``tiles`` = (nx, ny) tiles of ``spec`` into ``outdir``; return the record."""
    from tt3d.io.plan import check_plan

    if fmt not in ("las", "laz"):
        raise ParameterError("out_fmt", f"must be las or laz, got {fmt!r}")
    if not (len(tiles) == 2 and all(isinstance(v, int) and v > 0 for v in tiles)):
        raise ParameterError("tiles", f"must be two positive counts NXxNY, got {tiles}")
    if not (spec.tile_m > 0 and spec.density > 0 and np.isfinite(spec.tile_m * spec.density)):
        raise ParameterError("density", "tile size and density must be positive numbers")
    if spec.points_per_tile() > 2**31 - 1:
        raise ParameterError("density", f"{spec.points_per_tile()} points a tile: use "
                                        "smaller tiles")
    check_folder(outdir)
    paths = tile_paths(outdir, tiles, fmt)
    check_plan(paths, (), force)
    wkt = _wkt(spec.crs)
    t0 = time.perf_counter()
    points = obstacles = 0
    for path in paths:
        i, j = (int(v) for v in path.stem.split("_")[1:])
        xyz, kind = tile(spec, i, j)
        _write_tile(path, xyz, kind, spec, wkt, force)
        points += len(xyz)
        obstacles += int((kind != GROUND).sum())
    return {"outputs": [str(p) for p in paths], "tiles": list(tiles), "points": points,
            "obstacle_fraction": obstacles / points if points else None,
            "tile_m": spec.tile_m, "density": spec.density, "seed": spec.seed,
            "crs": spec.crs, "seconds": time.perf_counter() - t0}


def _wkt(crs: str) -> str:
    """The WKT of ``crs`` (LAS 1.4 point formats 6-10 carry WKT), from GDAL's database."""
    from rasterio.crs import CRS

    return CRS.from_user_input(crs).to_wkt()


def _write_tile(path: Path, xyz: np.ndarray, kind: np.ndarray, spec: SurveySpec, wkt: str,
                force: bool) -> None:
    import laspy

    h = laspy.LasHeader(point_format=6, version="1.4")
    corner = np.floor(xyz.min(axis=0)) if len(xyz) else np.zeros(3)
    h.offsets = np.asarray(spec.offset, float) + corner
    h.scales = np.full(3, SCALE)
    h.global_encoding.wkt = True
    h.vlrs.append(laspy.vlrs.known.WktCoordinateSystemVlr(wkt))
    h.add_extra_dims([laspy.ExtraBytesParams(
        name="label", type=np.uint8, description="truth: 1 obstacle, 0 ground")])
    h.system_identifier = "tt3d simulate-survey"
    las = laspy.LasData(h)
    world = xyz + np.asarray(spec.offset, float)
    las.x, las.y, las.z = world[:, 0], world[:, 1], world[:, 2]
    n = len(xyz)
    las.return_number = np.ones(n, np.uint8)
    las.number_of_returns = np.ones(n, np.uint8)
    las.classification = np.select([kind == BUILDING, kind == ROCK],
                                   [LAS_CLASS[BUILDING], LAS_CLASS[ROCK]],
                                   LAS_CLASS[GROUND]).astype(np.uint8)
    las.intensity = np.where(kind == GROUND, 400, 900).astype(np.uint16)
    las.gps_time = np.linspace(0.0, 1.0, n)
    las.label = (kind != GROUND).astype(np.uint8)
    with atomic_path(path, force) as tmp:
        las.write(str(tmp))
