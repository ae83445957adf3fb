"""tt3d.engine.heap: freed memory kept for the next score, measured as page faults."""

import os
import subprocess
import sys

import pytest

# arrays of a few MB, as a score's: glibc serves them from a heap it trims on free
_PROBE = """
import resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from tt3d.engine.heap import retain_freed_memory
    print(retain_freed_memory(), retain_freed_memory())
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(3):  # the first round grows the heap
    before = faults()
    arrays = [np.ones(400_000) for _ in range(20)]  # 20 x 3.2 MB, touched
    del arrays
print(faults() - before)
"""
PAGES = 20 * 3_200_000 // 4096


def _faults(mode: str, **env: str) -> tuple[int, str]:
    clean = {k: v for k, v in os.environ.items()
             if not k.startswith("MALLOC_") and k not in ("GLIBC_TUNABLES", "TT3D_KEEP_HEAP")}
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True,
                         text=True, check=True, env={**clean, **env}).stdout.split()
    return int(out[-1]), " ".join(out[:-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_arrays_allocated_again_reuse_the_freed_pages():
    assert _faults("plain")[0] > PAGES // 2  # glibc's default: the pages touched anew
    assert _faults("keep") == (_faults("keep")[0], "True True")
    assert _faults("keep")[0] < PAGES // 50
    off, said = _faults("keep", TT3D_KEEP_HEAP="0")
    assert said == "False False" and off > PAGES // 2


def test_a_users_own_allocator_settings_are_left_alone(monkeypatch):
    from tt3d.engine import heap

    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "131072")
    assert heap._set() is False
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_")
    monkeypatch.setenv("TT3D_KEEP_HEAP", "0")
    assert heap._set() is False
