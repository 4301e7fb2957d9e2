"""Single-agent gymnasium views (``comocavs/Expert-v0``, ``Gate-v0``, ``Monolithic-v0``): CAV 0 follows the
actions, the other CAVs are driven by a controller.

The view is the multi-agent env of its kind with one agent left to the caller: CAV 0's action
goes through that env's own ``commands`` (so a gate action still goes through the experts and
the shield), the others get the controller's speed and steering. Its episode is CAV 0's: it
ends when CAV 0 collides or leaves the road (terminated) or after ``max_steps`` steps
(truncated), and ``reset`` starts a new scenario. For training, the multi-agent VecEnv (every
CAV an agent) is faster. Like the PettingZoo env, it runs its simulation in this process, or in
a worker process when another one is live here (:mod:`comocavs_sumo.envs.hosting`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.control.base import Controller
from comocavs_sumo.envs.hosting import SimulationHost
from comocavs_sumo.envs.multi_agent import MultiAgentCoSimEnv
from comocavs_sumo.envs.rendering import RENDER_MODES, RingRenderer, check_render_mode, colliding_vehicles
from comocavs_sumo.geometry.track import RingTrack
from comocavs_sumo.sim.snapshot import Snapshot

StepResult = tuple[np.ndarray, float, bool, bool, dict[str, Any]]


class SingleAgentDriving:
    """CAV 0 of ``env`` driven by the caller, the other CAVs by ``others``; runs where the simulation does."""

    n_agents = 1
    render_mode = None  # drawn by the view, in the caller's process

    def __init__(self, env: MultiAgentCoSimEnv, others: Controller) -> None:
        self.env = env
        self.others = others
        self.observation_space = env.observation_space
        self.action_space = env.action_space
        self.steps = 0
        self.colliding = np.zeros(0, dtype=int)

    def reset(self, seed: int) -> np.ndarray:
        obs = self.env.reset(seed)
        self.others.reset(self.env.snapshot)
        self.steps = 0
        self.colliding = np.zeros(0, dtype=int)
        return obs[0]

    def _idle_actions(self) -> np.ndarray:
        """Actions of the other agents that only fill the batch (their commands are the controller's)."""
        n = self.env.n_agents
        if isinstance(self.action_space, gym.spaces.Discrete):  # a gate: keep each target lane
            return np.asarray(getattr(self.env, "target_lane", np.zeros(n, dtype=int))).copy()
        return np.zeros((n, *self.action_space.shape), dtype=self.action_space.dtype)

    def step(self, action: Any) -> StepResult:
        if not self.action_space.contains(np.asarray(action, dtype=self.action_space.dtype)):
            raise ComocavsError(f"action {action!r} is not in the action space {self.action_space}")
        cmd = self.others.act(self.env.snapshot)
        actions = self._idle_actions()
        actions[0] = action
        speed, steering = self.env.commands(actions)
        cmd_speed, cmd_steering = cmd.speed.copy(), cmd.steering.copy()
        cmd_speed[0], cmd_steering[0] = speed[0], steering[0]
        out = self.env.step_commands(cmd_speed, cmd_steering)
        self.steps += 1
        self.colliding = colliding_vehicles(out.events)
        respawned = np.flatnonzero(out.terminated | out.truncated)
        if len(respawned):
            self.others.on_respawn(respawned, self.env.snapshot)
        terminated = bool(out.terminated[0])
        truncated = bool(out.truncated[0]) or (not terminated and self.steps >= self.env.max_steps)
        info = {"reward_terms": {k: float(v[0]) for k, v in out.terms.items()}}
        obs = out.terminal_observations[0] if (terminated or truncated) else out.observations[0]
        return obs, float(out.rewards[0]), terminated, truncated, info

    def frame(self) -> tuple[Snapshot | None, np.ndarray | None, np.ndarray]:
        if self.env.snapshot is None:
            return None, None, self.colliding
        return self.env.snapshot, self.env.heading_lanes(), self.colliding

    def track(self) -> RingTrack:
        return self.env.track

    def close(self) -> None:
        self.env.close()


@dataclass(frozen=True)
class _Call:
    """A picklable request: the method ``name`` of the hosted :class:`SingleAgentDriving`, with the host call's
    argument tuple."""

    name: str

    def __call__(self, driving: SingleAgentDriving, arguments: tuple[Any, ...]) -> Any:
        return getattr(driving, self.name)(*arguments)


class SingleAgentCoSimEnv(gym.Env):
    """The gymnasium view of one kind (see the module docstring); ``factory(seed)`` builds its
    :class:`SingleAgentDriving` (picklable: it may run in a worker process)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(
        self,
        factory: Callable[[int], SingleAgentDriving],
        render_mode: str | None = None,
        in_process: bool | None = None,
        title: str = "comocavs",
    ) -> None:
        check_render_mode(render_mode)
        self.render_mode = render_mode
        self.title = title
        self._host = SimulationHost(factory, 0, in_process)  # type: ignore[arg-type]
        self.observation_space = self._host.observation_space
        self.action_space = self._host.action_space
        self._renderer = RingRenderer(self._host.call(_Call("track"), ()), title)
        self._collisions = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, 2**31 - 1)) if seed is None else int(seed)
        self._collisions = 0
        return self._host.call(_Call("reset"), (episode_seed,)), {}

    def step(self, action: Any) -> StepResult:
        obs, reward, terminated, truncated, info = self._host.call(_Call("step"), (np.asarray(action),))
        self._collisions += int(terminated)
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The ring from above (``render_mode="rgb_array"``): an (height, width, 3) uint8 array."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; make the env with render_mode='rgb_array'")
            return None
        snap, target, colliding = self._host.call(_Call("frame"), ())
        if snap is None:
            raise ComocavsError("render() before reset(): there is nothing to draw yet")
        return self._renderer.rgb(snap, target, colliding, self._collisions)

    def close(self) -> None:
        self._host.close()
        self._renderer.close()
