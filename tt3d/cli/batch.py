"""``tt3d batch`` (a sequence into one results file) and ``tt3d report`` (what it holds)."""

import json
from pathlib import Path

import typer

from tt3d.cli.app import app
from tt3d.cli.common import Progress, frame_list, memory_limit, pct, run, show_notes
from tt3d.cli.options import (
    FORMAT,
    FUSE_RULE,
    MAP,
    MAP_FORMAT,
    MAX_MEMORY,
    QUIET,
    READ,
    SCORE,
    TRACEBACK,
    uses,
)
from tt3d.errors import ParameterError


@app.command()
@uses(read=READ.without("index"), score_params=SCORE, map_options=MAP)
def batch(
    inputs: list[str] = typer.Argument(..., metavar="IN...", help="Frames: files, folders, "
                                       "globs ('run/*.pcd'), HDF5 sequences, ROS bags "
                                       "(BAG or BAG:TOPIC)."),
    output: Path = typer.Option(..., "-o", "--output", help="The HDF5 results file (.h5), "
                                "or a scored bag: X.bag (ROS 1), or a folder with "
                                "--bag-storage (ROS 2); its results file is X.tt3d.h5 "
                                "beside it."),
    bag_storage: str | None = typer.Option(None, "--bag-storage", help="-o is a ROS 2 bag "
                                              "folder, in this storage: mcap or sqlite3."),
    copy_topics: bool = typer.Option(False, "--copy-topics", help="The scored bag also "
                                     "gets every other topic of the input (same ROS "
                                     "version)."),
    per_frame: Path | None = typer.Option(None, "--per-frame", help="Also write each "
                                             "frame's scored cloud and map into this folder."),
    per_frame_format: str = typer.Option("ply", "--per-frame-format", help="Format of the "
                                         "per-frame clouds: ply, pcd, npz, npy, las."),
    map_format: str = MAP_FORMAT,
    workers: int = typer.Option(0, help="Worker processes; 0 = one per core."),
    scheduler: str | None = typer.Option(None, help="Dask scheduler address "
                                            "(tcp://HOST:PORT): score on that cluster."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run: "
                                "frames already scored are skipped."),
    no_map: bool = typer.Option(False, "--no-map", help="Store no per-frame maps."),
    tau: bool = typer.Option(False, "--tau", help="Also store tau (--method paper)."),
    fuse: bool = typer.Option(False, "--fuse", help="Build one world-frame map of the "
                              "sequence (needs --poses)."),
    poses: Path | None = typer.Option(None, "--poses", help="Trajectory: TUM (key tx ty "
                                         "tz qx qy qz qw) or key + 3x4 matrix rows."),
    pose_key: str = typer.Option("auto", "--pose-key", help="Match poses by 'time' "
                                 "(frame timestamps) or 'index'; auto: time when every "
                                 "frame has a timestamp."),
    pose_tolerance: float = typer.Option(0.1, "--pose-tolerance", help="Seconds (or "
                                         "frames) a frame may lie past the trajectory's "
                                         "ends."),
    fuse_cell: float = typer.Option(0.1, "--fuse-cell", help="World map cell, metres."),
    fuse_map: Path | None = typer.Option(None, "--fuse-map", help="World map PNG; "
                                            "default OUT-stem.fused.png."),
    fuse_rule: str = FUSE_RULE,
    max_memory: float | None = MAX_MEMORY,
    frame_timeout: float = typer.Option(900.0, "--frame-timeout", help="Seconds a frame may "
                                        "take (from its submission); a frame that hangs "
                                        "fails and its worker is replaced. 0 = no limit."),
    csv_path: Path | None = typer.Option(None, "--csv", help="Per-frame CSV; default "
                                            "OUT-stem.frames.csv."),
    plot: Path | None = typer.Option(None, "--plot", help="Per-frame plot PNG; default "
                                        "OUT-stem.frames.png."),
    fmt: str | None = FORMAT,
    force: bool = typer.Option(False, "--force", help="Start anew over existing outputs."),
    as_json: bool = typer.Option(False, "--json", help="Print the run's record as JSON."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="No progress bar; errors and "
                               "the failure count only."),
    traceback: bool = TRACEBACK,
    *, read, score_params, map_options,
):
    """Score every frame of a sequence into one HDF5 results file; resumable and parallel.

    Exit 0 when every frame scored, 1 when any frame failed (each is recorded with its
    error), 130 when interrupted (finished frames are kept; continue with --resume)."""
    from dataclasses import replace

    from tt3d.batch.runner import BatchConfig, run_batch

    progress = Progress(quiet)
    show_notes(quiet)

    def tool():
        cfg = BatchConfig(
            inputs=tuple(inputs), output=output, params=replace(score_params, threads=0),
            read=read, fmt=fmt,
            map_options=None if no_map else replace(map_options, up=score_params.up),
            tau=tau, per_frame=per_frame, per_frame_format=per_frame_format,
            map_format=map_format, bag_storage=bag_storage, copy_topics=copy_topics,
            workers=workers, threads=score_params.threads, scheduler=scheduler,
            resume=resume, force=force, fuse=fuse, poses=poses, pose_key=pose_key,
            pose_tolerance=pose_tolerance, fuse_cell=fuse_cell, fuse_map=fuse_map,
            fuse_rule=fuse_rule, csv=csv_path, plot=plot,
            max_memory=memory_limit(max_memory), frame_timeout=frame_timeout)
        try:
            return run_batch(cfg, progress)
        finally:
            progress.close()

    rec = run(tool, traceback)
    if as_json:
        typer.echo(json.dumps(rec))
    else:
        rate = rec["frames_per_second"]
        typer.echo(f"tt3d batch: {rec['frames']} frames: {rec['scored']} scored, "
                   f"{rec['failed_now']} failed, {rec['skipped']} done before; "
                   f"{rec['seconds']:.1f} s"
                   + (f" ({rate:.2f} frames/s)" if rate else "") + f"; {rec['results']}",
                   err=True)
        if rec.get("bag"):
            b = rec["bag"]
            typer.echo(f"  scored bag {b['bag']} ({b['storage']}): "
                       + ", ".join(f"{t} {n}" for t, n in sorted(b["messages"].items()))
                       + (f"; {b['frames_unscored']} failed frames sent unscored"
                          if b["frames_unscored"] else "")
                       + (f"; {b['frames_not_sent']} failed frames not sent (no points)"
                          if b["frames_not_sent"] else ""), err=True)
        if rec.get("rescored_changed"):
            typer.echo(f"  {rec['rescored_changed']} frames whose input changed since they "
                       "were scored were scored again", err=True)
        if rec["failed"]:
            typer.echo(f"  {rec['failed']} failed frames in the file (tt3d report "
                       f"{rec['results']} lists them)", err=True)
    if rec["interrupted"]:
        typer.echo(f"tt3d: interrupted; {rec['frames'] - rec['missing']} frames saved in "
                   f"{rec['results']}; continue with --resume", err=True)
        raise typer.Exit(130)
    if rec["failed"]:
        raise typer.Exit(1)


@app.command()
def report(
    results: Path = typer.Argument(..., metavar="RESULTS", help="A tt3d batch results file."),
    maps: Path | None = typer.Option(None, "--maps", help="Render every frame's map into "
                                        "this folder."),
    frames: str | None = typer.Option(None, "--frames", help="With --maps: only these "
                                         "frames, e.g. 0,10,20 or 100..200."),
    csv_path: Path | None = typer.Option(None, "--csv", help="Write the per-frame CSV."),
    plot: Path | None = typer.Option(None, "--plot", help="Write the per-frame plot PNG."),
    fuse_map: Path | None = typer.Option(None, "--fuse-map", help="Write the fused world "
                                            "map (runs made with --fuse)."),
    fuse_rule: str = FUSE_RULE,
    map_format: str = MAP_FORMAT,
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    quiet: bool = QUIET,
    traceback: bool = TRACEBACK,
):
    """The summary of a results file: counts, failures, timings; renders maps from it."""
    from tt3d.batch import report as rep

    def tool():
        from tt3d.io.mapfiles import MAP_FORMATS

        if map_format not in MAP_FORMATS:
            raise ParameterError("map_format", f"must be one of {list(MAP_FORMATS)}, got "
                                               f"{map_format!r}")
        pick = None if frames is None else set(frame_list(frames))
        rec = rep.summary(results)
        suffix = MAP_FORMATS[map_format]
        rep.plan_report(results, csv_path, plot, fuse_map, maps, pick, force, suffix)
        written = []
        if csv_path is not None:
            written.append(str(rep.write_csv(results, csv_path, force)))
        if plot is not None:
            written.append(str(rep.write_plot(results, plot, force)))
        if maps is not None:
            written += [str(p) for p in rep.write_maps(results, maps, force, pick, suffix)]
        if fuse_map is not None:
            from tt3d.batch.fuse import RULES

            if fuse_rule not in RULES:
                raise ParameterError("fuse_rule", f"must be one of {list(RULES)}, got "
                                                  f"{fuse_rule!r}")
            fused = rep.write_fused(results, fuse_map, force, fuse_rule)
            if fused is None:
                raise ParameterError(f"{results}: no frame has fuse data (run batch --fuse)")
            written += fused["outputs"]
        return rec | {"outputs": written}

    rec = run(tool, traceback)
    if as_json:
        typer.echo(json.dumps(rec))
    if as_json or quiet:
        return
    s = rec["seconds_per_frame"]
    o = rec["obstacle_fraction"]
    typer.echo(f"{rec['results']} (tt3d {rec['tt3d_version']}, {rec['created']}): "
               f"{rec['frames']} frames, {rec['ok']} scored, {rec['failed']} failed, "
               + (f"{rec['damaged']} damaged, " if rec["damaged"] else "")
               + f"{rec['missing']} not done")
    if s:
        typer.echo(f"  compute per frame: median {1e3 * s['median']:.1f} ms, mean "
                   f"{1e3 * s['mean']:.1f} ms, max {1e3 * s['max']:.1f} ms")
    if o:
        typer.echo(f"  obstacle fraction: median {pct(o['median'])}, min {pct(o['min'])}, "
                   f"max {pct(o['max'])}")
    if rec["fused_frames"]:
        typer.echo(f"  fused frames: {rec['fused_frames']}")
    for f in rec["failures"][:20]:
        typer.echo(f"  failed frame {f['frame']}: {f['error']}")
    if len(rec["failures"]) > 20:
        typer.echo(f"  ... and {len(rec['failures']) - 20} more (--json lists all)")
    for p in rec["outputs"]:
        typer.echo(f"  wrote {p}")
