import pytest


@pytest.fixture(scope="module")
def _cache(tmp_path_factory):
    """A fresh asset cache (``RESBENCH_CACHE``) for a module's tests: they build it themselves."""
    mp = pytest.MonkeyPatch()
    mp.setenv("RESBENCH_CACHE", str(tmp_path_factory.mktemp("resbench-cache")))
    yield
    mp.undo()
