"""Policies saved before the restructure still load and act: the leaderboard's committed
submissions (residual SAC, saved by the flat ``baselines/sac.py``) through today's loaders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from resbench.evaluate import load, locate_policy, resolve_eval_cell
from resbench.runner import make_env_factory

SUBMISSIONS = Path(__file__).resolve().parents[2] / "results" / "leaderboard" / "submissions"
SAVED = sorted(p.parent for p in SUBMISSIONS.glob("*/policy.json"))


def test_there_are_saved_policies_to_load():
    assert len(SAVED) >= 2


@pytest.mark.parametrize("folder", SAVED, ids=[p.name for p in SAVED])
def test_a_policy_saved_before_the_move_loads_and_acts(folder):
    meta = json.loads((folder / "policy.json").read_text())
    ref = locate_policy(str(folder))
    backend = meta["trained_on"]
    rc = resolve_eval_cell(meta["task"], backend, 0, ref, None,
                           {"protocol": {"eval_episodes": 1, "curve_episodes": 1}})
    make_env = make_env_factory(rc)
    policy = load(ref, rc, make_env)
    env = make_env()
    try:
        obs, _ = env.reset(seed=rc.protocol_obj.eval_seeds(0)[0])
        action = np.asarray(policy(obs, 0))
        assert action.shape == env.action_space.shape and np.isfinite(action).all()
        env.step(action)
    finally:
        env.close()


@pytest.mark.parametrize("folder", SAVED, ids=[p.name for p in SAVED])
def test_a_submission_made_before_the_solver_fields_is_still_the_standard_task(folder):
    """The committed submissions' task blocks lack the solver-iteration fields added since;
    at their neutral value those fields are not part of the task's identity, so verify still
    takes the submission as the benchmark's task (and refuses one with the field changed)."""
    from resbench.leaderboard.validate import validate_file
    from resbench.leaderboard.verify import VerifyError, _standard_task
    sub, problems = validate_file(folder / "submission.json")
    assert sub is not None and not problems, problems
    _standard_task(sub)
    changed = sub.model_copy(deep=True)
    changed.spec.task.config[f"{changed.spec.backend}_solver_iterations"] = 4
    with pytest.raises(VerifyError, match="not the benchmark's"):
        _standard_task(changed)
