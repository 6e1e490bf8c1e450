"""Training the imitation learner: supervised regression of the expert's actions
(:func:`train_policy`, behaviour cloning) and the DAgger loop (:func:`dagger`).

DAgger (Ross et al. 2011) rolls out a mixture (the expert acts with probability
``beta``, decaying per iteration, else the learner), the expert relabels every
visited state, the data are aggregated and the learner retrained.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import torch
from torch import nn
from tqdm.auto import tqdm

from policies.learning.dataset import ExpertDataset, ExpertObsFn, collect
from policies.learning.evaluation import evaluate
from policies.learning.mlp import MLPPolicy


@dataclass(frozen=True)
class TrainConfig:
    """Supervised regression settings (BC and each DAgger retraining)."""

    epochs: int = 30
    """Passes over the dataset."""
    batch_size: int = 256
    """Minibatch size (samples)."""
    learning_rate: float = 1e-3
    """Adam learning rate."""
    weight_decay: float = 0.0
    """Adam weight decay (L2)."""
    lr_final_fraction: float = 1.0
    """Learning rate at the last epoch over the initial one (cosine decay; 1: constant)."""
    seed: int = 0
    """Seed of the minibatch shuffling."""


def regress(
    net: nn.Module, x: torch.Tensor, y: torch.Tensor, config: TrainConfig, progress: bool = False
) -> list[float]:
    """Minibatch MSE regression of ``y`` on ``x`` (Adam, the cosine learning-rate
    schedule and the shuffling seed of ``config``), warm-starting from ``net``'s weights
    and leaving it in eval mode.

    Returns:
        The mean training loss of each epoch.
    """
    gen = torch.Generator().manual_seed(config.seed)
    opt = torch.optim.Adam(
        net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    n = x.shape[0]
    losses = []
    net.train()
    for epoch in tqdm(range(config.epochs), desc="train", disable=not progress, mininterval=0.5):
        frac = epoch / max(config.epochs - 1, 1)
        scale = config.lr_final_fraction + (1.0 - config.lr_final_fraction) * 0.5 * (
            1.0 + math.cos(math.pi * frac)
        )
        for group in opt.param_groups:
            group["lr"] = config.learning_rate * scale
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for start in range(0, n, config.batch_size):
            idx = perm[start : start + config.batch_size]
            loss = nn.functional.mse_loss(net(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * idx.numel()
        losses.append(total / n)
    net.eval()
    return losses


def train_policy(
    policy: MLPPolicy, data: ExpertDataset, config: TrainConfig, progress: bool = False
) -> list[float]:
    """Regress the expert's actions (MSE in the [-1, 1] action scale), warm-starting
    from the current weights (:func:`regress`).

    Returns:
        The mean training loss of each epoch.
    """
    x = torch.as_tensor(policy.normalised_features(data.obs), dtype=torch.float32)
    y = torch.as_tensor(policy.to_unit(data.actions), dtype=torch.float32)
    losses = regress(policy.net, x, y, config, progress)
    policy.sync()
    return losses


@dataclass(frozen=True)
class DAggerConfig:
    """DAgger schedule (Ross et al. 2011); iteration 0 is behaviour cloning."""

    initial_steps: int = 20_000
    """Expert-driven steps of iteration 0 (the BC dataset)."""
    iterations: int = 4
    """DAgger iterations after the BC one."""
    steps_per_iteration: int = 10_000
    """Steps rolled out (and relabelled) per DAgger iteration."""
    beta0: float = 0.5
    """Probability that the expert acts at the first DAgger iteration."""
    beta_decay: float = 0.5
    """``beta`` of iteration i >= 1 is ``beta0 * beta_decay ** (i - 1)``."""
    initial_epochs: int = 30
    """Training epochs on the BC dataset."""
    epochs_per_iteration: int = 10
    """Training epochs on the aggregated dataset after each DAgger iteration."""
    eval_episodes: int = 0
    """Evaluation episodes after each iteration (0: none)."""
    action_noise: float = 0.0
    """DART noise on the executed actions of every rollout (fraction of the half range)."""
    final_epochs: int = 0
    """Extra epochs on the final aggregated dataset after the last iteration (0: none)."""


def dagger(
    env,
    expert,
    config: DAggerConfig,
    train: TrainConfig,
    policy: MLPPolicy | None = None,
    expert_obs_fn: ExpertObsFn | None = None,
    seed: int = 0,
    progress: bool = True,
    on_iteration: Callable[[int, MLPPolicy, dict], None] | None = None,
    backend=None,
) -> tuple[MLPPolicy, ExpertDataset, list[dict]]:
    """Behaviour cloning followed by ``config.iterations`` DAgger iterations.

    Args:
        env: training env (Dict observations).
        expert: SB3-``predict`` expert.
        config: the DAgger schedule.
        train: regression settings (``train.epochs`` is overridden by the schedule).
        policy: learner to start from (default: :meth:`MLPPolicy.for_env`).
        expert_obs_fn: expert view of the learner's observation (privileged expert).
        seed: seeds the rollouts (iteration i uses ``seed + 1000 i``) and, when
            ``policy`` is None, the initial weights.
        progress: tqdm bars.
        on_iteration: called after each iteration with ``(i, policy, record)``
            (logging, checkpoints).
        backend: where :func:`policies.learning.dataset.collect` runs each iteration's
            episodes (None: here); every backend gives the same data, so the same
            learner.

    Returns:
        The learner, the aggregated dataset and one record per iteration
        (``iteration``, ``beta``, ``samples``, ``loss``, ``collect_steps_per_s``,
        ``collect_steps_per_cpu_s``, ``train_s`` and, with ``config.eval_episodes``,
        the figures of :func:`policies.learning.evaluation.evaluate`).
    """
    torch.manual_seed(seed)
    policy = policy if policy is not None else MLPPolicy.for_env(env)
    history: list[dict] = []
    data: ExpertDataset | None = None
    for it in range(config.iterations + 1):
        beta = 1.0 if it == 0 else config.beta0 * config.beta_decay ** (it - 1)
        new = collect(
            env,
            expert,
            config.initial_steps if it == 0 else config.steps_per_iteration,
            learner=None if it == 0 else policy,
            beta=beta,
            expert_obs_fn=expert_obs_fn,
            seed=seed + 1000 * it,
            progress=progress,
            desc=f"dagger {it} rollout",
            action_noise=config.action_noise,
            backend=backend,
        )
        if data is None:
            data = new
            policy.fit_normaliser(data.obs)
        else:
            data = data.concat(new)
        epochs = config.initial_epochs if it == 0 else config.epochs_per_iteration
        if it == config.iterations:
            epochs += config.final_epochs
        t0 = time.perf_counter()
        losses = train_policy(policy, data, TrainConfig(**{**asdict(train), "epochs": epochs}))
        record = {
            "iteration": it,
            "beta": beta,
            "samples": len(data),
            "loss": losses[-1] if losses else math.nan,
            "collect_steps_per_s": new.meta["steps_per_s"],
            "collect_steps_per_cpu_s": new.meta["steps_per_cpu_s"],
            "train_s": time.perf_counter() - t0,
        }
        if config.eval_episodes:
            record.update(evaluate(env, policy, config.eval_episodes, seed=10_000 + seed))
        history.append(record)
        if on_iteration is not None:
            on_iteration(it, policy, record)
    assert data is not None
    return policy, data, history


__all__ = ["DAggerConfig", "TrainConfig", "dagger", "regress", "train_policy"]
