"""SimplerEnv's Bridge (WidowX) visual-matching evaluation, as its scripts run it.

SimplerEnv's `scripts/*_bridge.sh` evaluate each policy on four tasks with `--obj-variation-mode
episode --obj-episode-range 0 24`: object configurations 0-23 (each task's 24 placements and
orientations), one episode each, the robot at a fixed pose, 60 control steps (120 for the
eggplant) at 5 Hz. `simpler_env.make(task)` (its `prepackaged_config`) sets the same scene,
robot, overlay photo and robot pose; episode k of a task here resets with `episode_id = k`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BridgeTask:
    """One task of the Bridge evaluation (the values of SimplerEnv's bridge scripts)."""

    name: str  # simpler_env.make's name
    env_id: str  # ManiSkill2_real2sim's env id (the scripts' --env-name)
    scene: str  # --scene-name
    robot: str  # --robot
    overlay: str  # --rgb-overlay-path, relative to ManiSkill2_real2sim's data folder
    robot_init_xy: tuple[float, float]  # --robot-init-x/-y
    max_steps: int  # --max-episode-steps
    episodes: int  # the length of --obj-episode-range


TASKS: dict[str, BridgeTask] = {
    t.name: t
    for t in (
        BridgeTask("widowx_spoon_on_towel", "PutSpoonOnTableClothInScene-v0", "bridge_table_1_v1", "widowx",
                   "real_inpainting/bridge_real_eval_1.png", (0.147, 0.028), 60, 24),
        BridgeTask("widowx_carrot_on_plate", "PutCarrotOnPlateInScene-v0", "bridge_table_1_v1", "widowx",
                   "real_inpainting/bridge_real_eval_1.png", (0.147, 0.028), 60, 24),
        BridgeTask("widowx_stack_cube", "StackGreenCubeOnYellowCubeBakedTexInScene-v0", "bridge_table_1_v1",
                   "widowx", "real_inpainting/bridge_real_eval_1.png", (0.147, 0.028), 60, 24),
        BridgeTask("widowx_put_eggplant_in_basket", "PutEggplantInBasketScene-v0", "bridge_table_1_v2",
                   "widowx_sink_camera_setup", "real_inpainting/bridge_sink.png", (0.127, 0.06), 120, 24),
    )
}
#: SimplerEnv's control and simulation rates for the Bridge tasks (--control-freq, --sim-freq)
CONTROL_FREQ, SIM_FREQ = 5, 500
