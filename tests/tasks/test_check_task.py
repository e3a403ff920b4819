import pytest

from resbench.tasks import registry
from resbench.tasks.check import check_task

KNOWN = {
    ("write-on-paper-v1", "sapien"): "SAPIEN/PhysX: after another episode touched the free marker, "
    "a same-seed replay differs (contact state that SapienEngine.snapshot does not capture); "
    "trigger-lever (articulations only) replays exactly",
}


@pytest.mark.parametrize("task_id,backend",
                         [pytest.param(t, e, marks=pytest.mark.xfail(reason=KNOWN[(t, e)],
                                                                      strict=True))
                          if (t, e) in KNOWN else (t, e)
                          for t, s in sorted(registry.items()) for e in s.engines])
def test_every_registered_task_passes_check_task(task_id, backend):
    check_task(task_id, backend)
