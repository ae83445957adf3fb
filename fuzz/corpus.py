"""Seeds for the fuzzers: one valid file of every format tt3d reads, as bytes."""

from __future__ import annotations

import tempfile
from pathlib import Path

#: encodings of a format that its first seed does not cover
VARIANTS = {"pcd_ascii": ("pcd", "organized_ascii.pcd"),
            "pcd_compressed": ("pcd", "rgb_compressed.pcd"), "ply_ascii": ("ply", "tiny_ascii.ply")}


def _formats() -> list[str]:
    """Every format of tt3d's reader registry, then the variants."""
    from tt3d import io

    return [n for n, f in io.FORMATS.items() if f.read is not None] + list(VARIANTS)


FORMATS = _formats()


def seeds() -> dict[str, bytes]:
    """format -> a small valid file (tests/hostile.py makes them with tt3d's own writers)."""
    from tests.hostile import SUFFIX, _valid

    out = {}
    with tempfile.TemporaryDirectory() as d:
        for fmt in SUFFIX:
            p = Path(d) / f"seed{SUFFIX[fmt]}"
            _valid(fmt, p)
            out[fmt] = p.read_bytes()
    root = Path(__file__).resolve().parents[1] / "tests" / "data"
    for name, (_, fixture) in VARIANTS.items():
        out[name] = (root / fixture).read_bytes()
    return out


def _suffix() -> dict[str, str]:
    from tests.hostile import SUFFIX as BASE

    return BASE | {name: BASE[fmt] for name, (fmt, _) in VARIANTS.items()}


SUFFIX = _suffix()
CAMERA = "width: 12\nheight: 10\nfx: 10\nfy: 10\ncx: 5.5\ncy: 4.5\ndepth: z\n"


def load(folder: Path, fmt: str, data: bytes):
    """Write ``data`` as a ``fmt`` file in ``folder`` and read it with tt3d: a Cloud, or an
    InputError. Anything else escaping is a bug the fuzzers report."""
    from tt3d import io
    from tt3d.io.options import ReadOptions

    p = folder / f"fuzz{SUFFIX[fmt]}"
    p.write_bytes(data)
    if fmt in ("depth", "raw"):
        (folder / "fuzz.camera.yaml").write_text(CAMERA)
    return io.load(p, None, ReadOptions(shape=(10, 12) if fmt == "raw" else None))
