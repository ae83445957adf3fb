"""``tt3d eval``: a scored cloud against a truth file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tt3d import io
from tt3d.errors import InputError, ParameterError

#: the class files tt3d ships (``--classes NAME``), in tt3d/classes/
SHIPPED = Path(__file__).resolve().parents[1] / "classes"


def shipped_classes() -> list[str]:
    """The names of the class files tt3d ships."""
    return sorted(p.stem for p in SHIPPED.glob("*.yaml"))


def load_classes(name_or_path: str | Path):
    """A ``tt3d.evaluate.ClassMap`` from a shipped class file's name (``rellis3d``,
    ``semantickitti``) or a YAML file's path."""
    import yaml

    from tt3d.evaluate import ClassMap

    path = Path(name_or_path)
    if str(name_or_path) in shipped_classes():
        path = SHIPPED / f"{name_or_path}.yaml"
    elif not path.is_file():
        raise ParameterError("classes", f"{name_or_path!r} is neither a shipped class file "
                                        f"({', '.join(shipped_classes())}) nor a file")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise InputError(path, f"not a readable class file ({str(e).splitlines()[0]})"
                         ) from None
    return ClassMap.from_dict(data, str(path))


def evaluate_files(scored: Path, labels: Path, classes: str | Path | None = None) -> dict:
    """``tt3d eval``: a scored cloud against a truth file (tt3d simulate's NPZ, any cloud
    with a ``label`` field, or a SemanticKITTI / RELLIS-3D ``.label`` file, one uint32 a
    point, the lower 16 bits the class). ``classes``: a class file (``load_classes``) that
    maps the truth's ids to traversable / obstacle / left out; without one, ids > 0 are
    obstacles, 0 traversable, < 0 left out (tt3d simulate's convention)."""
    from tt3d.evaluate import evaluate
    from tt3d.io.columns import scored_fields

    class_map = None if classes is None else load_classes(classes)
    s = io.load(scored)
    if scored_fields(s) is None:
        raise InputError(scored, "not a scored cloud: no tt3d_score and tt3d_label fields")
    score, label = scored_fields(s)
    truth, distance = _truth(labels, score.shape)
    if truth.shape != score.shape:
        raise InputError(labels, f"truth has shape {truth.shape}, the scored cloud "
                                 f"{score.shape}")
    if distance is None:
        distance = np.linalg.norm(s.xyz - s.origin, axis=-1)
    ids = truth
    if class_map is not None:
        truth = class_map.truth(ids)
    rec = evaluate(score, label, truth, distance, valid=s.valid)
    if class_map is not None:
        rec["classes"] = class_map.name
        rec["by_class"] = _by_class(class_map, ids, label, score)
    return {"scored": str(scored), "labels": str(labels)} | rec


def _by_class(class_map, ids, label, score) -> dict:
    """{class name: points scored, and the share called obstacle} of each class present."""
    ok = (label >= 0) & np.isfinite(score)
    out = {}
    for k, (name, role) in sorted(class_map.classes.items()):
        m = ok & (ids == k)
        if m.any():
            out[name] = {"role": role, "points": int(m.sum()),
                         "obstacle_share": float((label[m] == 1).mean())}
    return out


def _truth(path: Path, shape: tuple):
    """(truth ids, distance or None) of a truth file; a ``.label`` file takes ``shape``."""
    if Path(path).suffix == ".label":
        try:
            raw = np.fromfile(path, dtype="<u4")
        except OSError as e:
            raise InputError(path, f"cannot read ({e.strerror or e})") from None
        if raw.size != int(np.prod(shape)):
            raise InputError(path, f"holds {raw.size} labels, the scored cloud "
                                   f"{int(np.prod(shape))} points (a label a point of the "
                                   "scan: score it to .npz, which keeps every point)")
        return (raw & 0xFFFF).astype(np.int64).reshape(shape), None
    if Path(path).suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            if "label" in z.files and "xyz" not in z.files:
                key = "true_distance" if "true_distance" in z.files else "distance"
                dist = z[key] if key in z.files else None
                dist = None if dist is None else np.where(dist > 0, dist, np.nan)
                return z["label"].astype(np.int64), dist
    c = io.load(path)
    if "label" not in c.fields:
        raise InputError(path, "no label field to evaluate against")
    return np.asarray(c.fields["label"]).astype(np.int64), np.linalg.norm(
        c.xyz - c.origin, axis=-1)
