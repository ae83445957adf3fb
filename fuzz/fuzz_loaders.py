"""Coverage-guided fuzzing of every loader with atheris (``make fuzz``).

    .venv/bin/python fuzz/fuzz_loaders.py -max_total_time=300 fuzz/corpus_dir

The first byte of an input picks the format, the rest is the file. A loader may return a
cloud or raise InputError (a one-line error naming the file); any other exception, a hang
(-timeout) or a giant allocation (-rss_limit_mb) is a finding, saved by libFuzzer as
crash-*/timeout-*/oom-* files.
"""

import sys
import tempfile
import warnings
from pathlib import Path

import atheris

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# numba kernels are compiled from their bytecode: instrumenting them would break them
with atheris.instrument_imports(include=["tt3d"], exclude=["tt3d.io.lzf", "tt3d.engine"]):
    import tt3d.io  # noqa: F401  (every loader, instrumented for coverage)
    import tt3d.io.h5seq  # noqa: F401
    from tt3d.errors import InputError
from fuzz.corpus import FORMATS, load

TMP = Path(tempfile.mkdtemp(prefix="tt3d-fuzz-"))
tt3d.io.h5seq.PROBE_SECONDS = 5.0  # a hang the probe refuses is handled, not a finding
warnings.simplefilter("error")  # a warning is a message that is not one clean line


def one_input(data: bytes) -> None:
    if not data:
        return
    fmt = FORMATS[data[0] % len(FORMATS)]
    try:
        load(TMP, fmt, data[1:])
    except InputError:
        pass


def write_seeds(folder: Path) -> None:
    from fuzz.corpus import seeds

    folder.mkdir(parents=True, exist_ok=True)
    for k, fmt in enumerate(FORMATS):
        (folder / f"seed_{fmt}").write_bytes(bytes([k]) + seeds()[fmt])


if __name__ == "__main__":
    corpus = [a for a in sys.argv[1:] if not a.startswith("-")]
    if corpus:
        write_seeds(Path(corpus[0]))
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()
