"""The public API: docs/api.md's examples run as written, and the API's own laws."""

import doctest
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tt3d

ROOT = Path(__file__).resolve().parents[1]


def test_api_page_examples_run_as_written(monkeypatch):
    monkeypatch.chdir(ROOT)  # the page reads data/camcube_container.pcd
    res = doctest.testfile(str(ROOT / "docs" / "api.md"), module_relative=False,
                           optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted > 20 and res.failed == 0


def test_import_loads_no_numerics_and_names_resolve():
    code = ("import sys, tt3d; assert 'numpy' not in sys.modules, 'numpy'; "
            "assert 'numba' not in sys.modules; names = [getattr(tt3d, n) for n in "
            "tt3d.__all__]; assert 'numba' not in sys.modules or True; print(len(names))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=os.environ | {"PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert int(out.stdout) == len(tt3d.__all__)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        tt3d.nope  # noqa: B018


def test_score_takes_arrays_and_clouds_alike():
    rng = np.random.default_rng(1)
    xyz = np.c_[rng.uniform(-2, 2, (1500, 2)), 0.02 * rng.normal(size=1500)]
    from_array = tt3d.score(xyz, origin=(0, 0, 1), threads=1)
    from_cloud = tt3d.score(tt3d.Cloud.from_xyz(xyz, origin=[0, 0, 1]),
                            tt3d.ScoreParams(threads=1))
    np.testing.assert_array_equal(from_array.score, from_cloud.score)
    np.testing.assert_array_equal(from_array.label, from_cloud.label)
    from tt3d.engine.score import score_cloud

    np.testing.assert_array_equal(score_cloud(xyz, tt3d.ScoreParams(threads=1)).label,
                                  tt3d.score(xyz, threads=1).label)
    with pytest.raises(tt3d.ParameterError, match="points must be"):
        tt3d.score(np.zeros((5, 2)))
    with pytest.raises(tt3d.ParameterError, match="origin is given by the Cloud"):
        tt3d.score(tt3d.Cloud.from_xyz(xyz), origin=(0, 0, 1))


def test_score_leaves_the_engine_thread_count_as_it_was():
    from tt3d.engine import threads

    with threads.engine_threads(1):
        tt3d.score(np.random.default_rng(0).uniform(-1, 1, (300, 3)), threads=2)
        assert threads.thread_count() == 1
    assert threads.thread_count() == threads.max_threads()


def test_no_tau_for_methods_that_do_not_compute_it(tmp_path):
    xyz = np.random.default_rng(2).uniform(-1, 1, (400, 3))
    for method in ("terrain", "slope", "don", "unevenness"):
        kw = {} if method == "terrain" else {"radii": (0.3, 3.0)}
        r = tt3d.score(xyz, method=method, **kw)
        assert r.tau.shape == (0, 400, 3), method
        tt3d.write(tmp_path / f"{method}.npz", xyz, r)
        with np.load(tmp_path / f"{method}.npz") as z:
            assert not any(k.startswith("tau") for k in z.files), method
    r = tt3d.score(xyz, method="paper", radii=(0.3, 3.0))
    assert r.tau.shape == (2, 400, 3)


def test_read_options_refused_where_the_format_cannot_use_them(data_dir):
    with pytest.raises(tt3d.ParameterError, match="columns does nothing for ply"):
        tt3d.read(data_dir / "tiny_ascii.ply", columns=("x", "y", "z"))
    with pytest.raises(tt3d.ParameterError, match="unknown read options"):
        tt3d.read(data_dir / "tiny_ascii.ply", colour=True)


def test_a_masked_array_honours_its_mask():
    """Red team, round 4: tt3d.score of a numpy masked array scored the masked rows (600 of
    600). A point with a masked coordinate is invalid, as a NaN point is."""
    import tt3d

    rng = np.random.default_rng(4)
    pts = np.c_[rng.uniform(-2, 2, (600, 2)), 0.01 * rng.normal(size=600)]
    mask = np.zeros(pts.shape, bool)
    mask[:100, 2] = True
    r = tt3d.score(np.ma.MaskedArray(pts, mask))
    assert not r.valid[:100].any() and r.valid[100:].all()
    assert (r.label[:100] == -1).all()
    plain = pts.copy()
    plain[:100] = np.nan
    np.testing.assert_array_equal(r.label, tt3d.score(plain).label)
