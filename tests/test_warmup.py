"""The first run's compile helper (tt3d.engine.warmup, started by tt3d.engine.compiled):
it compiles the very signatures the default score's later stages and its top-down map use,
and starts only where a second process helps."""

import json
import os
import subprocess
import sys
from pathlib import Path

from tt3d.engine import compiled, threads

ROOT = Path(__file__).resolve().parents[1]

SIGNATURES = r"""
import json, sys
from numba.core.registry import CPUDispatcher
from tt3d import freespace
from tt3d.engine import bare, normals, terrain
if sys.argv[1] == "warmup":
    from tt3d.engine.warmup import compile_later_stages, compile_map_kernels
    compile_later_stages()
    compile_map_kernels()
else:
    from tt3d.api import score, top_down_map
    from tt3d.sim import simulate
    frame = simulate(seed=0).xyz
    top_down_map(frame, score(frame))  # free space by ray, the default
print(json.dumps({m.__name__ + "." + k: sorted(str(s) for s in v.signatures)
                  for m in (bare, normals, terrain, freespace) for k, v in vars(m).items()
                  if isinstance(v, CPUDispatcher) and v.signatures}))
"""


def _signatures(mode: str, **env) -> dict:
    run = subprocess.run([sys.executable, "-c", SIGNATURES, mode], cwd=ROOT, check=True,
                         capture_output=True, text=True,
                         env=dict(os.environ, TT3D_COMPILE_HELPER="0", **env))
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_the_helper_compiles_every_signature_a_score_and_its_map_use_later(tmp_path):
    helper = _signatures("warmup", NUMBA_CACHE_DIR=str(tmp_path))  # nothing cached
    used = _signatures("score")
    assert used, "the default score used no kernel of bare, normals or terrain"
    assert any(name.startswith("tt3d.freespace.") for name in used), "the map drew no beam"
    missing = {name: sorted(set(sigs) - set(helper.get(name, [])))
               for name, sigs in used.items() if set(sigs) - set(helper.get(name, []))}
    assert not missing, f"compiled by the score itself on a first run: {missing}"


def test_the_helper_starts_for_the_default_method_on_two_threads_only(monkeypatch):
    started = []
    monkeypatch.setattr(compiled, "nothing_cached", lambda dispatchers: True)
    monkeypatch.setattr(compiled, "start_warmup", lambda: started.append(1))
    monkeypatch.setattr(threads, "max_threads", lambda: 2)
    for method, n, want in (("paper", 2, 0), ("terrain", 1, 0), ("terrain", 2, 1)):
        monkeypatch.setattr(compiled, "_TOLD", False)
        started.clear()
        with threads.engine_threads(n):
            compiled.tell_if_compiling(method)
        assert len(started) == want, (method, n)
    monkeypatch.setattr(compiled, "nothing_cached", lambda dispatchers: False)
    monkeypatch.setattr(compiled, "_TOLD", False)
    with threads.engine_threads(2):
        compiled.tell_if_compiling("terrain")
    assert not started[1:], "started although the kernels were cached"


def test_no_helper_when_switched_off_or_in_a_pool_worker(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a helper was started")

    monkeypatch.setattr(compiled.subprocess, "Popen", refuse)
    monkeypatch.setenv(compiled.HELPER_ENV, "0")
    assert compiled.start_warmup() is None
    monkeypatch.delenv(compiled.HELPER_ENV)
    monkeypatch.setattr(compiled.multiprocessing, "parent_process", lambda: object())
    assert compiled.start_warmup() is None


def test_a_started_helper_is_stopped_at_exit(monkeypatch):
    registered = []
    monkeypatch.setattr(compiled.atexit, "register", lambda f, *a: registered.append((f, a)))
    monkeypatch.delenv(compiled.HELPER_ENV, raising=False)
    helper = compiled.start_warmup()
    assert helper is not None and registered == [(compiled._stop, (helper,))]
    compiled._stop(helper)  # what exit runs: the helper is gone after it
    assert helper.poll() is not None
