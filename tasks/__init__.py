"""ResBench tasks: the registry and one module per task (imported lazily via entry points)."""

from resbench.tasks.registry import TaskSpec, aliases, register, registry, resolve

register(TaskSpec(
    id="block-insertion-v1",
    entry_point="resbench.tasks.block_insertion:BlockInsertionTask",
    engines=("pybullet", "sapien"),
    summary="7-DoF Panda inserts a held square block into a tight hole (2 mm clearance) under "
            "low-gain Cartesian impedance control",
    action_summary="(7,) desired tip pose [x y z qw qx qy qz] in the target frame, 10 Hz; "
                   "1 kHz impedance torque loop in between",
    observation_summary="(14,) tip pose, tip velocity (target frame), episode phase",
    max_episode_steps=120,
    demos_entry_point="resbench.tasks.demos.block_insertion:generate_demos",
))

__all__ = ["TaskSpec", "aliases", "register", "registry", "resolve"]
