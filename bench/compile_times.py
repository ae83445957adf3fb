"""Seconds numba spends compiling each engine kernel on a first run (issue 26's goal: the
whole first run <= 10 s). Runs the default score of the demo frame in a child process with
an empty numba cache, twice: as a user's first run does (the compile helper of
tt3d.engine.warmup on the second core), and with the helper off (TT3D_COMPILE_HELPER=0),
whose list of kernels by compile time is printed (a kernel's figure includes the kernels
it calls that were not compiled yet). Also records whether the run told the user, in its
one line, that it compiles (the ``tt3d`` logger's warning), and the whole first run of
``make demo``'s command (``tt3d score`` of data/camcube_container.pcd with its top-down
map, whose beam kernels compile too). In ``make bench``:

    .venv/bin/python bench/compile_times.py --out bench/compile_times.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json
import logging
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
told = []


class Told(logging.Handler):
    def emit(self, record):
        told.append(record.getMessage())


logging.getLogger("tt3d").addHandler(Told())
ENGINE = ("kdtree", "normals", "terrain", "ground", "support", "cells", "bare", "whole")
t0 = time.perf_counter()
from tt3d.api import score
from tt3d.sim import simulate

score(simulate(seed=0).xyz)
seconds = time.perf_counter() - t0
kernels = {name: round(s, 3) for name, s in sorted(spent.items(), key=lambda kv: -kv[1])
           if name.split(".")[0] in ENGINE and s >= 0.05}
print(json.dumps({"first_run_s": seconds, "told": told, "kernels_s": kernels}))
"""


def _with_empty_cache(args: list[str], helper: bool) -> tuple[subprocess.CompletedProcess,
                                                              float]:
    """Run ``python *args`` from the checkout with an empty numba cache (the compile helper
    on or off): the finished process and its wall seconds."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONWARNINGS="ignore",
                   TT3D_COMPILE_HELPER="1" if helper else "0")
        t0 = time.perf_counter()
        run = subprocess.run([sys.executable, *args], cwd=ROOT, env=env, check=True,
                             capture_output=True, text=True)
        return run, time.perf_counter() - t0


def first_run(helper: bool) -> dict:
    """One first run in a child process with an empty numba cache: seconds, the lines the
    ``tt3d`` logger said, and seconds per engine kernel compiled in that process."""
    run, _ = _with_empty_cache(["-c", CHILD], helper)
    return json.loads(run.stdout.strip().splitlines()[-1])


def first_demo_command() -> dict:
    """``make demo``'s command in a child process with an empty numba cache (compile
    helper on): its seconds, whole process, and whether it printed the compile note."""
    with tempfile.TemporaryDirectory() as out:
        run, seconds = _with_empty_cache(
            ["-m", "tt3d", "score", "data/camcube_container.pcd", "-o", f"{out}/demo.ply",
             "--map", f"{out}/demo.png"], helper=True)
    return {"first_run_s": seconds, "told": "compiling" in run.stderr}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="write the figures as JSON here")
    args = parser.parse_args()
    runs = {"helper_on": first_run(True), "helper_off": first_run(False)}
    for name, run in runs.items():
        told = "told" if run["told"] else "NOT told"
        print(f"first run, score of the demo frame, compile {name.replace('_', ' ')}: "
              f"{run['first_run_s']:.1f} s ({told})")
    demo = first_demo_command()
    print(f"first run of make demo's command (score and map, whole process): "
          f"{demo['first_run_s']:.1f} s ({'told' if demo['told'] else 'NOT told'})")
    runs["demo_command"] = demo
    print("kernels compiled with the helper off:")
    for name, seconds in runs["helper_off"]["kernels_s"].items():
        print(f"{seconds:6.2f} s  {name}")
    if args.out:
        from run import machine  # bench/run.py: this machine, as every bench JSON says it

        args.out.write_text(json.dumps({"machine": machine(), "goal_s": 10.0, **runs},
                                       indent=1) + "\n")


if __name__ == "__main__":
    main()
