"""Property-based fuzzing of every parser (bounded: about 40 mutated files a format): a
loader returns a cloud or raises InputError, never anything else, never a warning.
`make fuzz` runs the coverage-guided atheris harness on the same loaders for longer."""

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzz.corpus import FORMATS, load, seeds
from tt3d.errors import InputError

SEEDS = seeds()


@st.composite
def mutated(draw, fmt):
    data = bytearray(SEEDS[fmt])
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "cut", "insert", "digit", "zero"]))
        at = draw(st.integers(0, max(0, len(data) - 1)))
        if kind == "flip" and data:
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif kind == "cut":
            del data[at:]
        elif kind == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "digit" and data:  # numbers in headers: make them lie
            data[at:at + 1] = draw(st.sampled_from([b"9", b"0", b"99999999999", b"-1"]))
        elif kind == "zero":
            data[at:at + 8] = b"\0" * 8
    return bytes(data)


@pytest.mark.parametrize("fmt", FORMATS)
def test_mutated_files_give_a_cloud_or_an_input_error(fmt):
    @settings(max_examples=40, deadline=None, database=None, print_blob=False,
              suppress_health_check=[HealthCheck.too_slow])
    @given(mutated(fmt))
    def check(data):
        with tempfile.TemporaryDirectory() as d:
            try:
                load(Path(d), fmt, data)
            except InputError as e:
                assert "\n" not in str(e)

    check()


def test_corpora_cover_every_reader_of_the_registry():
    """The fuzz and hostile corpora come from ``io.FORMATS``: a new reader is fuzzed and
    attacked from the day it is registered (its seed writer must exist)."""
    from tests.hostile import CASES
    from tt3d import io

    readers = {n for n, f in io.FORMATS.items() if f.read is not None}
    assert readers <= set(SEEDS) and readers <= set(FORMATS)
    assert readers <= {fmt for fmt, _, _ in CASES}
    for fmt in readers:  # each seed is a readable file of its format
        with tempfile.TemporaryDirectory() as d:
            load(Path(d), fmt, SEEDS[fmt])
