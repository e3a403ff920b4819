"""Cost of one residual-PPO run on trigger-lever (not a test)."""
import json, os, sys, time
import torch
torch.set_num_threads(1)
from resbench.baselines.base import RunContext
from resbench.cell import Cell, resolve_cell
from resbench.datasets import demos_for
from resbench.runner import build_method, build_task_config, make_env_factory, make_teacher_dataset
from resbench.tasks.config import to_dict


def main(backend, workers, envs_per_worker, steps, out, extra_method=None):
    T = 60
    method = {"prior": {"demos": 20}, "workers": workers, "envs_per_worker": envs_per_worker,
              "checkpoint_interval_steps": 10 ** 9, "score_checkpoints": 1,
              **(extra_method or {})}
    cell = Cell(task="trigger-lever", method="residual-ppo", backend=backend, seed=0,
                train_episodes=steps // T,
                overrides={"method": method, "protocol": {"curve_every": 10 ** 6,
                                                          "curve_episodes": 2}})
    rc = resolve_cell(cell)
    spec, task_cfg = build_task_config(rc)
    m = build_method(rc)
    protocol = rc.protocol_obj
    ctx = RunContext(make_env=make_env_factory(rc), demos=lambda n, s: demos_for(spec, task_cfg, n, s),
                     seed=0, train_episodes=cell.train_episodes,
                     train_seeds=protocol.train_seeds(0, cell.train_episodes),
                     curve_budgets=[], curve_seeds=protocol.curve_seeds(0),
                     max_episode_steps=T, work_dir=None,
                     teacher_dataset=make_teacher_dataset(rc, spec, task_cfg))
    t0 = time.perf_counter()
    tr = m.train(ctx)
    wall = time.perf_counter() - t0
    x = tr.extra
    keep = {k: x[k] for k in ("env_steps", "iterations", "steps_per_iteration", "num_envs", "workers",
                              "sim_time_s", "learn_time_s", "eval_time_s", "wall_time_s",
                              "env_steps_per_s", "train_success_rate", "score_last_checkpoints")}
    keep.update(backend=backend, prior_train_mse=x["prior"]["final_train_mse"],
                prior_fit_episodes=len(x["prior"]["episode_ids"]), total_incl_prior_s=wall,
                prior_and_setup_s=wall - x["sim_time_s"] - x["learn_time_s"] - x["eval_time_s"])
    print(json.dumps(keep))
    with open(out, "a") as f:
        f.write(json.dumps(keep) + "\n")


if __name__ == "__main__":
    b, w, e, s = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    main(b, w, e, s, sys.argv[5])
