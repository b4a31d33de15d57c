"""Two exact shortcuts in robosuite's control step, installed on every env `LiberoEnv` builds.

robosuite 1.4 runs 25 simulator substeps per LIBERO control step, each as
`sim.forward(); env._pre_action(action); sim.step(); env._update_observables()`. Two parts of that
do nothing the episode can see:

* **The controller's forward.** Inside `_pre_action`, the OSC controller's `update` (through
  `set_goal` or `run_controller`) calls `sim.forward()` again on the state the loop has just forwarded:
  nothing between the two changes positions, velocities or the solver's warm start, and what it
  reads (site poses and velocities, Jacobians, the mass matrix) depends on those alone. It is one of
  the two `mj_forward` calls of a substep. `install` makes `sim.forward` a no-op for the duration of
  `_pre_action`; `mj_step` still runs its own full forward.
* **robosuite's observables.** Every substep samples every observable into robosuite's observation
  dict, which `LiberoEnv` never reads (it builds its observation from the simulator). Unforced
  updates are skipped; forced ones (a reset's) run as before.

Neither alters the simulation: `tests/envs/test_libero_lean.py` compares the simulator state, the
solver's warm start, the controls, the sensors, the rewards and the successes after every control
step of a rollout with and without them, bit for bit.
"""

from __future__ import annotations

from typing import Any

_PATCHED = ("_pre_action", "_update_observables")


def _nothing() -> None:
    return None


def install(env: Any) -> None:
    """Installs both shortcuts on a robosuite env instance (`ControlEnv.env`); idempotent."""
    if getattr(env, "_etts_lean", False):
        return
    pre_action, update_observables = env._pre_action, env._update_observables

    def lean_pre_action(action: Any, policy_step: bool = False) -> None:
        sim = env.sim  # forwarded by the substep loop just before this call
        sim.forward = _nothing
        try:
            pre_action(action, policy_step)
        finally:
            del sim.forward

    def lean_update_observables(force: bool = False) -> None:
        if force:
            update_observables(force=True)

    env._pre_action = lean_pre_action
    env._update_observables = lean_update_observables
    env._etts_lean = True


def uninstall(env: Any) -> None:
    """Puts robosuite's own methods back (for the tests that compare both)."""
    for name in _PATCHED:
        env.__dict__.pop(name, None)
    env._etts_lean = False
