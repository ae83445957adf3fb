"""``tt3d simulate``: scene files to ToF frames and sequences with ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tt3d.camera import camera_yaml
from tt3d.errors import ParameterError
from tt3d.io.atomic import atomic_path, check_folder
from tt3d.io.plan import check_plan


def _sim_spec(spec_path: Path, seed: int | None, outdir: Path):
    """The scene file (with ``seed`` if given) and the output folder, which must exist."""
    import dataclasses

    from tt3d import sim

    spec = sim.load_spec(spec_path)
    if seed is not None:
        spec = dataclasses.replace(spec, seed=seed)
    outdir = Path(outdir)
    check_folder(outdir)
    return spec, outdir


def simulate_to(spec_path: Path, outdir: Path, seed: int | None = None,
                force: bool = False) -> dict:
    """``tt3d simulate``: a scene file -> a ToF frame (NPZ + camera file), the organized
    cloud with labels (PCD) and the scene as used (YAML), in ``outdir``."""

    import yaml

    from tt3d import sim
    from tt3d.io import npy, pcd

    spec, outdir = _sim_spec(spec_path, seed, outdir)
    base = outdir / spec.name
    paths = {k: base.with_name(f"{spec.name}{ext}") for k, ext in (
        ("frame", ".npz"), ("camera", ".camera.yaml"), ("cloud", ".pcd"),
        ("scene", ".scene.yaml"))}
    check_plan(paths.values(), [spec_path], force)
    f = sim.simulate(spec.scene, spec.camera, spec.seed, spec.noise, spec.artefacts,
                     spec.robot)
    cam = spec.camera.model()
    with atomic_path(paths["frame"], force) as tmp:
        arrays = {"distance": np.nan_to_num(f.distance), "label": f.label, "kind": f.kind}
        if f.amplitude is not None:
            arrays |= {"amplitude": f.amplitude, "true_distance": f.true_distance,
                       "mixed": f.mixed}
        npy.savez(tmp, arrays, compress=True)
    with atomic_path(paths["camera"], force) as tmp:
        tmp.write_text(camera_yaml(cam))
    n = f.label.size
    xyz = f.xyz.reshape(n, 3).astype(np.float32)
    with atomic_path(paths["cloud"], force) as tmp:
        pcd.write(tmp, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
                        "label": f.label.reshape(n), "kind": f.kind.reshape(n)},
                  f.label.shape, (0.0, 0.0, 0.0))
    with atomic_path(paths["scene"], force) as tmp:
        used = yaml.safe_load(Path(spec_path).read_text()) | {"seed": spec.seed}
        tmp.write_text(yaml.safe_dump(used, sort_keys=False))
    counts = {sim.LABEL_NAMES.get(int(k), "invalid"): int((f.label == k).sum())
              for k in np.unique(f.label)}
    return {"scene": str(spec_path), "name": spec.name, "seed": spec.seed,
            "artefacts": spec.artefacts, "shape": list(f.label.shape), "labels": counts,
            "outputs": [str(p) for p in paths.values()]}


def simulate_sequence_to(spec_path: Path, outdir: Path, frames: int, step: float,
                         seed: int | None = None, force: bool = False) -> dict:
    """``tt3d simulate --frames N``: the camera drives ``step`` m forward per frame. Writes
    NAME.h5 (an HDF5 sequence: distance, amplitude, label, timestamp at 10 Hz; camera as an
    attribute), NAME.poses.txt (TUM, world from camera) and NAME.scene.yaml."""

    import yaml

    from tt3d import sim
    from tt3d.batch.poses import tum_text
    from tt3d.io import h5seq

    if frames < 1 or not (np.isfinite(step) and step >= 0):
        raise ParameterError(f"frames must be >= 1 and step >= 0 m, got {frames}, {step}",
                             params=("frames", "step"))
    spec, outdir = _sim_spec(spec_path, seed, outdir)
    paths = {k: outdir / f"{spec.name}{ext}" for k, ext in (
        ("sequence", ".h5"), ("poses", ".poses.txt"), ("scene", ".scene.yaml"))}
    check_plan(paths.values(), [spec_path], force)
    h, w = spec.camera.height, spec.camera.width
    distance = np.zeros((frames, h, w), np.float32)
    amplitude = np.zeros((frames, h, w), np.float32) if spec.artefacts else None
    label = np.zeros((frames, h, w), np.int8)
    poses = np.zeros((frames, 4, 4))
    for k, (f, pose) in enumerate(sim.simulate_sequence(spec, frames, step)):
        distance[k] = np.nan_to_num(f.distance)
        label[k] = f.label
        if amplitude is not None:
            amplitude[k] = f.amplitude
        poses[k] = pose
    stamps = 0.1 * np.arange(frames)
    h5seq.write_sequence(paths["sequence"], distance=distance, amplitude=amplitude,
                         camera_text=camera_yaml(spec.camera.model()), timestamp=stamps,
                         extra={"label": label}, force=force)
    with atomic_path(paths["poses"], force) as tmp:
        tmp.write_text(tum_text(stamps, poses))
    with atomic_path(paths["scene"], force) as tmp:
        used = yaml.safe_load(Path(spec_path).read_text()) | {"seed": spec.seed,
                                                             "frames": frames, "step": step}
        tmp.write_text(yaml.safe_dump(used, sort_keys=False))
    return {"scene": str(spec_path), "name": spec.name, "seed": spec.seed, "frames": frames,
            "step_m": step, "shape": [h, w], "outputs": [str(p) for p in paths.values()]}
