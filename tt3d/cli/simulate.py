"""``tt3d simulate`` (scenes with ground truth) and ``tt3d eval`` (scores against truth)."""

import json
from pathlib import Path

import typer

from tt3d.cli.app import app
from tt3d.cli.common import run
from tt3d.cli.options import QUIET, TRACEBACK


@app.command()
def simulate(
    spec: Path = typer.Argument(..., metavar="SCENE", help="Scene file (YAML), e.g. "
                                "data/scenes/container_rocks.yaml."),
    outdir: Path = typer.Option(Path("."), "-o", "--out", help="Folder for the outputs."),
    seed: int | None = typer.Option(None, "--seed", help="Overrides the scene's seed."),
    frames: int = typer.Option(1, "--frames", help="More than 1: a sequence (NAME.h5 + "
                               "NAME.poses.txt), the camera driving forward."),
    step: float = typer.Option(0.05, "--step", help="Sequences: metres driven per frame."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON record to stdout."),
    quiet: bool = QUIET,
    traceback: bool = TRACEBACK,
):
    """Simulate a ToF frame with ground truth: NAME.npz (distance, amplitude, label),
    NAME.camera.yaml, NAME.pcd (cloud + label), NAME.scene.yaml. With --frames N: an HDF5
    sequence NAME.h5 and its trajectory NAME.poses.txt (TUM) for tt3d batch."""
    from tt3d.tools.simulate import simulate_sequence_to, simulate_to

    def tool():
        if frames > 1:
            return simulate_sequence_to(spec, outdir, frames, step, seed, force)
        return simulate_to(spec, outdir, seed, force)

    rec = run(tool, traceback)
    if as_json:
        typer.echo(json.dumps(rec))
    if as_json or quiet:
        return
    if "frames" in rec:
        typer.echo(f"{rec['name']} (seed {rec['seed']}): {rec['frames']} frames of "
                   f"{rec['shape'][0]} x {rec['shape'][1]}, {rec['step_m']:g} m apart")
    else:
        typer.echo(f"{rec['name']} (seed {rec['seed']}): {rec['shape'][0]} x "
                   f"{rec['shape'][1]}, "
                   + ", ".join(f"{k} {v}" for k, v in rec["labels"].items()))
    for p in rec["outputs"]:
        typer.echo(f"  wrote {p}")


@app.command("eval")
def evaluate_cmd(
    scored: Path = typer.Argument(..., metavar="SCORED", help="A scored cloud (tt3d score "
                                  "output)."),
    labels: Path = typer.Argument(..., metavar="LABELS", help="Truth: tt3d simulate's NPZ, "
                                  "any cloud with a label field, or a SemanticKITTI / "
                                  "RELLIS-3D .label file."),
    classes: str = typer.Option(None, "--classes", metavar="NAME|FILE.yaml",
                                help="Which label ids are traversable, obstacle or left "
                                     "out: rellis3d, semantickitti, or a class file. "
                                     "Default: ids > 0 obstacle, 0 traversable."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON record to stdout."),
    traceback: bool = TRACEBACK,
):
    """Precision, recall, F1, IoU, ROC AUC of the obstacle class, by range (a ToF camera's
    bins, or a lidar's where the points reach past 7.5 m), by class with --classes, and
    the false-obstacle rates at shadow edges and beyond 6 m."""
    from tt3d.tools.evaluate import evaluate_files

    rec = run(lambda: evaluate_files(scored, labels, classes), traceback)
    if as_json:
        typer.echo(json.dumps(rec))
        return

    def f(x):
        return "n/a" if x is None else f"{x:.3f}"

    typer.echo(f"{rec['scored']} against {rec['labels']}: {rec['points']} points, "
               f"{rec['obstacles']} obstacles")
    typer.echo(f"  precision {f(rec['precision'])}  recall {f(rec['recall'])}  F1 "
               f"{f(rec['f1'])}  IoU {f(rec['iou'])}  ROC AUC {f(rec['roc_auc'])}  "
               f"unscored {f(rec['unscored'])} (counted as not obstacle)")
    for name, m in rec["by_range"].items():
        typer.echo(f"  {name:>9}: {m['points']:6d} points  F1 {f(m['f1'])}  precision "
                   f"{f(m['precision'])}  recall {f(m['recall'])}")
    for key in ("false_obstacles_shadow_edges", "false_obstacles_beyond_6m"):
        if key in rec:
            r = rec[key]
            typer.echo(f"  {key.replace('_', ' ')}: {f(r['rate'])} of {r['points']} ground "
                       "points")
    for name, c in rec.get("by_class", {}).items():
        typer.echo(f"  {name:>16} ({c['role']}): {c['points']:6d} points, "
                   f"{100 * c['obstacle_share']:.1f} % called obstacle")


@app.command("simulate-survey")
def simulate_survey(
    outdir: Path = typer.Argument(..., metavar="OUT", help="Folder for the tiles (made if "
                                  "missing)."),
    tiles: str = typer.Option("2x2", "--tiles", help="Tiles east x north, e.g. 10x10."),
    tile_m: float = typer.Option(100.0, "--tile-m", help="Tile side, metres."),
    density: float = typer.Option(10.0, "--density", help="Points per square metre."),
    seed: int = typer.Option(0, "--seed", help="Everything random follows from it."),
    fmt: str = typer.Option("laz", "--to", help="las or laz."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing tiles."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON record to stdout."),
    quiet: bool = QUIET,
    traceback: bool = TRACEBACK,
):
    """Simulated airborne-lidar survey tiles (rolling terrain, buildings, rocks) as LAS/LAZ in
    UTM 32N, with truth: classification (2 ground, 6 building, 64 rock) and an extra
    dimension label (1 obstacle). Any tiling of a region gives the same terrain and
    obstacles; the same seed gives the same files."""
    from tt3d.survey import SurveySpec
    from tt3d.tools.survey import simulate_survey_to

    def tool():
        from tt3d.cli.options import parse_shape

        shape = parse_shape(tiles, "tiles", "NXxNY (e.g. 10x10)")
        spec = SurveySpec(seed=seed, tile_m=tile_m, density=density)
        return simulate_survey_to(outdir, spec, (shape[0], shape[1]), fmt, force)

    rec = run(tool, traceback)
    if as_json:
        typer.echo(json.dumps(rec))
    elif not quiet:
        typer.echo(f"{len(rec['outputs'])} tiles, {rec['points']} points "
                   f"({rec['density']:g} a square metre), obstacles "
                   f"{100 * rec['obstacle_fraction']:.1f} %, {rec['seconds']:.1f} s")
