"""run_cell on the real task: records are complete and reproducible."""

from resbench.records import Cell, validate_record
from resbench.runner import run_cell

SHORT = {"task": {"episode_seconds": 2.0}}


def _strip(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in ("wall_time_s", "created")}


def test_same_cell_gives_an_identical_record_up_to_wall_time():
    cell = Cell(task="block-insertion", method="residual-variance-gate", backend="pybullet",
                seed=3, episodes=2,
                overrides={**SHORT, "method": {"eval_every": 1, "eval_episodes": 2,
                                               "learning_starts": 5, "batch_size": 8,
                                               "net_arch": [16, 16], "demos": {"n": 5}}})
    a, b = run_cell(cell), run_cell(cell)
    validate_record(a)
    assert _strip(a) == _strip(b)
    assert a["cell"]["task"] == "block-insertion-v1"          # the alias is resolved
    assert [p["train_episodes"] for p in a["curve"]] == [0, 1, 2]
    assert a["method"]["config"]["gate"] == "variance"
    assert a["versions"]["stable-baselines3"] and a["backend"]["version"]


def test_promp_cell_record_has_the_issue_fields():
    rec = run_cell(Cell(task="block-insertion-v1", method="promp", backend="sapien", seed=0,
                        episodes=2, overrides={**SHORT, "method": {"demos": {"n": 5}}}))
    assert rec["backend"] == {"name": "sapien", "version": "3.0.3"}
    assert rec["task"]["version"] == 1 and len(rec["task"]["spec_hash"]) == 12
    e = rec["episodes"][0]
    for key in ("success", "return", "final_pos_error_mm", "final_ori_error_deg",
                "final_depth_mm", "final_lateral_mm"):
        assert key in e
    assert rec["success_rate"] == sum(x["success"] for x in rec["episodes"]) / 2
