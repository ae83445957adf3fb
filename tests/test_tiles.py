"""Tiles with a halo (issue 14): a cloud scored tile by tile, in memory or out of core,
locally or on Dask, gives the untiled run's results; a killed run resumes to them."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tt3d
from tests.cli import tt3d as tt3d_cli
from tests.scenes import box_on_ground, ditch
from tt3d.cloud import Cloud
from tt3d.engine.score import score_cloud
from tt3d.engine.whole import CloudStats, exact_centre, exact_centre_of_bounds
from tt3d.errors import InputError, OutputError, ParameterError
from tt3d.maps import TopDownMap
from tt3d.params import ScoreParams
from tt3d.survey import SurveySpec, tile
from tt3d.tiles.run import TilesConfig, run_tiles
from tt3d.tiles.score import score_tiled
from tt3d.tools.survey import simulate_survey_to

SPEC = SurveySpec(seed=5, tile_m=40.0, density=3.0, buildings=2.0, rocks=8.0)


@pytest.fixture(scope="module")
def survey_cloud():
    """Two simulated survey tiles (40 m x 80 m, buildings and rocks) in UTM coordinates."""
    xyz = np.concatenate([tile(SPEC, 0, j)[0] for j in (0, 1)]) + np.array(SPEC.offset)
    return Cloud.from_xyz(xyz)


def assert_same_result(got, want, exact_parts=("step_m", "support_m")):
    """Labels equal; scores equal to float rounding of the ball sums (docs/cluster.md);
    the parts that involve no sum (step, support radius) bit for bit."""
    np.testing.assert_array_equal(got.label, want.label)
    np.testing.assert_array_equal(np.isnan(got.score), np.isnan(want.score))
    np.testing.assert_allclose(got.score, want.score, rtol=0, atol=1e-9)
    for name in exact_parts:
        np.testing.assert_array_equal(got.parts[name], want.parts[name])
    assert got.threshold == pytest.approx(want.threshold, rel=0, abs=1e-9)


def test_terrain_tiled_equals_untiled(survey_cloud):
    want = tt3d.score(survey_cloud)
    got = score_tiled(survey_cloud, tile_m=10.0)
    assert got.timings["tiles"] >= 8
    assert (want.label == 1).sum() > 50  # buildings and rocks are found
    assert_same_result(got, want)


def test_a_halo_too_small_changes_the_result(survey_cloud):
    """The equality above is the halo's doing: without it, border points lose neighbours."""
    want = tt3d.score(survey_cloud)
    got = score_tiled(survey_cloud, tile_m=10.0, halo_m=0.3)
    assert not np.allclose(np.nan_to_num(got.score), np.nan_to_num(want.score), atol=1e-6)


def test_a_sensor_cloud_with_estimated_up_tiles_the_same():
    pts, _ = box_on_ground(3000, 600, size=8.0, box=0.6)
    tilt = np.deg2rad(6.0)
    rot = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    cloud = Cloud.from_xyz(pts @ rot.T + [0.3, -0.2, 0.0], origin=[0, 0, 1.5])
    want = tt3d.score(cloud, support_radius=0.1, max_support_radius=0.8)
    got = score_tiled(cloud, ScoreParams(support_radius=0.1, max_support_radius=0.8),
                      tile_m=2.7)
    assert want.up_from.startswith("ground plane")
    np.testing.assert_array_equal(got.up, want.up)
    assert_same_result(got, want)


def test_a_ditch_across_a_tile_border_tiles_the_same():
    """Hollows (tt3d.engine.terrain.hollow_cells) near tile borders: the same labels and
    parts as the whole cloud."""
    pts = ditch(6000, seed=4, hidden_floor=True) * [2.0, 2.0, 1.0]  # 8 m x 8 m
    cloud = Cloud.from_xyz(pts, origin=[-6.0, 0.0, 1.0])
    params = ScoreParams(up=(0.0, 0.0, 1.0), support_radius=0.1, max_support_radius=0.8)
    want = score_cloud(cloud, params)
    assert (want.label == 1).any()
    assert_same_result(score_tiled(cloud, params, tile_m=2.7), want)


@pytest.mark.parametrize("method", ["paper", "slope"])
def test_radius_methods_tile_the_same(method):
    pts, _ = box_on_ground(2500, 500, size=4.0, box=0.5)
    cloud = Cloud.from_xyz(pts, origin=[0, 0, 2.0])
    params = ScoreParams(method=method, radii=(0.1, 0.3))
    want = score_cloud(cloud, params)
    got = score_tiled(cloud, params, tile_m=1.3)
    assert_same_result(got, want, exact_parts=())
    if method == "paper":  # the automatic threshold is the whole cloud's median + MADs
        np.testing.assert_allclose(got.tau, want.tau, rtol=0, atol=1e-9)


def test_knn_base_normals_need_a_bounded_neighbourhood():
    cloud = Cloud.from_xyz(box_on_ground(300, 100)[0])
    with pytest.raises(ParameterError, match="normal-radius|normal_radius"):
        score_tiled(cloud, ScoreParams(method="paper", normals="base"), tile_m=1.0)


def test_tiles_narrower_than_the_halo_are_refused(survey_cloud):
    with pytest.raises(ParameterError, match="less than the halo"):
        score_tiled(survey_cloud, tile_m=2.0)


# --- the whole cloud's parameters -------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(st.floats(-1e7, 1e7), st.floats(1e-3, 1e5), st.integers(0, 2**32 - 1))
def test_the_centre_of_a_box_subtracts_exactly_from_every_point_in_it(lo, span, seed):
    rng = np.random.default_rng(seed)
    x = np.r_[lo, lo + span, rng.uniform(lo, lo + span, 200)]
    c = exact_centre_of_bounds(np.array([x.min()]), np.array([x.max()]))[0]
    np.testing.assert_array_equal((x - c) + c, x)  # nothing rounded away
    s = x - c  # TwoSum's error term: zero iff the subtraction is exact
    assert np.all((x - (s - (s - x))) + (-c - (s - x)) == 0)


def test_survey_coordinates_are_centred():
    x = np.array([[500000.123, 5400000.5, 101.25], [500400.0, 5400400.0, 99.0]])
    c = exact_centre(x)
    assert np.all(np.abs(c - x.mean(axis=0)) < 1.0)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 400), st.integers(0, 2**32 - 1))
def test_stats_of_chunks_are_the_stats_of_the_cloud(chunk, seed):
    rng = np.random.default_rng(seed)
    xyz = rng.normal(1000.0, 50.0, (701, 3))
    xyz[rng.random(701) < 0.05] = np.nan
    stats = CloudStats()
    for s in range(0, len(xyz), chunk):
        stats.add(xyz[s:s + chunk])
    ok = np.isfinite(xyz).all(axis=1)
    np.testing.assert_array_equal(stats.centre, exact_centre(xyz[ok]))
    assert stats.size == 701 and stats.valid == ok.sum()


@settings(deadline=None)  # its first example may wait for a kernel to compile or load
@given(st.integers(1, 300), st.integers(1, 700), st.integers(0, 2**32 - 1))
def test_stats_gathered_apart_and_added_are_the_stats_of_the_chunks(chunk, cut, seed):
    """A worker's stats of one input, added by the client (``add_stats``), give the same
    box, counts, cubes and float sum as every chunk added in one place, in order."""
    rng = np.random.default_rng(seed)
    xyz = rng.normal(1000.0, 50.0, (701, 3))
    xyz[rng.random(701) < 0.05] = np.nan
    one, merged = CloudStats(), CloudStats()
    for part in (xyz[:cut], xyz[cut:]):
        apart = CloudStats()
        for s in range(0, len(part), chunk):
            one.add(part[s:s + chunk])
            apart.add(part[s:s + chunk])
        merged.add_stats(apart.settled())
    np.testing.assert_array_equal(merged.total, one.total)
    np.testing.assert_array_equal(merged.cube_counts, one.cube_counts)
    assert (merged.size, merged.valid) == (one.size, one.valid)
    np.testing.assert_array_equal(np.r_[merged.lo, merged.hi], np.r_[one.lo, one.hi])


# --- out of core ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def survey_files(tmp_path_factory):
    """2 x 2 simulated LAZ tiles of 40 m in UTM 32N, and their untiled score."""
    folder = tmp_path_factory.mktemp("survey")
    simulate_survey_to(folder, SPEC, (2, 2), "laz")
    paths = sorted(folder.glob("*.laz"))
    clouds = [tt3d.read(p) for p in paths]
    merged = Cloud.from_xyz(np.concatenate([c.xyz for c in clouds]))
    return paths, tt3d.score(merged)


def _scored(written):
    clouds = [tt3d.read(p) for p in written if p.endswith(".laz")]
    return {k: np.concatenate([c.fields[k] for c in clouds]) for k in clouds[0].fields}


def _assert_files_match(written, want):
    got = _scored(written)
    np.testing.assert_array_equal(got["tt3d_label"], want.label)
    np.testing.assert_allclose(got["tt3d_score"], want.score.astype(np.float32), rtol=1e-6,
                               atol=1e-7)
    np.testing.assert_array_equal(got["tt3d_step_m"], want.parts["step_m"].astype(np.float32))
    return got


def test_out_of_core_run_equals_the_untiled_run(survey_files, tmp_path):
    paths, want = survey_files
    rec = run_tiles(TilesConfig(inputs=tuple(paths), out_dir=tmp_path / "out", tile_m=15.0,
                                map_path=tmp_path / "out" / "survey.tif", chunk=3000,
                                workers=1))
    assert rec["tiles"] >= 25 and rec["inputs"] == 4
    got = _assert_files_match(rec["written"], want)
    truth = np.concatenate([tt3d.read(p).fields["classification"] for p in paths])
    np.testing.assert_array_equal(got["classification"], truth)  # the input's fields kept
    assert not (tmp_path / "out" / ".tt3d-tiles").exists()  # the work folder is gone
    rasterio = pytest.importorskip("rasterio")
    with rasterio.open(tmp_path / "out" / "survey.tif") as ds:
        assert ds.crs.to_epsg() == 32632 and ds.count == len(TopDownMap.BANDS) == 8
        west, south, east, north = ds.bounds
        label = ds.read(2)
    assert west <= SPEC.offset[0] and east >= SPEC.offset[0] + 80
    assert south <= SPEC.offset[1] and north >= SPEC.offset[1] + 80
    assert np.nansum(label == 1) > 10  # obstacles are on the map


def test_the_mosaic_equals_the_untiled_runs_map(survey_files, tmp_path):
    """Issue 22: a tile set that fits in memory, scored out of core with its GeoTIFF mosaic,
    and the same points as one cloud through ``tt3d score --map``: every layer equal."""
    rasterio = pytest.importorskip("rasterio")
    paths, _ = survey_files
    run_tiles(TilesConfig(inputs=tuple(paths), out_dir=tmp_path / "out", tile_m=15.0,
                          map_path=tmp_path / "out" / "mosaic.tif", map_cell=1.0, chunk=3000,
                          workers=1))
    merged = tmp_path / "merged.las"
    tt3d.write(merged, Cloud.from_xyz(np.concatenate([tt3d.read(p).xyz for p in paths])))
    tt3d_cli("score", merged, "-o", tmp_path / "m.npz", "--map", tmp_path / "untiled.tif",
             "--cell", "1", check=True)
    with rasterio.open(tmp_path / "out" / "mosaic.tif") as a, \
            rasterio.open(tmp_path / "untiled.tif") as b:
        assert a.count == b.count == len(TopDownMap.BANDS) and a.transform == b.transform
        for k in range(1, a.count + 1):
            assert a.descriptions[k - 1] == b.descriptions[k - 1]
            np.testing.assert_array_equal(a.read(k), b.read(k))
        assert (a.read(2) == 1).sum() > 10  # obstacles on both


def test_chunk_size_changes_nothing(survey_files, tmp_path):
    paths, _ = survey_files
    runs = []
    for chunk in (777, 1_000_000):
        rec = run_tiles(TilesConfig(inputs=tuple(paths[:2]), out_dir=tmp_path / str(chunk),
                                    tile_m=15.0, chunk=chunk, workers=1))
        runs.append(_scored(rec["written"]))
    for k in runs[0]:
        np.testing.assert_array_equal(runs[0][k], runs[1][k])


class _Kill(Exception):
    pass


def test_a_killed_run_resumes_to_the_same_results(survey_files, tmp_path):
    paths, want = survey_files
    cfg = TilesConfig(inputs=tuple(paths), out_dir=tmp_path / "out", tile_m=15.0, workers=1)
    calls = []

    def kill_after_5(stage, done, total):
        calls.append(stage)
        if stage == "score" and done == 5:
            raise _Kill

    with pytest.raises(_Kill):
        run_tiles(cfg, kill_after_5)
    results = tmp_path / "out" / ".tt3d-tiles" / "results"
    assert len(list(results.glob("*.npy"))) == 5  # the tiles done before the kill
    done = sorted(results.glob("*.npy"))[0]
    (results / (done.stem + ".tmp")).write_bytes(done.read_bytes()[:100])  # a cut write
    done.unlink()  # ... of a tile that then is not done: it is scored again
    with pytest.raises(OutputError, match="--resume"):
        run_tiles(cfg)
    rec = run_tiles(replace(cfg, resume=True))
    assert rec["resumed"] and rec["tiles_scored_now"] == rec["tiles"] - 4
    _assert_files_match(rec["written"], want)


def test_a_resumed_run_must_be_the_same_run(survey_files, tmp_path):
    paths, _ = survey_files
    cfg = TilesConfig(inputs=tuple(paths[:1]), out_dir=tmp_path / "out", tile_m=15.0,
                      workers=1)

    def stop(stage, done, total):
        raise _Kill

    with pytest.raises(_Kill):
        run_tiles(cfg, stop)
    with pytest.raises(OutputError, match="differs.*tile_m"):
        run_tiles(replace(cfg, tile_m=20.0, resume=True))


def test_local_workers_give_the_same_files(survey_files, tmp_path):
    """Two worker processes score tiles and write inputs as they come: the files and the
    mosaic are byte for byte those of a run in one process."""
    paths, want = survey_files
    runs = {}
    for workers in (2, 1):
        out = tmp_path / f"w{workers}"
        runs[workers] = run_tiles(TilesConfig(inputs=tuple(paths), out_dir=out, tile_m=15.0,
                                              workers=workers, map_path=out / "m.tif",
                                              map_cell=1.0))
    a, b = runs[2]["written"], runs[1]["written"]
    assert [Path(p).name for p in a] == [Path(p).name for p in b]
    assert runs[2]["obstacle_fraction"] == runs[1]["obstacle_fraction"]
    for x, y in zip(a, b):
        assert Path(x).read_bytes() == Path(y).read_bytes(), Path(x).name


def test_inputs_are_written_in_order_while_tiles_are_still_scored(survey_files, tmp_path):
    """Issue 22: an input is written as soon as the tiles holding its points are scored,
    the inputs in their order, before the last tile is scored."""
    paths, want = survey_files
    events = []
    rec = run_tiles(TilesConfig(inputs=tuple(paths), out_dir=tmp_path / "out", tile_m=15.0,
                                workers=1), lambda *e: events.append(e))
    writes = [e for e in events if e[0] == "write"]
    assert [e[1] for e in writes] == list(range(1, len(paths) + 1))
    last_score = max(i for i, e in enumerate(events) if e[0] == "score")
    assert events.index(writes[0]) < last_score  # the first input went out early
    assert rec["seconds"]["score"] > 0 and rec["seconds"]["write"] >= 0
    _assert_files_match(rec["written"], want)


def test_tiles_are_scored_in_the_order_the_inputs_need_them():
    from tt3d.tiles.run import _in_input_order

    tiles_of = [{(1, 0), (0, 0)}, {(0, 0), (2, 2), (0, 1)}, set(), {(5, 5)}]
    todo = {(0, 0), (0, 1), (1, 0), (2, 2), (9, 9)}  # (5, 5) was scored before a resume
    assert _in_input_order(tiles_of, todo) == [(0, 0), (1, 0), (0, 1), (2, 2), (9, 9)]


def test_an_input_changed_under_a_worker_is_one_error_naming_it(survey_files, tmp_path):
    paths, _ = survey_files
    mine = [tmp_path / p.name for p in paths[:2]]
    for src, dst in zip(paths, mine):
        dst.write_bytes(src.read_bytes())

    def shrink(stage, done, total):  # after the index pass: the write must notice
        if stage == "score" and done == 1:
            c = tt3d.read(mine[0])
            tt3d.write(mine[0].with_name("cut.laz"), Cloud.from_xyz(c.xyz[:10]))
            mine[0].with_name("cut.laz").replace(mine[0])

    with pytest.raises(InputError, match=f"{mine[0].name}.*changed during the run"):
        run_tiles(TilesConfig(inputs=tuple(mine), out_dir=tmp_path / "out", tile_m=15.0,
                              workers=2), shrink)


def test_an_input_rewritten_with_as_many_points_is_refused_not_written(survey_files,
                                                                       tmp_path):
    """Red team, round 4: an input whose points moved (z + 7 m, the same count) between its
    scoring and its write was written with the new coordinates and the old scores, exit 0.
    Its size or time now differs from the run's start: one error naming it, no output."""
    paths, _ = survey_files
    mine = [tmp_path / p.name for p in paths[:2]]
    for src, dst in zip(paths, mine):
        dst.write_bytes(src.read_bytes())

    def lift(stage, done, total):
        if stage == "score" and done == 1:
            c = tt3d.read(mine[0])
            moved = tmp_path / "moved.laz"
            tt3d.write(moved, Cloud.from_xyz(c.xyz + [0.0, 0.0, 7.0], crs=c.crs))
            moved.replace(mine[0])

    out = tmp_path / "out"
    with pytest.raises(InputError, match=f"{mine[0].name}.*changed during the run"):
        run_tiles(TilesConfig(inputs=tuple(mine), out_dir=out, tile_m=15.0, workers=1), lift)
    assert not (out / mine[0].name).exists()


def test_a_writers_notes_are_told_once_by_the_client(survey_files, tmp_path, monkeypatch):
    import logging

    from tt3d import io

    paths, _ = survey_files
    real = io.save

    def noting(path, *a, **k):
        logging.getLogger("tt3d").warning("%s: %s", path, "a note")
        return real(path, *a, **k)

    monkeypatch.setattr(io, "save", noting)
    got = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = lambda record: got.append(record.getMessage())
    log = logging.getLogger("tt3d")
    log.addHandler(handler)
    try:
        rec = run_tiles(TilesConfig(inputs=tuple(paths[:2]), out_dir=tmp_path / "out",
                                    tile_m=15.0, workers=1))
    finally:
        log.removeHandler(handler)
    assert got == [f"{p}: a note" for p in rec["written"]]


def test_a_dask_cluster_gives_the_local_results(survey_files, tmp_path):
    distributed = pytest.importorskip("distributed")
    paths, _ = survey_files
    local = run_tiles(TilesConfig(inputs=tuple(paths[:2]), out_dir=tmp_path / "local",
                                  tile_m=15.0, workers=1))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        rec = run_tiles(TilesConfig(inputs=tuple(paths[:2]), out_dir=tmp_path / "dask",
                                    tile_m=15.0, scheduler=cluster.scheduler_address))
    a, b = _scored(rec["written"]), _scored(local["written"])
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_inputs_in_two_coordinate_systems_are_refused(survey_files, tmp_path):
    paths, _ = survey_files
    other = tmp_path / "other.npy"
    np.save(other, np.random.default_rng(0).normal(size=(100, 3)))
    with pytest.raises(InputError, match="coordinate systems"):
        run_tiles(TilesConfig(inputs=(paths[0], other), out_dir=tmp_path / "o"))


def test_an_npy_cloud_tiles_from_its_memory_map(tmp_path):
    pts, _ = box_on_ground(3000, 600, size=8.0, box=0.6)
    pts[::97] = np.nan  # invalid rows stay invalid
    np.save(tmp_path / "cloud.npy", pts)
    params = ScoreParams(up=(0.0, 0.0, 1.0), support_radius=0.1, max_support_radius=0.8)
    want = score_cloud(Cloud.from_xyz(pts), params)
    rec = run_tiles(TilesConfig(inputs=(tmp_path / "cloud.npy",), out_dir=tmp_path / "o",
                                params=params, tile_m=2.7, to=".npz", workers=1))
    got = tt3d.read(Path(rec["written"][0]))
    np.testing.assert_array_equal(got.fields["tt3d_label"], want.label)
    np.testing.assert_allclose(got.fields["tt3d_score"], want.score.astype(np.float32),
                               rtol=1e-6, atol=1e-7)


def test_cli_scores_a_folder_and_refuses_to_overwrite(survey_files, tmp_path):
    paths, want = survey_files
    folder = paths[0].parent
    r = tt3d_cli("tiles", str(folder), "-o", str(tmp_path / "o"), "--tile-m", "20", "-q",
                 "--map", str(tmp_path / "o" / "m.tif"))
    assert r.returncode == 0, r.stderr
    assert len(list((tmp_path / "o").glob("*.tt3d.laz"))) == 4
    again = tt3d_cli("tiles", str(folder), "-o", str(tmp_path / "o"), "--tile-m", "20")
    assert again.returncode == 1 and "exists; use --force" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1


def test_inputs_without_a_valid_point_are_refused_and_leave_nothing(tmp_path):
    np.save(tmp_path / "empty.npy", np.full((50, 3), np.nan))
    with pytest.raises(InputError, match="no valid point"):
        run_tiles(TilesConfig(inputs=(tmp_path / "empty.npy",), out_dir=tmp_path / "o",
                              workers=1))
    assert not list((tmp_path / "o").glob("*.ply"))
    assert not (tmp_path / "o" / ".tt3d-tiles").exists()  # nothing a resume could keep


@pytest.mark.parametrize("lacks", ["corner", "bare earth"])
def test_a_folder_indexed_by_an_older_tt3d_is_refused_on_resume(survey_files, tmp_path, lacks):
    """Its record has no support grid corner, or its folder no bare earth: every tile would
    take its own (or none)."""
    import json

    paths, _ = survey_files
    cfg = TilesConfig(inputs=tuple(paths[:1]), out_dir=tmp_path / "out", tile_m=15.0,
                      workers=1)

    def stop(stage, done, total):
        if stage == "score":
            raise _Kill

    with pytest.raises(_Kill):
        run_tiles(cfg, stop)
    work = tmp_path / "out" / ".tt3d-tiles"
    if lacks == "corner":
        info = json.loads((work / "indexed").read_text())
        assert info["whole"]["corner"] is not None
        del info["whole"]["corner"]
        (work / "indexed").write_text(json.dumps(info))
    else:
        (work / "bare_earth.npz").unlink()
    with pytest.raises(OutputError, match="older tt3d"):
        run_tiles(replace(cfg, resume=True))


def test_a_folder_or_glob_of_any_readable_format_is_tiled_and_an_empty_one_named(tmp_path):
    """Issue 40, item 3: 'tt3d tiles isprs/ -o out/' and 'isprs/*.pcd' took .las, .laz and
    .npy only and failed '--inputs give at least one file', a flag that does not exist."""
    from tests.cli import tt3d as cli

    folder = tmp_path / "clouds"
    folder.mkdir()
    rng = np.random.default_rng(2)
    for k in range(2):
        xy = rng.uniform(0, 30, (3000, 2)) + [40.0 * k, 0.0]
        tt3d.write(folder / f"part{k}.pcd", Cloud.from_xyz(np.c_[xy, 0.05 * rng.random(3000)]))
    (folder / "notes.md").write_text("not a cloud")
    for k, inputs in enumerate((folder, folder / "*.pcd")):
        out = tmp_path / f"out_{k}"
        r = cli("tiles", inputs, "-o", out, "--tile-m", "20", "-q")
        assert r.returncode == 0, r.stderr
        assert sorted(p.name for p in out.iterdir()) == ["part0.tt3d.ply", "part1.tt3d.ply"]
    (tmp_path / "empty").mkdir()
    r = cli("tiles", tmp_path / "empty", "-o", tmp_path / "never")
    assert r.returncode == 1 and "empty: holds no file tt3d tiles reads" in r.stderr
    assert r.stderr.count("\n") == 1 and not (tmp_path / "never").exists()
