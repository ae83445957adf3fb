from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture
def data_dir():
    return DATA


def shared_file(rel: str) -> Path:
    """A file of ../shared/data, or skip the test (a user's clone has no ../shared)."""
    p = SHARED / rel
    if not p.exists():
        pytest.skip(f"{p} not present (../shared/data is only on the developers' machines)")
    return p


@pytest.fixture(scope="session")
def demo_cloud():
    """The bundled demo frame (simulated CamCube, 204 x 204), read once per session."""
    from tt3d import io

    return io.load(Path(__file__).resolve().parents[1] / "data" / "camcube_container.pcd")


@pytest.fixture(autouse=True)
def _hermetic_environment():
    """Each test sees the environment the suite started with: CLI tests run in this process,
    and a Dask LocalCluster sets OMP_NUM_THREADS, MALLOC_TRIM_THRESHOLD_ and more in it."""
    import os

    before = dict(os.environ)
    yield
    if os.environ != before:
        os.environ.clear()
        os.environ.update(before)
