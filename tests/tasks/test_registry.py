import json
import subprocess
import sys

import pytest

from resbench.tasks import registry
from resbench.core.config import ConfigError, apply_overrides
from resbench.tasks.registry import (RegistrationError, TaskSpec, UnknownTaskError, aliases,
                                     resolve)
from resbench.tasks.block_insertion import BlockInsertionConfig


def test_versioned_id_and_alias_resolve_to_the_same_spec():
    assert resolve("block-insertion").id == "block-insertion-v1"
    assert resolve("block-insertion-v1") is resolve("block-insertion")
    assert aliases()["block-insertion"] == "block-insertion-v1"
    spec = resolve("block-insertion")
    assert (spec.name, spec.version) == ("block-insertion", 1)
    assert set(spec.engines) == {"pybullet", "sapien"}


def test_unknown_task_suggests_close_names():
    with pytest.raises(UnknownTaskError, match="Did you mean 'block-insertion"):
        resolve("block-insertoin")


def test_spec_round_trips_through_json():
    for spec in registry.values():
        again = TaskSpec.from_json(spec.to_json())
        assert again == spec
        json.loads(spec.to_json())


@pytest.mark.parametrize("bad", ["Block-v1", "block", "block-v", "block_insertion-v1"])
def test_bad_ids_are_rejected(bad):
    with pytest.raises(RegistrationError):
        TaskSpec(id=bad, entry_point="m:a", engines=("pybullet",), summary="", action_summary="",
                 observation_summary="", max_episode_steps=1)


def test_config_overrides_are_strict():
    cfg = apply_overrides(BlockInsertionConfig(), {"clearance": 0.001,
                                                   "gains": {"translational_stiffness": 500}})
    assert cfg.clearance == 0.001 and cfg.gains.translational_stiffness == 500.0
    with pytest.raises(ConfigError, match="Did you mean clearance"):
        apply_overrides(BlockInsertionConfig(), {"clearence": 0.001})
    with pytest.raises(ConfigError, match="expected a finite number"):
        apply_overrides(BlockInsertionConfig(), {"hole_depth": "deep"})
    with pytest.raises(ConfigError, match="expected 2 values"):
        apply_overrides(BlockInsertionConfig(), {"target_x": [0.5]})


def test_listing_imports_no_engine_and_no_torch():
    code = ("import sys; from resbench.cli import main; rc = main(['list']); "
            "bad = [m for m in ('pybullet', 'sapien', 'torch', 'mani_skill', 'pinocchio') "
            "if m in sys.modules]; print('IMPORTED', bad); sys.exit(rc)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "block-insertion-v1" in out.stdout and "promp" in out.stdout
    assert "engines: pybullet, sapien" in out.stdout
    assert "IMPORTED []" in out.stdout
