"""Residual RL on a hard user: PPO learns a correction of teleoperation that helps a
laggy and noisy user reach a hidden goal on ``JacoSharedAutonomy-v0``.

Schaff & Walter 2020 ("Residual policy learning for shared autonomy"): the action is
``clip(a_h + residual_scale * half_range * r)``, ``a_h`` the user's command through
the reference teleoperation (:class:`policies.teleop.TeleopPolicy`), ``r`` the agent's
correction in [-1, 1]^7. The correction's mean layer starts at zero, so the agent
starts as pure teleoperation (``benchmarks._sb3.zero_init_residual``).

What the plain residual lacks, and this one has
(:class:`policies.learning.residual.IntentFeatures`): the env's observation does not say
which candidate the user wants. The agent also sees the belief of a maximum-entropy goal
predictor (updated with the user's twist every step), each candidate's goal errors
(squashed), and ``assist``, the joint velocities of a P-controlled twist toward the most
likely candidate, in correction units. With ``--assist-action`` (default) its action has
an 8th entry, a gain on ``assist`` added to the 7-D correction (zero-initialised as
well). The loaded policy (``policies.learning.learned.load_policy``) recomputes the
features from raw observations and resets the belief on ``episode_start``.

Training reward (the evaluation keeps the env's own): the env's terms without the
agreement bonus (``--train-env-kwargs``: success +1, wrong goal -1, time), plus
``--correction-weight`` x the correction's own progress toward the true goal (first
order: its joint velocities through the Jacobian, onto the gradient of the time to
go at joystick speed, x dt), which does not carry the user's noisy motion the way the
whole step's progress (``--progress-weight``, potential-based) does. The true goal
is only in ``info``, never in the agent's observation. Measured in pilots (100k-step
budgets, 20 held-out episodes): with the env's reward plus whole-step progress, PPO
drifted from teleoperation's 0.35 down to 0.05-0.20; with the correction reward it
rose (7-D correction 0.40 at 40k steps, with the assist gain 0.55).

The defaults are the shipped checkpoint's recipe (``residual_laggy_noisy``): the agent
starts as the fixed rule (:class:`policies.learning.residual.AssistRule`, the assist
twist always added: ``--assist-gain-init 1``), trains and is evaluated behind the
predictive safety filter (``--safety-filter``), explores little (``--log-std-init
-2``) and ships the weights of its best evaluation on the validation seeds 10,000-10,049
(``--keep-best``, 50 episodes); the final evaluation runs on seeds 11,000-11,199. The
shipped run: 401,408 steps, 1,382 s on one core (1,367 s CPU, 365 steps/s with the
filter); best validation point 0.94 at 50k steps; on the 200 report seeds 0.850
success, 0.015 wrong goal, against teleoperation's 0.325 (+52.5 pp) and the fixed
rule's 0.845 (+0.5 pp): it keeps the rule's level and does not beat it (issue 22 asks
for +5 pp). A second run (``--learning-rate 1e-4 --clip-range 0.1``) never beat its
start on the validation seeds, so it shipped the rule itself (0.845). The earlier
recipe (from teleoperation, unfiltered, the last weights) gave 0.700 on seeds
10,000-10,199 and lost 26-34 points behind the filter.

    taskset -c 0 python -m benchmarks.train_residual              # the shipped recipe
    taskset -c 0 python -m benchmarks.train_residual --export \\
        policies/checkpoints/residual_laggy_noisy.zip

Every ``--eval-freq`` environment steps the deterministic policy is evaluated on
held-out reset seeds ``--eval-seed`` ... (the training envs are seeded from
``--seed``, then run on their own streams), teleoperation once on the same seeds.
Outputs under ``runs/JacoSharedAutonomy-v0__train_residual__<seed>__<time>/``:
``args.json``, ``progress.csv`` (SB3 logger), ``train_episodes.csv`` (every training
episode: env steps, return, length, success, wrong goal), ``eval.csv`` (env steps,
held-out success and wrong-goal rates, mean return, wall time),
``learning_curve.png`` (success rate and return vs env steps, held-out and training,
with teleoperation's), ``model.zip`` + ``model.json`` (sidecar) and ``results.json``:
the final model through ``load_policy`` beside teleoperation on
``--final-eval-episodes`` held-out seeds.
"""

from __future__ import annotations

import functools
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import torch
from stable_baselines3 import PPO

import jaco_env  # noqa: F401  (registers the environments)
from benchmarks._args import make_run_dir, parse_args, run_name
from benchmarks._goal_eval import export_small
from benchmarks._machine import machine_line
from benchmarks._residual_eval import CurveCallback, held_out, plot_curve
from benchmarks._sb3 import configure_logger, zero_init_residual
from policies.learning.learned import load_policy
from policies.learning.residual import (
    INTENT_DEFAULTS,
    AssistRule,
    make_sb3_env,
    sb3_spec,
    write_sidecar,
)
from policies.safety import SafetyFilterWrapper
from policies.teleop import TeleopPolicy

EXPERIMENT = "train_residual"


@dataclass(frozen=True)
class Args:
    env_id: str = "JacoSharedAutonomy-v0"
    """Environment id (a hidden-goal env with ``candidate_goals``)."""
    env_kwargs: str = '{"user": "laggy+noisy"}'
    """JSON dict of keyword arguments for gym.make (training and evaluation)."""
    train_env_kwargs: str = '{"agreement_weight": 0.0}'
    """JSON dict of keyword arguments added for the training envs only (reward terms)."""
    seed: int = 0
    """Seed of the training envs, the networks and the sampling."""
    total_timesteps: int = 400_000
    """Environment steps over all envs."""
    num_envs: int = 8
    """Environments stepped in this process (DummyVecEnv: one core, batched inference)."""
    residual_scale: float = 0.25
    """Largest correction, as a fraction of the action half range."""
    residual_penalty: float = 0.0
    """Reward penalty per step on the mean squared correction."""
    progress_weight: float = 0.0
    """Weight of the potential-based progress reward (per second of time to go gained)."""
    correction_weight: float = 5.0
    """Weight of the reward for the correction's own progress toward the true goal."""
    intent: bool = True
    """Give the agent the goal predictor's belief, the goal errors and the assist twist."""
    assist_action: bool = True
    """An 8th action entry: a gain on the assist joint velocities, added to the 7-D
    correction (needs --intent)."""
    assist_gain_init: float = 1.0
    """Initial mean of the assist gain (the 8th action entry): 0 starts the agent as
    teleoperation, 1 as the fixed rule (:class:`policies.learning.residual.AssistRule`:
    the assist twist always added)."""
    learning_rate: float = 3e-4
    """Adam learning rate (the initial one with --lr-schedule linear)."""
    lr_schedule: Literal["constant", "linear"] = "constant"
    """Learning rate over training: constant, or linear down to 0 at the end."""
    n_steps: int = 512
    """Rollout length per environment between updates."""
    batch_size: int = 512
    """Minibatch size."""
    n_epochs: int = 10
    """Optimisation epochs per rollout."""
    gamma: float = 0.95
    """Discount factor."""
    gae_lambda: float = 0.8
    """GAE lambda."""
    clip_range: float = 0.2
    """PPO clipping parameter."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    log_std_init: float = -2.0
    """Initial log-std of the Gaussian correction (unit action scale)."""
    net_arch: tuple[int, ...] = (128, 128)
    """Hidden layer widths of the policy and value networks."""
    eval_freq: int = 50_000
    """Evaluate on the held-out seeds every this many env steps (0: only at the end)."""
    eval_episodes: int = 50
    """Held-out episodes per evaluation during training."""
    eval_seed: int = 10_000
    """First held-out reset seed of the evaluations during training (episode i:
    eval_seed + i), the validation range of --keep-best."""
    keep_best: bool = True
    """Ship the weights of the best evaluation during training (on the validation
    seeds) instead of the last."""
    final_eval_episodes: int = 200
    """Held-out episodes of the final evaluation (agent, teleoperation and the fixed
    rule, same seeds)."""
    final_eval_seed: int = 11_000
    """First reset seed of the final evaluation (with --keep-best, give one outside the
    validation range)."""
    export: str = ""
    """Also save the final model (without optimiser state) and its sidecar here."""
    torch_threads: int = 1
    """Torch CPU threads (the machine is shared)."""
    safety_filter: bool = True
    """Train and evaluate behind the predictive safety filter
    (``policies.safety.SafetyFilterWrapper`` right on the env, inside the residual
    action map); the teleoperation baseline of the evaluations runs behind it too."""


def env_settings(args: Args) -> dict[str, Any]:
    """Keyword arguments of :func:`policies.learning.residual.make_sb3_env` for ``args``."""
    return {
        "residual": True,
        "safety_filter": args.safety_filter,
        "residual_scale": args.residual_scale,
        "residual_penalty": args.residual_penalty,
        "intent": {**INTENT_DEFAULTS, "assist_action": args.assist_action} if args.intent else None,
    }


def make_train_envs(args: Args, env_kwargs: dict[str, Any]):
    """``num_envs`` seeded training envs (with the progress reward) in this process."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    settings = env_settings(args)

    def factory():
        return make_sb3_env(
            args.env_id,
            {**env_kwargs, **json.loads(args.train_env_kwargs)},
            **settings,
            progress_weight=args.progress_weight,
            correction_weight=args.correction_weight,
        )

    return make_vec_env(
        factory,
        n_envs=args.num_envs,
        seed=args.seed,
        vec_env_cls=DummyVecEnv,
        monitor_kwargs={"info_keywords": ("is_success", "is_wrong_goal")},
    )


def _linear(start: float, progress_remaining: float) -> float:
    """SB3 schedule: ``start`` at the beginning, 0 at the end."""
    return start * progress_remaining


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(Args, argv)
    torch.set_num_threads(args.torch_threads)
    env_kwargs = json.loads(args.env_kwargs)
    run_dir = make_run_dir(run_name(args.env_id, EXPERIMENT, args.seed), args)
    envs = make_train_envs(args, env_kwargs)
    local = make_sb3_env(args.env_id, env_kwargs, **env_settings(args))
    hyper = {
        k: v
        for k, v in asdict(args).items()
        if k not in ("env_id", "env_kwargs", "seed", "export", "torch_threads")
    }
    spec = sb3_spec(
        local,
        "PPO",
        args.env_id,
        env_kwargs,
        True,
        args.residual_scale,
        args.residual_penalty,
        run_name=run_dir.name,
        seed=args.seed,
        hyperparameters=hyper,
        train_env_kwargs=json.loads(args.train_env_kwargs),
        progress_weight=args.progress_weight,
        correction_weight=args.correction_weight,
        safety_filter=args.safety_filter,
    )
    local.close()
    model = PPO(
        "MlpPolicy",
        envs,
        learning_rate=(
            args.learning_rate
            if args.lr_schedule == "constant"
            else functools.partial(_linear, args.learning_rate)
        ),
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        gamma=args.gamma,
        gae_lambda=args.gae_lambda,
        clip_range=args.clip_range,
        ent_coef=args.ent_coef,
        policy_kwargs={"net_arch": list(args.net_arch), "log_std_init": args.log_std_init},
        seed=args.seed,
        device="cpu",
    )
    zero_init_residual(model)
    if args.assist_gain_init:
        if not args.assist_action:
            raise ValueError("--assist-gain-init needs --assist-action")
        with torch.no_grad():
            model.policy.action_net.bias[7] = float(args.assist_gain_init)
    configure_logger(model, run_dir)
    eval_env = gym.make(args.env_id, **env_kwargs)
    if args.safety_filter:
        eval_env = SafetyFilterWrapper(eval_env)
    callback = CurveCallback(
        spec,
        eval_env,
        run_dir,
        args.eval_freq,
        args.eval_episodes,
        args.eval_seed,
        keep_best=args.keep_best,
    )
    t0 = time.perf_counter()
    c0 = time.process_time()
    model.learn(total_timesteps=args.total_timesteps, callback=callback)
    callback.finish()
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    envs.close()
    train_s = wall - callback.eval_s
    steps = int(model.num_timesteps)

    # Final evaluation: the saved model through load_policy, teleoperation and the
    # fixed rule, on the same seeds.
    t1 = time.perf_counter()
    if callback.best_state is not None:
        model.policy.load_state_dict(callback.best_state)
    spec = {
        **spec,
        "validation": {
            "reset_seeds": [args.eval_seed, args.eval_seed + args.eval_episodes - 1],
            "kept": "best" if args.keep_best else "last",
            **({"best": callback.best} if callback.best is not None else {}),
        },
        "total_timesteps": steps,
        "train_wall_s": wall,
        "train_cpu_s": cpu,
        "train_steps_per_s": steps / max(train_s, 1e-9),
    }
    path = export_small(model, spec, run_dir / "model.zip")
    n, first = args.final_eval_episodes, args.final_eval_seed
    teleop = held_out(eval_env, TeleopPolicy(), n, first)
    rule = held_out(eval_env, AssistRule(args.env_id, env_kwargs, args.residual_scale), n, first)
    agent = held_out(eval_env, load_policy(path), n, first)
    evaluation = {
        "env_id": args.env_id,
        "env_kwargs": env_kwargs,
        "safety_filter": args.safety_filter,
        "episodes": n,
        "reset_seeds": [first, first + n - 1],
        "agent": {k: v for k, v in agent.items() if k != "outcomes"},
        "teleop": {k: v for k, v in teleop.items() if k != "outcomes"},
        "assist_rule": {k: v for k, v in rule.items() if k != "outcomes"},
        "success_gain_pp": 100.0 * (agent["success_rate"] - teleop["success_rate"]),
        "success_over_rule_pp": 100.0 * (agent["success_rate"] - rule["success_rate"]),
    }
    spec = {**spec, "evaluation": evaluation}
    write_sidecar(path, spec)
    if args.export:
        export_small(model, spec, Path(args.export))
    results = {
        "run_name": run_dir.name,
        "machine": machine_line(),
        "total_timesteps": steps,
        "train_wall_s": wall,
        "train_cpu_s": cpu,
        "train_s_without_eval": train_s,
        "train_steps_per_s": steps / max(train_s, 1e-9),
        "evaluation": evaluation,
        "agent_outcomes": agent["outcomes"],
        "teleop_outcomes": teleop["outcomes"],
        "assist_rule_outcomes": rule["outcomes"],
        "final_eval_wall_s": time.perf_counter() - t1,
    }
    (run_dir / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    plot_curve(
        run_dir,
        run_dir / "learning_curve.png",
        {**teleop, "eval_episodes": args.eval_episodes},
        f"Residual PPO, {args.env_id} {env_kwargs}: held-out success vs steps",
    )
    print(f"Machine: {results['machine']}")
    print(
        f"{run_dir.name}: {steps} steps in {wall:.0f} s ({train_s:.0f} s without the "
        f"evaluations, {results['train_steps_per_s']:.0f} steps/s; CPU {cpu:.0f} s); "
        f"{args.final_eval_episodes} held-out episodes: success {agent['success_rate']:.3f} "
        f"(wrong goal {agent['wrong_goal_rate']:.3f}) vs teleoperation "
        f"{teleop['success_rate']:.3f} ({teleop['wrong_goal_rate']:.3f}), "
        f"{evaluation['success_gain_pp']:+.1f} pp; the fixed rule {rule['success_rate']:.3f} "
        f"({rule['wrong_goal_rate']:.3f}), {evaluation['success_over_rule_pp']:+.1f} pp",
        flush=True,
    )
    return results


if __name__ == "__main__":
    main()
