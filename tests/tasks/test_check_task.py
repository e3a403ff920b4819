import pytest

from resbench.tasks import registry
from resbench.tasks.check import check_task

#: (task id, engine) -> why ``check_task`` is expected to fail there (an xfail); none at present.
KNOWN: dict[tuple[str, str], str] = {}


@pytest.mark.parametrize("task_id,backend",
                         [pytest.param(t, e, marks=pytest.mark.xfail(reason=KNOWN[(t, e)],
                                                                      strict=False))
                          if (t, e) in KNOWN else (t, e)
                          for t, s in sorted(registry.items()) for e in s.engines])
def test_every_registered_task_passes_check_task(task_id, backend):
    check_task(task_id, backend)
