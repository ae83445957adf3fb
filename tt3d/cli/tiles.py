"""``tt3d tiles``: a survey-size cloud scored tile by tile, out of core, locally or on Dask."""

import json
import sys
from pathlib import Path

import typer

from tt3d.cli.app import app
from tt3d.cli.common import run, show_notes
from tt3d.cli.options import QUIET, SCORE, TRACEBACK, uses

#: what a folder or glob of one cloud's parts leaves out: sequences and bags hold frames
_NOT_TILES = (".h5", ".hdf5", ".bag", ".mcap", ".db3")


def tile_inputs(items: list[str]) -> list[Path]:
    """Files as given; a folder gives every file of it tt3d reads (as ``tt3d batch``'s
    folders: not tt3d's outputs, not hidden; sequences and bags left out), a glob its
    matches, both in name order. InputError naming a folder or glob that gives none."""
    from tt3d import io
    from tt3d.batch.frames import glob_files, is_frame_file
    from tt3d.errors import InputError

    out = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            hits = sorted(q for q in p.iterdir() if q.is_file())
        elif not p.exists() and any(c in item for c in "*?["):
            hits = glob_files(item)
        else:
            out.append(p)
            continue
        found = [q for q in hits if is_frame_file(q) and q.suffix.lower() not in _NOT_TILES]
        if not found:
            known = sorted({s for f in io.FORMATS.values() if f.read for s in f.suffixes}
                           - set(_NOT_TILES))
            raise InputError(item, f"holds no file tt3d tiles reads ({' '.join(known)})")
        out += found
    return out


class _Lines:
    """One stderr line each tenth of a stage (nothing with -q)."""

    def __init__(self, quiet: bool):
        self.quiet, self.shown = quiet, {}

    def __call__(self, stage: str, done: int, total: int) -> None:
        step = max(1, total // 10)
        if self.quiet or (done < total and done - self.shown.get(stage, 0) < step):
            return
        self.shown[stage] = done
        print(f"tt3d tiles: {stage} {done}/{total}", file=sys.stderr, flush=True)


@app.command()
@uses(score_params=SCORE)
def tiles(
    inputs: list[str] = typer.Argument(..., metavar="IN...", help="One cloud as files: "
                                       "LAS/LAZ tiles, NPY (N, 3), any tt3d format; folders "
                                       "(every file of them tt3d reads) or globs."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for IN-stem.tt3d.laz "
                                "(each input's points with their results) and the run's "
                                "work folder (.tt3d-tiles, removed at the end)."),
    tile_m: float = typer.Option(100.0, "--tile-m", help="Tile side, metres (peak memory "
                                 "grows with the points of one tile and its halo)."),
    halo_m: float | None = typer.Option(None, "--halo-m", help="Metres of neighbours' "
                                           "points around each tile; default the score's "
                                           "reach (results then equal the untiled run's)."),
    map_path: Path | None = typer.Option(None, "--map", help="Map mosaic of the whole "
                                            "cloud: .tif (GeoTIFF, the inputs' coordinate "
                                            "system), .png, .yaml, .npz."),
    map_cell: float | None = typer.Option(None, "--map-cell", help="Mosaic cell, metres; "
                                             "default fitted to the first input."),
    to: str | None = typer.Option(None, "--to", help="Output suffix (.laz .las .ply .pcd "
                                     ".npz); default a LAS/LAZ input's own, else .ply."),
    workers: int = typer.Option(0, help="Local worker processes; 0 = one per core, 1 = "
                                "this process (every core)."),
    scheduler: str | None = typer.Option(None, help="Dask scheduler address "
                                            "(tcp://HOST:PORT): score the tiles there."),
    tile_timeout: float = typer.Option(1800.0, "--tile-timeout", help="Seconds a local "
                                       "worker may spend on one tile; past it the run stops "
                                       "(--resume goes on). 0 = no limit; not with "
                                       "--workers 1 or --scheduler."),
    resume: bool = typer.Option(False, "--resume", help="Finish a run that was stopped: "
                                "tiles already scored are kept."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    keep_work: bool = typer.Option(False, "--keep-work", help="Keep the work folder."),
    as_json: bool = typer.Option(False, "--json", help="Print the run's record as JSON."),
    quiet: bool = QUIET,
    traceback: bool = TRACEBACK,
    *, score_params,
):
    """Score one large cloud tile by tile: each tile with its neighbours' points within the
    score's reach, the whole cloud's parameters computed once, so results equal the
    untiled run's; memory bounded by a tile (and one input while writing). Exit 130 when
    interrupted (continue with --resume)."""
    from tt3d.tiles.run import TilesConfig, run_tiles

    show_notes(quiet)

    def tool():
        cfg = TilesConfig(inputs=tuple(tile_inputs(inputs)), out_dir=output,
                          params=score_params, tile_m=tile_m, halo_m=halo_m,
                          map_path=map_path, map_cell=map_cell, to=to, workers=workers,
                          scheduler=scheduler, resume=resume, force=force,
                          keep_work=keep_work, tile_timeout=tile_timeout)
        return run_tiles(cfg, _Lines(quiet))

    rec = run(tool, traceback)
    if as_json:
        typer.echo(json.dumps(rec))
    elif not quiet:
        s = rec["seconds"]
        n, files = rec["inputs"], len(rec["written"])
        typer.echo(f"tt3d tiles: {rec['points']} points in {n} input{'s' * (n != 1)}, "
                   f"{rec['tiles']} tiles ({rec['tiles_scored_now']} scored now), halo "
                   f"{rec['halo_m']:.3g} m; {sum(s.values()):.1f} s; obstacles "
                   f"{100 * (rec['obstacle_fraction'] or 0):.1f} %; {files} "
                   f"file{'s' * (files != 1)} in {output}", err=True)
