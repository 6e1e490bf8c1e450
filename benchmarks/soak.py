"""Soak: what a long campaign of use would find, in one bounded run.

Runs episodes over every environment (``jaco_env.ENV_IDS``) and every policy (the
reaching benchmark's registry, the shipped learned checkpoint, ``TeleopPolicy`` and
random actions) with adversarial joystick users (random sticks and buttons at random
rates, mode thrashing, both buttons held, extreme but finite inputs) and random
``control_dt``, ``n_goals`` and ``n_objects``; then creates and renders ``rgb_array``
envs in a loop. It reports every anomaly:

- exceptions, grouped by type, message and innermost frame, with a scenario to replay;
- constraint violations (EE below the ground height, joint limits, EE speed above 2 %
  over 0.4 m/s), counted against the NMPC-driven policies and reported apart for the
  others (the env flags any policy, random actions included);
- NMPC fallbacks: the ``NMPCRecord.status`` of every solve, per policy;
- episodes whose trajectory (hash of every observation and action) differs when the
  same seed is run again later on the same env and policy;
- bad-input probes (``benchmarks.soak_probes``: a NaN or misshapen action, NaN
  observations to the policy, a NaN joint state) in one episode in four, each of
  which must raise an error naming the input and leave the simulation untouched;
- RSS (``/proc/self/status``) over the campaign's environment steps, after a garbage
  collection and glibc's ``malloc_trim`` (memory the allocator keeps after ``free``
  is not a leak; the raw RSS is reported beside it), with every policy built before
  the campaign (``--warm-cache``); open file descriptors and live renderers across
  the env creations.

    python -m benchmarks.soak --quick                  # under a minute
    taskset -c 1 python -m benchmarks.soak --out results/soak   # <= 40 minutes
    python -m benchmarks.soak --replay '{"env_id": ...}'       # one scenario of a report

Writes ``soak.json`` into ``--out``; exits 1 when a goal is missed. The adversarial
users and the random actions are in ``benchmarks.soak_users``, the summary and the
printed report in ``benchmarks.soak_report``.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
import traceback
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

import jaco_env
from benchmarks import _args
from benchmarks.soak_probes import PROBE_STEP, probe_kind, run_probe
from benchmarks.soak_report import print_report, summarise
from benchmarks.soak_resources import creations, memory_sample
from benchmarks.soak_users import ADVERSARIES, RandomActions
from jaco_env.users import COMMAND_LAYOUT
from policies import registry as reaching_policies
from policies.assist.drawer import DrawerExpert
from policies.assist.drinking import DrinkExpert
from policies.assist.grasping import PickUpExpert
from policies.assist.placing import PlaceExpert
from policies.nmpc_expert import NMPCConfig, NMPCExpert
from policies.registry import POLICIES, learned_spec
from policies.teleop import TeleopPolicy

#: Control periods drawn (s): multiples of the 5 ms physics step, 10 to 100 Hz.
CONTROL_DTS_S = (0.01, 0.02, 0.025, 0.05, 0.1)
#: EE speed limit of the envs (m/s) and the tolerance over it that counts as a violation.
EE_SPEED_LIMIT_MPS = 0.4
SPEED_TOLERANCE = 0.02


@dataclass(frozen=True)
class Args:
    """Command-line arguments of the soak."""

    #: Least value of each numeric option (checked by ``_args.parse_args``).
    MINIMUMS: ClassVar[dict[str, float]] = {
        "episodes": 1,
        "minutes": 0.0,
        "min_steps": 1,
        "max_steps": 1,
        "batch": 1,
        "repeat_every": 1,
        "env_creations": 0,
        "creation_minutes": 0.0,
    }

    quick: bool = False
    """Short soak for the test suite (120 episodes of <= 30 steps, 50 env creations)."""
    episodes: int = 10_000
    """Episodes of the campaign (fewer if --minutes runs out)."""
    minutes: float = 30.0
    """Wall-time bound of the campaign (min)."""
    min_steps: int = 20
    """Shortest step limit of an episode; each episode draws its limit uniformly
    between this and --max-steps."""
    max_steps: int = 200
    """Longest step limit of an episode."""
    batch: int = 20
    """Episodes per env instance (a new env, user and scenario per batch)."""
    repeat_every: int = 10
    """Every n-th episode of a batch is run again at the batch's end (same seed)."""
    warm_cache: bool = True
    """Build every policy of every (policy, control period, task) before the campaign
    (the memory figure's warm-up then holds them: the cache filling is not a leak)."""
    env_creations: int = 1000
    """rgb_array env creations (reset, render, close) of the descriptor check."""
    creation_minutes: float = 10.0
    """Wall-time bound of the creations (min)."""
    seed: int = 0
    """Seed of the scenarios."""
    out: str = "results/soak"
    """Output directory (soak.json)."""
    replay: str | None = None
    """Run one scenario (JSON, as in a report's examples) and print what it raises."""

    def resolved(self) -> Args:
        """The arguments with --quick applied."""
        if not self.quick:
            return self
        quick = {"episodes": 120, "minutes": 2.0, "min_steps": 10, "max_steps": 30, "batch": 6}
        quick |= {"repeat_every": 2, "env_creations": 50, "warm_cache": False}
        return Args(**{**asdict(self), **quick})


# -- policies ------------------------------------------------------------------------------
@dataclass(frozen=True)
class SoakPolicy:
    """A policy of the soak: how to build it and where it runs."""

    name: str
    build: Callable[[float, gym.spaces.Box], Any]
    """(control period s, action space, the env's task name) -> a policy with SB3
    ``predict``."""
    envs: tuple[str, ...]
    """Environment ids it runs on."""
    nmpc: bool
    """NMPC-driven: its constraint violations count against the goal."""
    oracle: bool = False
    """Needs the true goal (``reveal_goal=True``)."""
    pickup_only: bool = False
    """Runs only on pick-up scenarios (``JacoPickUp-v0``, ``task="pickup"``)."""


def soak_policies() -> list[SoakPolicy]:
    """The benchmark's registry and learned checkpoint, ``TeleopPolicy`` and random
    actions on the joystick envs; the NMPC, the checkpoint and random actions on
    ``JacoReach-v0``; the SAC + HER checkpoint and random actions on
    ``JacoReachPosition-v0`` (its observation has no orientation for the NMPC's pose
    reference; the NMPC is soaked on the same scenes through ``JacoReach-v0``); the NMPC
    (reaching the grasp pose) and random actions on ``JacoPickUp-v0``; the NMPC pick-up
    expert on every pick-up scenario with a known goal; the NMPC (reaching the grasp
    pose), the NMPC place expert and random actions on ``JacoPlace-v0``; the NMPC drink
    expert and random actions on ``JacoDrink-v0``; the NMPC (reaching the handle), the
    NMPC drawer expert and random actions on ``JacoDrawer-v0``."""
    reach, position = ("JacoReach-v0",), ("JacoReachPosition-v0",)
    pickup = ("JacoPickUp-v0",)  # random actions and the NMPC reaching its grasp pose
    place = ("JacoPlace-v0",)  # the same, and the NMPC place expert
    drink = ("JacoDrink-v0",)  # random actions and the NMPC drink expert
    drawer = ("JacoDrawer-v0",)  # random actions, the NMPC reaching the handle, its expert
    joystick = tuple(e for e in jaco_env.ENV_IDS if e not in TASK_FREE_ENVS)
    learned = learned_spec("dagger_reach")
    out = [
        SoakPolicy(n, lambda dt, _, task, s=s: s.make(dt, task), joystick, True, s.oracle)
        for n, s in POLICIES.items()
    ]
    out += [
        SoakPolicy(
            "learned:dagger_reach", lambda dt, _, task: learned.build(dt), joystick, False, True
        ),
        SoakPolicy("teleop_dls", lambda dt, _, task: TeleopPolicy(), joystick, False),
        SoakPolicy("random", lambda dt, space, task: RandomActions(space), jaco_env.ENV_IDS, False),
        SoakPolicy(
            "nmpc_reach",
            lambda dt, _, task: NMPCExpert(NMPCConfig(control_dt_s=dt)),
            reach + pickup + place + drawer,
            True,
        ),
        SoakPolicy("learned_reach", lambda dt, _, task: _load("dagger_reach"), reach, False),
        SoakPolicy(
            "pickup_expert",
            lambda dt, _, task: PickUpExpert(dt),
            pickup + joystick,
            True,
            oracle=True,
            pickup_only=True,
        ),
        SoakPolicy("place_expert", lambda dt, _, task: PlaceExpert(dt), place, True, oracle=True),
        SoakPolicy("drink_expert", lambda dt, _, task: DrinkExpert(dt), drink, True, oracle=True),
        SoakPolicy(
            "drawer_expert", lambda dt, _, task: DrawerExpert(dt), drawer, True, oracle=True
        ),
        SoakPolicy(
            "learned_reach_position",
            lambda dt, _, task: _load("sac_her_reach_position"),
            position,
            False,
        ),
    ]
    return out


def _load(name: str):
    from policies.learning.learned import load_policy

    return load_policy(name)


def nmpc_experts(policy) -> list[NMPCExpert]:
    """The NMPCs a policy drives: itself, or those the benchmark finds in it."""
    return [policy] if isinstance(policy, NMPCExpert) else reaching_policies.nmpc_experts(policy)


# -- one episode -----------------------------------------------------------------------------
@dataclass
class Tally:
    """What the campaign saw, per policy."""

    episodes: Counter = field(default_factory=Counter)
    steps: Counter = field(default_factory=Counter)
    violation_steps: dict = field(default_factory=lambda: defaultdict(Counter))
    violation_episodes: dict = field(default_factory=lambda: defaultdict(Counter))
    homing_violation_steps: dict = field(default_factory=lambda: defaultdict(Counter))
    """policy -> violation steps taken on a joystick home request (joint-space homing)."""
    worst_speed: dict = field(default_factory=dict)
    """policy -> (speed m/s, scenario) of its fastest EE step."""
    nmpc_status: dict = field(default_factory=lambda: defaultdict(Counter))
    failures: dict = field(default_factory=lambda: defaultdict(Counter))
    """policy -> Counter of (qp_status, mode) of the ``solver_failed`` solves."""
    examples: dict = field(default_factory=dict)
    """(policy, anomaly) -> the first scenario that showed it."""
    exceptions: dict = field(default_factory=dict)
    nondeterministic: list = field(default_factory=list)
    probes: Counter = field(default_factory=Counter)
    """(probe kind, outcome) -> count of the bad-input probes (``benchmarks.soak_probes``)."""


def run_episode(env, policy, seed: int, max_steps: int, tally: Tally, scenario: dict) -> str:
    """One episode from ``seed``; counts its steps, violations and NMPC statuses into
    ``tally`` and returns the hash of its trajectory (observations and actions)."""
    name = scenario["policy"]
    digest, experts, start = hashlib.sha1(), nmpc_experts(policy), True
    for expert in experts:  # as the benchmark does: the env's (calibrated) camera
        expert.set_camera_position(env.unwrapped.camera_position_m)
    obs, info = env.reset(seed=seed)
    last = [e.last_record for e in experts]
    seen: set[str] = set()
    probe = probe_kind(seed, obs, name)
    for step in range(max_steps):
        if probe is not None and step == PROBE_STEP:
            outcome, detail = run_probe(probe, env, policy, obs)
            tally.probes[(probe, outcome)] += 1
            if outcome != "clear":
                tally.examples.setdefault(
                    (name, f"probe {probe} {outcome}"), {**scenario, "detail": detail}
                )
        cmd = obs.get("user_command")
        homing = cmd is not None and bool(cmd[COMMAND_LAYOUT["home_request"]][0] > 0.5)
        action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        start = False
        for i, e in enumerate(experts):
            if e.last_record is not last[i] and e.last_record is not None:
                last[i] = rec = e.last_record
                tally.nmpc_status[name][rec.status] += 1
                if rec.status == "solver_failed":
                    tally.failures[name][f"qp_status {rec.qp_status}, mode {rec.mode}"] += 1
                    tally.examples.setdefault((name, "solver_failed"), scenario)
        digest.update(np.ascontiguousarray(action, dtype=np.float32).tobytes())
        obs, _, terminated, truncated, info = env.step(action)
        for k in sorted(obs):
            digest.update(np.ascontiguousarray(obs[k]).tobytes())
        tally.steps[name] += 1
        speed = float(info["ee_speed_mps"])
        flags = {
            "ground": bool(info["violation_ground"]),
            "joint_limits": bool(info["violation_joint_limits"]),
            "speed": speed > EE_SPEED_LIMIT_MPS * (1.0 + SPEED_TOLERANCE),
        }
        for kind, hit in flags.items():
            if hit:
                tally.violation_steps[name][kind] += 1
                tally.homing_violation_steps[name][kind] += homing
                seen.add(kind)
                tally.examples.setdefault((name, kind), scenario)
        if speed > tally.worst_speed.get(name, (0.0,))[0]:
            tally.worst_speed[name] = (speed, scenario)
        if terminated or truncated:
            break
    tally.episodes[name] += 1
    for kind in seen:
        tally.violation_episodes[name][kind] += 1
    return digest.hexdigest()


def record_exception(tally: Tally, exc: BaseException, scenario: dict) -> None:
    """Group ``exc`` by type, first message line and innermost frame."""
    frame = traceback.extract_tb(exc.__traceback__)[-1]
    line = (str(exc).splitlines() or [""])[0][:160]
    key = f"{type(exc).__name__}: {line} @ {frame.filename}:{frame.lineno}"
    entry = tally.exceptions.setdefault(key, {"count": 0, "policies": Counter()})
    entry["count"] += 1
    entry["policies"][scenario["policy"]] += 1
    if entry["count"] == 1:
        entry["traceback"] = "".join(traceback.format_exception(exc))
        entry["scenario"] = scenario


# -- the campaign ------------------------------------------------------------------------------
def make_env(scenario: dict, **extra) -> gym.Env:
    """The env of a scenario (its user built from the adversary's name)."""
    kwargs = dict(scenario["env_kwargs"])
    if "user" in kwargs:
        kwargs["user"] = ADVERSARIES[kwargs["user"]]()
    return gym.make(scenario["env_id"], **kwargs, **extra)


#: The envs with objects and no user (``n_objects``); the others take a user, goals and
#: a task.
TASK_FREE_ENVS = (
    "JacoReach-v0",
    "JacoReachPosition-v0",
    "JacoPickUp-v0",
    "JacoPlace-v0",
    "JacoDrink-v0",
    "JacoDrawer-v0",
)
#: The most objects an env takes (5 by default; the drink's person takes two rows).
MAX_OBJECTS = {"JacoDrink-v0": 3, "JacoDrawer-v0": 0}
#: Share of the joystick-env batches that run the pick-up task.
PICKUP_SHARE = 0.3


def draw_batch(rng: np.random.Generator, policies: list[SoakPolicy]) -> tuple[dict, list]:
    """A random env scenario and the policies that can run on it."""
    env_id = str(rng.choice(jaco_env.ENV_IDS))
    kwargs: dict[str, Any] = {"control_dt": float(rng.choice(CONTROL_DTS_S))}
    n = int(rng.integers(1, 6))
    if env_id in TASK_FREE_ENVS and MAX_OBJECTS.get(env_id, 5) > 0:
        kwargs["n_objects"] = min(n, MAX_OBJECTS.get(env_id, 5))
    elif env_id in TASK_FREE_ENVS:
        pass  # no object in play
    else:
        kwargs.update(n_goals=n, user=str(rng.choice(list(ADVERSARIES))))
        if env_id == "JacoSharedAutonomy-v0":
            kwargs["reveal_goal"] = bool(rng.random() < 0.5)
        if rng.random() < PICKUP_SHARE:
            kwargs["task"] = "pickup"
    revealed = kwargs.get("reveal_goal", True)
    pickup = env_id == "JacoPickUp-v0" or kwargs.get("task") == "pickup"
    fits = [p for p in policies if _runs_on(p, env_id, pickup) and (revealed or not p.oracle)]
    return {"env_id": env_id, "env_kwargs": kwargs}, fits


def _runs_on(policy: SoakPolicy, env_id: str, pickup: bool) -> bool:
    """Whether ``policy`` runs on ``env_id`` with (or without) the pick-up task (a goal
    revealed, for the oracles)."""
    return env_id in policy.envs and (pickup or not policy.pickup_only)


def warm_policy_cache(policies: list[SoakPolicy], cache: dict) -> int:
    """Build every policy the campaign can draw: each (policy, control period, task)
    key of ``cache``, on one env per id and task for its action space. Returns the
    number of keys."""
    for env_id in jaco_env.ENV_IDS:
        for task in (None,) if env_id in TASK_FREE_ENVS else (None, "pickup"):
            env = gym.make(env_id, **({} if task is None else {"task": task}))
            name = env.unwrapped.task.name
            pickup = env_id == "JacoPickUp-v0" or task == "pickup"
            for dt in CONTROL_DTS_S:
                for p in policies:
                    key = (p.name, dt, name)
                    if _runs_on(p, env_id, pickup) and key not in cache:
                        cache[key] = p.build(dt, env.action_space, name)
            env.close()
    return len(cache)


def campaign(args: Args) -> tuple[Tally, list[tuple[int, float, float]], dict]:
    """Batches of episodes until ``args.episodes`` or ``args.minutes``; returns the tally,
    the (steps, RSS MiB, RSS in use MiB) samples after each batch and the run's figures."""
    rng = np.random.default_rng(args.seed)
    policies, cache = soak_policies(), {}
    t_warm = time.perf_counter()
    warmed = warm_policy_cache(policies, cache) if args.warm_cache else 0
    t_warm = time.perf_counter() - t_warm
    tally, memory, runs, reruns, t0 = Tally(), [], 0, 0, time.perf_counter()
    ran = dict.fromkeys((p.name for p in policies), 0)
    while runs < args.episodes and time.perf_counter() - t0 < 60.0 * args.minutes:
        base, fits = draw_batch(rng, policies)
        try:
            env = make_env(base)
        except Exception as exc:
            record_exception(tally, exc, {**base, "policy": "(env creation)"})
            continue
        repeats = []
        for j in range(min(args.batch, args.episodes - runs)):
            # The least-run policy that fits (ties drawn): every policy runs early on.
            fewest = min(ran[p.name] for p in fits)
            pool = [p for p in fits if ran[p.name] == fewest]
            spec = pool[int(rng.integers(len(pool)))]
            ran[spec.name] += 1
            seed, steps = (
                int(rng.integers(2**31)),
                int(rng.integers(args.min_steps, args.max_steps + 1)),
            )
            scenario = {**base, "policy": spec.name, "seed": seed, "max_steps": steps}
            task = env.unwrapped.task.name
            key = (spec.name, base["env_kwargs"]["control_dt"], task)
            try:
                if key not in cache:
                    cache[key] = spec.build(key[1], env.action_space, task)
                digest = run_episode(env, cache[key], seed, steps, tally, scenario)
                if j % args.repeat_every == 0:
                    repeats.append((scenario, digest))
            except Exception as exc:
                record_exception(tally, exc, scenario)
                cache.pop(key, None)  # a policy that raised may hold a broken state
            runs += 1
        for scenario, digest in repeats:  # the same seed again, after the others ran
            key = (scenario["policy"], base["env_kwargs"]["control_dt"], env.unwrapped.task.name)
            try:
                again = run_episode(
                    env, cache[key], scenario["seed"], scenario["max_steps"], Tally(), scenario
                )
            except Exception as exc:
                record_exception(tally, exc, {**scenario, "rerun": True})
                continue
            reruns += 1
            if again != digest:
                tally.nondeterministic.append(scenario)
        env.close()
        memory.append((sum(tally.steps.values()), *memory_sample()))
    wall = time.perf_counter() - t0
    figures = {
        "episodes": runs,
        "reruns": reruns,
        "steps": sum(tally.steps.values()),
        "wall_s": wall,
        "policies_prebuilt": warmed,
        "prebuild_s": t_warm,
    }
    return tally, memory, figures


def replay(scenario: dict) -> None:
    """Run one scenario of a report and print its outcome (or raise its exception).

    Raises:
        ValueError: a scenario that is not a JSON object with the report's keys, or
            names an unknown env id or policy.
    """
    keys = ("env_id", "env_kwargs", "policy", "seed", "max_steps")
    if not isinstance(scenario, dict) or any(k not in scenario for k in keys):
        got = sorted(scenario) if isinstance(scenario, dict) else type(scenario).__name__
        raise ValueError(f"--replay needs a scenario with the keys {list(keys)}, got {got}")
    policies = {p.name: p for p in soak_policies()}
    if scenario["policy"] not in policies:
        raise ValueError(
            f"--replay: unknown policy {scenario['policy']!r}; known: {sorted(policies)}"
        )
    if scenario["env_id"] not in gym.registry:
        raise ValueError(f"--replay: unknown env id {scenario['env_id']!r}")
    if "control_dt" not in scenario["env_kwargs"]:
        raise ValueError("--replay: the scenario's env_kwargs lack control_dt")
    spec = policies[scenario["policy"]]
    env = make_env(scenario)
    dt, task = scenario["env_kwargs"]["control_dt"], env.unwrapped.task.name
    policy = spec.build(dt, env.action_space, task)
    tally, name = Tally(), scenario["policy"]
    digest = run_episode(env, policy, scenario["seed"], scenario["max_steps"], tally, scenario)
    seen = {"violation_steps": tally.violation_steps[name], "nmpc_status": tally.nmpc_status[name]}
    print(json.dumps({"hash": digest, **seen, "max_ee_speed_mps": tally.worst_speed[name][0]}))


def main(argv: list[str] | None = None) -> dict:
    """Run the soak, print and write its report; returns the report document."""
    args = _args.parse_args(Args, argv).resolved()
    if args.replay:
        try:
            scenario = json.loads(args.replay)
        except json.JSONDecodeError as exc:
            raise SystemExit(f"--replay is not JSON: {exc}") from exc
        replay(scenario)
        return {}
    nmpc = {p.name for p in soak_policies() if p.nmpc}
    tally, memory, figures = campaign(args)
    doc = summarise(tally, memory, figures, creations(args), nmpc)
    doc["args"] = asdict(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "soak.json").write_text(json.dumps(doc, indent=1, default=str), encoding="utf-8")
    print_report(doc)
    return doc


if __name__ == "__main__":
    doc = main()
    sys.exit(1 if doc and False in doc["goals"].values() else 0)
