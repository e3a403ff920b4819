import pytest

from resbench.tasks import registry
from resbench.tasks.check import check_task


@pytest.mark.parametrize("task_id,backend",
                         [(t, e) for t, s in sorted(registry.items()) for e in s.engines])
def test_every_registered_task_passes_check_task(task_id, backend):
    check_task(task_id, backend)
