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

register(TaskSpec(
    id="trigger-lever-v1",
    entry_point="resbench.tasks.trigger_lever:TriggerLeverTask",
    engines=("pybullet", "sapien"),
    summary="floating Allegro hand pulls a spring-loaded lever through a reference angle profile "
            "and releases it (contact only)",
    action_summary="(22,) joint position targets: wrist x y z roll pitch yaw (mount frame) + 16 "
                   "finger joints, 20 Hz; engine joint drives at 240 Hz",
    observation_summary="(55,) hand joint positions and velocities, palm pose in the lever frame, "
                        "lever angle and velocity, phase, reference angle",
    max_episode_steps=60,
    teacher_entry_point="resbench.tasks.demos.trigger_lever:make_teacher",
))

register(TaskSpec(
    id="write-on-paper-v1",
    entry_point="resbench.tasks.write_on_paper:WriteOnPaperTask",
    engines=("pybullet", "sapien"),
    summary="floating Allegro hand takes a marker out of a holder and draws a reference stroke "
            "on paper with its tip (contact only)",
    action_summary="(22,) joint position targets: wrist x y z roll pitch yaw (mount frame) + 16 "
                   "finger joints, 20 Hz; engine joint drives at 240 Hz",
    observation_summary="(62,) hand joint positions and velocities, palm pose in the marker frame, "
                        "marker pose in the paper frame, phase, reference tip position",
    max_episode_steps=90,
    teacher_entry_point="resbench.tasks.demos.write_on_paper:make_teacher",
))

register(TaskSpec(
    id="test-tube-rack-v1",
    entry_point="resbench.tasks.test_tube_rack:TestTubeRackTask",
    engines=("pybullet", "sapien"),
    summary="floating Allegro hand picks a test tube from its holder and places it upright in a "
            "rack hole (contact only)",
    action_summary="(22,) joint position targets: wrist x y z roll pitch yaw (mount frame) + 16 "
                   "finger joints, 20 Hz; engine joint drives at 240 Hz",
    observation_summary="(71,) hand joint positions and velocities, palm pose in the tube frame, "
                        "tube pose in the rack frame, tube velocity, hole and reference offsets, "
                        "phase",
    max_episode_steps=80,
    teacher_entry_point="resbench.tasks.demos.test_tube_rack:make_teacher",
))

__all__ = ["TaskSpec", "aliases", "register", "registry", "resolve"]
