import importlib.util
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def _cache(tmp_path_factory):
    """A fresh asset cache (``RESBENCH_CACHE``) for a module's tests: they build it themselves."""
    mp = pytest.MonkeyPatch()
    mp.setenv("RESBENCH_CACHE", str(tmp_path_factory.mktemp("resbench-cache")))
    yield
    mp.undo()


SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


@pytest.fixture
def script():
    """``script(name)``: the module ``scripts/<name>.py``, loaded from its file (the scripts are
    not a package)."""
    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return load
