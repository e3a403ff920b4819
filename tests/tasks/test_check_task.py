import pytest

from resbench.tasks import registry
from resbench.tasks.check import check_task

_PHYSX_HIDDEN_STATE = (
    "SAPIEN/PhysX: with random actions that drive the hand into the free object and the table, a "
    "same-seed replay after other episodes can differ although the packed PhysX state and the "
    "actions are identical (solver/contact state that pack/unpack does not capture); whether it "
    "shows depends on what ran before. Teacher episodes of the tube task replay bit for bit "
    "(tests/tasks/test_test_tube_rack.py)")
KNOWN = {
    ("write-on-paper-v1", "sapien"): _PHYSX_HIDDEN_STATE,
    ("test-tube-rack-v1", "sapien"): _PHYSX_HIDDEN_STATE,
}


@pytest.mark.parametrize("task_id,backend",
                         [pytest.param(t, e, marks=pytest.mark.xfail(reason=KNOWN[(t, e)],
                                                                      strict=False))
                          if (t, e) in KNOWN else (t, e)
                          for t, s in sorted(registry.items()) for e in s.engines])
def test_every_registered_task_passes_check_task(task_id, backend):
    check_task(task_id, backend)
