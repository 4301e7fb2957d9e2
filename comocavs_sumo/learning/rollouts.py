"""PPO rollouts sampled inside the simulation workers, one message per worker and iteration.

SB3's ``collect_rollouts`` runs the policy in the trainer and sends the actions to the workers
every step: two pipe messages and a wake-up per step and worker, and the workers wait while the
trainer decides. Measured on 2 cores (expert env, 8 CAVs): the step costs 0.73 ms in one process
but 1.59 ms through one worker, and a training iteration's rollout took 0.76 s for 4,096
transitions with 2 workers. Here every worker runs a copy of the policy for its own agents for
the whole rollout and sends it back at once (0.31-0.39 s for that rollout); the trainer only
fills SB3's rollout buffer.

What PPO learns from is unchanged: the same buffer contents (observations, actions before
clipping, rewards with the value of the last observation added where an episode is truncated,
episode starts, values, log-probabilities) and the same advantages. Only the random numbers that
draw the actions differ: each worker draws from its own generator, seeded by the training seed,
the worker and the iteration, so a run is the same for the same seed and worker count. With a
trained policy fixed, both ways give the same buffer statistics within their standard errors
(docs/changes.md, "Re-trained with the rollouts in the workers").
"""

from __future__ import annotations

import copy
import os
import pickle
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import CategoricalDistribution, DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import RolloutBufferSamples
from stable_baselines3.common.vec_env import VecEnv
from torch.distributions import Distribution

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.envs.multi_agent import MultiAgentCoSimEnv
from comocavs_sumo.envs.vec_env import CoSimVecEnv


@dataclass(frozen=True)
class RolloutRequest:
    """What a worker needs to sample one rollout of its agents (pickled once per iteration)."""

    policy: bytes
    """The current policy, pickled without its optimizer (see :func:`pickled_policy`)."""
    n_steps: int
    gamma: float
    seed: int
    """Seeds the worker's action noise for this rollout (see :func:`rollout_seed`)."""
    mask_actions: bool = False
    """Draw each action among those the env leaves open (:meth:`MultiAgentCoSimEnv.action_choices`), and record
    them (``ppo.mask_vetoed``)."""


@dataclass(frozen=True)
class Rollout:
    """One worker's rollout: arrays of shape (n_steps, n_agents, ...)."""

    observations: np.ndarray
    actions: np.ndarray
    """As sampled (before clipping to the action box); (n_steps, n_agents) for a discrete action."""
    rewards: np.ndarray
    """The environment's rewards (episode returns add these)."""
    bootstrap: np.ndarray
    """gamma x value of the last observation, where an episode was truncated (PPO learns from rewards + this)."""
    episode_starts: np.ndarray
    values: np.ndarray
    log_probs: np.ndarray
    dones: np.ndarray
    last_observations: np.ndarray
    """(n_agents, obs size): the observations after the last step."""
    last_values: np.ndarray
    term_names: tuple[str, ...]
    terms: np.ndarray
    """(len(term_names), n_steps, n_agents): the weighted reward terms."""
    choices: np.ndarray | None = None
    """(n_steps, n_agents, n_actions): the actions open at each step, with ``mask_actions``."""


def rollout_seed(seed: int, worker: int, iteration: int) -> int:
    """The action-noise seed of ``worker`` in ``iteration`` of a run seeded ``seed`` (independent streams)."""
    return int(np.random.SeedSequence([seed, worker, iteration]).generate_state(1)[0])


def pickled_policy(policy: ActorCriticPolicy) -> bytes:
    """The policy's modules and weights as plain pickle bytes: without the optimizer (as much again to send) and the
    last update's distribution (tensors of the autograd graph)."""
    clone = copy.copy(policy)  # shallow: shares the modules, owns its attribute dict
    clone.optimizer = None
    clone.action_dist = copy.copy(policy.action_dist)
    clone.action_dist.distribution = None
    return pickle.dumps(clone, protocol=pickle.HIGHEST_PROTOCOL)


def _distribution_and_values(policy: ActorCriticPolicy, obs: torch.Tensor) -> tuple[Any, torch.Tensor]:
    """The policy's action distribution and its values for ``obs`` from one pass of the feature extractor(s)."""
    features = policy.extract_features(obs)
    if policy.share_features_extractor:
        latent_pi, latent_vf = policy.mlp_extractor(features)
    else:
        latent_pi = policy.mlp_extractor.forward_actor(features[0])
        latent_vf = policy.mlp_extractor.forward_critic(features[1])
    return policy._get_action_dist_from_latent(latent_pi), policy.value_net(latent_vf)


def masked(dist: Any, choices: torch.Tensor | None) -> Any:
    """The categorical ``dist`` over the open actions only (``choices``: bool, one row per observation), as invalid
    action masking does it (Huang and Ontanon 2022): the closed ones get the lowest logit, so that a step with one open
    action has log-probability 0 and entropy 0 whatever the weights, and adds nothing to the policy's gradient."""
    if choices is None:
        return dist
    logits = dist.distribution.logits
    dist.distribution = torch.distributions.Categorical(
        logits=torch.where(choices, logits, torch.finfo(logits.dtype).min)
    )
    return dist


def _act(
    policy: ActorCriticPolicy, obs: torch.Tensor, generator: torch.Generator, choices: torch.Tensor | None = None
) -> tuple[torch.Tensor, ...]:
    """(actions, values, log-probabilities) as ``ActorCriticPolicy.forward`` computes them, drawn from ``generator``
    (among ``choices`` where given)."""
    dist, values = _distribution_and_values(policy, obs)
    dist = masked(dist, choices)
    values = values.flatten()
    if isinstance(dist, DiagGaussianDistribution):
        normal = dist.distribution
        actions = normal.mean + normal.stddev * torch.randn(normal.mean.shape, generator=generator)
    elif isinstance(dist, CategoricalDistribution):
        actions = torch.multinomial(dist.distribution.probs, 1, generator=generator).squeeze(-1)
    else:
        raise ComocavsError(f"worker rollouts support Gaussian and categorical actions, not {type(dist).__name__}")
    return actions, values, dist.log_prob(actions)


@contextmanager
def torch_settings(threads: int) -> Iterator[None]:
    """Run the block on ``threads`` torch threads and without torch.distributions' argument checks (a third of a
    rollout step's policy time: SB3 builds a distribution on every call; the values are the same)."""
    before = torch.get_num_threads(), Distribution._validate_args
    torch.set_num_threads(threads)
    Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        torch.set_num_threads(before[0])
        Distribution.set_default_validate_args(before[1])


def sample_rollout(env: MultiAgentCoSimEnv, request: RolloutRequest) -> Rollout:
    """Run ``request.policy`` on every agent of ``env`` for ``request.n_steps`` steps (in the worker holding
    ``env``)."""
    policy = pickle.loads(request.policy)
    space = policy.action_space
    generator = torch.Generator().manual_seed(request.seed)
    steps: dict[str, list[np.ndarray]] = {name: [] for name in _PER_STEP}
    choices: list[np.ndarray] = []
    # A batch of one simulation's agents: one thread is fastest (see learning.inference).
    with torch_settings(threads=1), torch.inference_mode():
        obs, starts = env.observations, env.episode_starts
        for _ in range(request.n_steps):
            open_now = env.action_choices() if request.mask_actions else None
            if open_now is not None:
                choices.append(open_now)
            actions, values, log_probs = _act(
                policy, torch.as_tensor(obs), generator, None if open_now is None else torch.as_tensor(open_now)
            )
            actions = actions.numpy()
            out = env.step(np.clip(actions, space.low, space.high) if isinstance(space, spaces.Box) else actions)
            truncated = np.flatnonzero(out.truncated)
            bootstrap = np.zeros(env.n_agents, np.float32)
            if len(truncated):
                terminal = torch.as_tensor(out.terminal_observations[truncated])
                bootstrap[truncated] = request.gamma * policy.predict_values(terminal).flatten().numpy()
            names = tuple(out.terms)
            for name, value in zip(
                _PER_STEP,
                (obs, actions, out.rewards, bootstrap, starts, values.numpy(), log_probs.numpy(),
                 out.terminated | out.truncated, np.stack([out.terms[k] for k in names])),
                strict=True,
            ):  # fmt: skip
                steps[name].append(value)
            obs, starts = out.observations, env.episode_starts
        last_values = policy.predict_values(torch.as_tensor(obs)).flatten().numpy()
    terms = np.stack(steps.pop("terms"), axis=1)
    return Rollout(
        **{name: np.stack(values) for name, values in steps.items()},
        last_observations=obs,
        last_values=last_values,
        term_names=names,
        terms=terms,
        choices=np.stack(choices) if choices else None,
    )


_PER_STEP = (
    "observations", "actions", "rewards", "bootstrap", "episode_starts", "values", "log_probs", "dones", "terms",
)  # fmt: skip
"""The :class:`Rollout` fields recorded at every step (``terms`` per term, stacked on the term axis)."""


class ChoiceSamples(NamedTuple):
    """SB3's rollout minibatch with the open actions of each of its steps (bool, (batch, n_actions))."""

    observations: torch.Tensor
    actions: torch.Tensor
    old_values: torch.Tensor
    old_log_prob: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor
    choices: torch.Tensor


class ChoiceRolloutBuffer(RolloutBuffer):
    """SB3's rollout buffer that also keeps each step's open actions (``ppo.mask_vetoed``), shuffled with the rest."""

    choices: np.ndarray

    def reset(self) -> None:
        super().reset()
        self.choices = np.ones((self.buffer_size, self.n_envs, int(self.action_space.n)), dtype=bool)

    def get(self, batch_size: int | None = None) -> Iterator[ChoiceSamples]:  # type: ignore[override]
        if not self.generator_ready:  # SB3 flattens its own arrays once, on the first call
            self.choices = self.swap_and_flatten(self.choices)
        yield from super().get(batch_size)  # type: ignore[misc]

    def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> ChoiceSamples:  # type: ignore[override]
        samples: RolloutBufferSamples = super()._get_samples(batch_inds, env)
        return ChoiceSamples(*samples, choices=torch.as_tensor(self.choices[batch_inds]))


class CoSimPPO(PPO):
    """SB3 PPO whose rollouts are sampled in the simulation workers of a :class:`CoSimVecEnv` (see the module
    docstring); any other VecEnv gets SB3's own rollouts. The update is SB3's, on every core: the simulation workers
    wait meanwhile."""

    update_threads: int | None = None
    """Threads of the update: every core of this process by default; a sweep trial sets the CPUs it reserved, so
    that trials sharing a node do not oversubscribe it."""
    value_warmup_iters: int = 0
    """The run's first iterations whose update trains only the value function (``ppo.value_warmup_iters``)."""
    anchor: ActorCriticPolicy | None = None
    """The policy a fine-tune stays near (its ``--init``), with :attr:`anchor_kl` (``ppo.anchor_kl``)."""
    anchor_kl: float = 0.0
    anchor_decay_iters: int = 0
    mask_vetoed: bool = False
    """Sample and learn each lane choice among the lanes the shield leaves open (``ppo.mask_vetoed``); needs a
    :class:`ChoiceRolloutBuffer`."""

    def mask_vetoed_choices(self) -> None:
        """Turn on :attr:`mask_vetoed`, with the buffer that keeps the open choices."""
        if not isinstance(self.action_space, spaces.Discrete):
            raise ComocavsError("ppo.mask_vetoed masks lane choices; this policy's actions are not discrete")
        self.mask_vetoed = True
        if not isinstance(self.rollout_buffer, ChoiceRolloutBuffer):
            self.rollout_buffer = ChoiceRolloutBuffer(
                self.n_steps, self.observation_space, self.action_space, device=self.device, gamma=self.gamma,
                gae_lambda=self.gae_lambda, n_envs=self.n_envs,
            )  # fmt: skip

    def train(self) -> None:
        cores = len(os.sched_getaffinity(0))
        iteration = self.num_timesteps // (self.n_steps * self.env.num_envs)  # 1 at the run's first update
        warmup = frozen_actor(self.policy) if iteration <= self.value_warmup_iters else nullcontext()
        weight = anchor_weight(self.anchor_kl, self.anchor_decay_iters, iteration)
        with torch_settings(threads=min(cores, self.update_threads or cores)), warmup:
            if (self.anchor is None or weight == 0.0) and not self.mask_vetoed:
                super().train()
            else:
                self._train_own(weight if self.anchor is not None else 0.0)

    def _train_own(self, weight: float) -> None:
        """SB3's PPO update (clipped surrogate, value and entropy losses over ``n_epochs`` passes of minibatches, no
        value clipping) plus ``weight`` x KL(anchor || policy) on each minibatch's observations (a fine-tune pulled
        back towards the policy it started from), the distributions over the open actions only with
        :attr:`mask_vetoed`; with ``target_kl``, an update's epochs stop where SB3's stop (the approximate KL to the
        rollout's policy over 1.5 x ``target_kl`` on a minibatch, before its step)."""
        policy, anchor = self.policy, self.anchor
        policy.set_training_mode(True)
        self._update_learning_rate(policy.optimizer)
        clip = self.clip_range(self._current_progress_remaining)
        logs: dict[str, list[float]] = {k: [] for k in ("pg", "value", "entropy", "kl", "anchor_kl", "clip")}
        stopped = False
        for _ in range(self.n_epochs):
            for batch in self.rollout_buffer.get(self.batch_size):
                actions = batch.actions
                if isinstance(self.action_space, spaces.Discrete):
                    actions = actions.long().flatten()
                choices = batch.choices if self.mask_vetoed else None
                dist, values = _distribution_and_values(policy, batch.observations)
                dist = masked(dist, choices)
                log_prob, entropy = dist.log_prob(actions), dist.entropy()
                advantages = batch.advantages
                if self.normalize_advantage and len(advantages) > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                ratio = torch.exp(log_prob - batch.old_log_prob)
                pg_loss = -torch.min(advantages * ratio, advantages * torch.clamp(ratio, 1 - clip, 1 + clip)).mean()
                value_loss = torch.nn.functional.mse_loss(batch.returns, values.flatten())
                entropy_loss = -torch.mean(entropy)
                anchor_loss = torch.zeros(())
                if weight > 0.0:
                    with torch.no_grad():
                        anchored = masked(anchor.get_distribution(batch.observations), choices)
                    kl = torch.distributions.kl_divergence(anchored.distribution, dist.distribution)
                    anchor_loss = (kl.sum(dim=1) if kl.dim() > 1 else kl).mean()
                loss = pg_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss + weight * anchor_loss
                with torch.no_grad():
                    log_ratio = log_prob - batch.old_log_prob
                    approx_kl = torch.mean(torch.exp(log_ratio) - 1 - log_ratio).item()
                if self.target_kl is not None and approx_kl > 1.5 * self.target_kl:
                    stopped = True
                    break
                policy.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), self.max_grad_norm)
                policy.optimizer.step()
                for key, value in zip(
                    logs,
                    (pg_loss.item(), value_loss.item(), entropy_loss.item(), approx_kl, anchor_loss.item(),
                     torch.mean((torch.abs(ratio - 1) > clip).float()).item()),
                    strict=True,
                ):  # fmt: skip
                    logs[key].append(value)
            self._n_updates += 1
            if stopped:
                break
        for key, name in (("pg", "policy_gradient_loss"), ("value", "value_loss"), ("entropy", "entropy_loss"),
                          ("kl", "approx_kl"), ("anchor_kl", "anchor_kl"), ("clip", "clip_fraction")):  # fmt: skip
            self.logger.record(f"train/{name}", float(np.mean(logs[key])) if logs[key] else float("nan"))
        self.logger.record("train/anchor_weight", weight)
        if self.mask_vetoed:
            self.logger.record("train/open_choice_share", float(np.mean(self.rollout_buffer.choices.all(axis=-1))))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def collect_rollouts(
        self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer, n_rollout_steps: int
    ) -> bool:
        if not isinstance(env, CoSimVecEnv) or self.use_sde:
            if self.mask_vetoed:
                raise ComocavsError("ppo.mask_vetoed needs the rollouts sampled in the simulations (a CoSimVecEnv)")
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        self.policy.set_training_mode(False)
        rollout_buffer.reset()
        callback.on_rollout_start()
        iteration = self.num_timesteps // (n_rollout_steps * env.num_envs)
        policy = pickled_policy(self.policy)
        requests = [
            RolloutRequest(
                policy, n_rollout_steps, self.gamma, rollout_seed(self.seed or 0, k, iteration), self.mask_vetoed
            )
            for k in range(env.n_simulations)
        ]
        parts: list[Rollout] = env.call(sample_rollout, requests)

        def joined(name: str) -> np.ndarray:
            """(n_steps, num_envs, ...): the workers' agents side by side, in sub-environment order."""
            return np.concatenate([getattr(p, name) for p in parts], axis=1)

        obs, actions, rewards, dones = joined("observations"), joined("actions"), joined("rewards"), joined("dones")
        learned_rewards = rewards + joined("bootstrap")
        starts, values, log_probs = joined("episode_starts"), joined("values"), joined("log_probs")
        episodes = env.account(rewards, dones, [(p.term_names, p.terms) for p in parts])
        self.ep_info_buffer.extend(info for _, info in episodes)
        if isinstance(self.action_space, spaces.Discrete):
            actions = actions[..., None]
        if self.mask_vetoed:
            rollout_buffer.choices[:] = joined("choices")
        for t in range(n_rollout_steps):
            rollout_buffer.add(
                obs[t], actions[t], learned_rewards[t], starts[t], torch.as_tensor(values[t]),
                torch.as_tensor(log_probs[t]),
            )  # fmt: skip
            self.num_timesteps += env.num_envs
            if not callback.on_step():
                return False
        self._last_obs = np.concatenate([p.last_observations for p in parts])
        self._last_episode_starts = dones[-1]
        last_values = torch.as_tensor(np.concatenate([p.last_values for p in parts]))
        rollout_buffer.compute_returns_and_advantage(last_values=last_values, dones=dones[-1])
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True


def anchor_weight(start: float, decay_iters: int, iteration: int) -> float:
    """The KL anchor's weight at ``iteration`` (1-based): ``start``, falling linearly to 0 over ``decay_iters``
    iterations (0: it stays ``start``)."""
    if decay_iters == 0:
        return start
    return start * max(0.0, 1.0 - (iteration - 1) / decay_iters)


def value_parameters(policy: ActorCriticPolicy) -> set[int]:
    """The ids of the parameters only the value function uses (its head, and its own feature extractor if it has
    one); a shared feature extractor belongs to the actor as well."""
    own = [policy.mlp_extractor.value_net, policy.value_net]
    if not policy.share_features_extractor:
        own.append(policy.vf_features_extractor)
    return {id(p) for module in own for p in module.parameters()}


@contextmanager
def frozen_actor(policy: ActorCriticPolicy) -> Iterator[None]:
    """Within the block every parameter but the value function's own takes no gradient, so that an update leaves the
    policy's actions exactly as they were (Adam skips parameters without a gradient) while the critic learns the
    returns: a fine-tune's first updates, whose advantages a fresh critic would otherwise make noise."""
    value = value_parameters(policy)
    frozen = [p for p in policy.parameters() if id(p) not in value and p.requires_grad]
    for p in frozen:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in frozen:
            p.requires_grad_(True)
