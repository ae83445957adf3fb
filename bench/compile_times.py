"""Seconds numba spends compiling each engine kernel on a first run (issue 26's goal: the
whole first run <= 10 s). Runs the default score of the demo frame in a child process with
an empty numba cache, twice: as a user's first run does (the compile helper of
tt3d.engine.warmup on the second core), and with the helper off (TT3D_COMPILE_HELPER=0),
whose list of kernels by compile time is printed (a kernel's figure includes the kernels
it calls that were not compiled yet).

    .venv/bin/python bench/compile_times.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import time
from numba.core import event

spent, started = {}, {}


class Listener(event.Listener):
    def on_start(self, ev):
        started[id(ev.data["dispatcher"])] = time.perf_counter()

    def on_end(self, ev):
        f = ev.data["dispatcher"].py_func
        name = f.__module__.rsplit(".", 1)[-1] + "." + f.__qualname__
        t0 = started.pop(id(ev.data["dispatcher"]), time.perf_counter())
        spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0


event.register("numba:compile", Listener())
ENGINE = ("kdtree", "normals", "terrain", "ground", "support", "cells", "bare", "whole")
t0 = time.perf_counter()
from tt3d.api import score
from tt3d.sim import simulate

score(simulate(seed=0).xyz)
print(f"first run, score of the demo frame: {time.perf_counter() - t0:.1f} s")
for name, s in sorted(spent.items(), key=lambda kv: -kv[1]):
    if name.split(".")[0] in ENGINE and s >= 0.05:
        print(f"{s:6.2f} s  {name}")
"""


def main() -> None:
    for helper in ("1", "0"):
        print(f"# compile helper {'on (as a first run)' if helper == '1' else 'off'}:")
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONWARNINGS="ignore",
                       TT3D_COMPILE_HELPER=helper)
            run = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, env=env,
                                 check=True, capture_output=True, text=True)
        lines = run.stdout.splitlines()
        print("\n".join(lines if helper == "0" else lines[:1]), flush=True)


if __name__ == "__main__":
    main()
