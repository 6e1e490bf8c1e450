"""Bad-input probes of the soak's adversarial mix: in some episodes, one malformed
input at one step (a NaN or wrongly shaped action, a NaN robot state or candidate list
handed to the policy, a NaN joint state written to the robot). Each must raise a clear
error (``ValueError``, ``TypeError`` or ``KeyError`` whose message names the input)
and leave the simulation as it was; anything else is a finding (``silent``: accepted;
``unclear``: another error, or one that does not name it; ``corrupted``: the state
changed)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: One episode in this many carries a probe (chosen by its seed, so a rerun of the
#: episode carries the same one).
PROBE_EVERY = 4
#: The step of the episode at which it comes.
PROBE_STEP = 3
CLEAR_ERRORS = (ValueError, TypeError, KeyError)


def _nan(obs: dict, key: str) -> dict:
    out = dict(obs)
    out[key] = np.full(np.shape(obs[key]), np.nan)
    return out


#: kind -> (what it feeds, the word its error must name, applies(obs, policy name)).
PROBES: dict[str, tuple[Callable, str, Callable]] = {
    "nan_action": (lambda env, pol, obs: env.step(np.full(7, np.nan)), "action",
                   lambda obs, name: True),
    "short_action": (lambda env, pol, obs: env.step(np.zeros(3)), "action",
                     lambda obs, name: True),
    "nan_state_to_policy": (lambda env, pol, obs: pol.predict(_nan(obs, "observation")),
                            "observation", lambda obs, name: name != "random"),
    "nan_candidates_to_policy": (
        lambda env, pol, obs: pol.predict(_nan(obs, "candidate_goals")),
        "candidate_goals",
        # where the goal is hidden: a policy that sees the true goal may ignore them
        lambda obs, name: "candidate_goals" in obs
        and "desired_goal" not in obs
        and name not in ("random", "teleop_dls"),
    ),
    "nan_joint_state": (
        lambda env, pol, obs: env.unwrapped.robot.set_state(np.full(6, np.nan)),
        "qpos",
        lambda obs, name: True,
    ),
}  # fmt: skip


def probe_kind(seed: int, obs: dict, name: str) -> str | None:
    """The probe of an episode (None: none), from its seed."""
    if seed % PROBE_EVERY:
        return None
    kinds = [k for k, (_, _, applies) in PROBES.items() if applies(obs, name)]
    return kinds[(seed // PROBE_EVERY) % len(kinds)] if kinds else None


def _state(env) -> tuple[np.ndarray, ...]:
    d = env.unwrapped.data
    return d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), np.array([d.time])


def run_probe(kind: str, env, policy, obs: dict) -> tuple[str, str]:
    """Feed probe ``kind``; returns ``(outcome, detail)``: ``clear``, ``silent``,
    ``unclear`` or ``corrupted``."""
    feed, word, _ = PROBES[kind]
    before = _state(env)
    try:
        feed(env, policy, obs)
        outcome, detail = "silent", "accepted"
    except CLEAR_ERRORS as exc:
        text = str(exc)
        named = word in text
        outcome = "clear" if named else "unclear"
        detail = f"{type(exc).__name__}: {text.splitlines()[0][:120] if text else ''}"
    except Exception as exc:
        outcome, detail = "unclear", f"{type(exc).__name__}: {str(exc)[:120]}"
    after = _state(env)
    if outcome != "silent" and not all(
        np.array_equal(a, b) for a, b in zip(before, after, strict=True)
    ):
        outcome = "corrupted"
    return outcome, detail


__all__ = ["CLEAR_ERRORS", "PROBES", "PROBE_EVERY", "PROBE_STEP", "probe_kind", "run_probe"]
