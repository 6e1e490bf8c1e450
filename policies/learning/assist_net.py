"""A learned assistance: an MLP from the arbitration's view to the twist the robot adds
to the user's, which the NMPC then tracks with every constraint (hidden goal).

The network sees what the hindsight rule sees and nothing more (no true goal): the
goal predictor's belief, each candidate's position and rotation error to its approach
target (raw and ``tanh``-squashed) and its distance, the user's twist, whether the
stick is idle, the belief margin and the joystick mode; the candidates come in
decreasing belief, so the first block is the most likely goal. Its output is the
assistance twist ``a`` (6,), at most :data:`OUTPUT_SCALE` per axis. The step then
follows :class:`policies.assist.arbitration.HindsightAssist`: the NMPC tracks
``u_h + a``, clipped at the NMPC's EE limits (:data:`SPEED_SCALE` times the stick's
full scale), from the hold pose with the line of sight to the predicted goal, so the
joint, speed, ground, occlusion and obstacle constraints are the NMPC's, whatever the
network says. The output space is an operational-space command, as robosuite's OSC
controllers give their policies: the network learns *what* to add, not the arm's
inverse kinematics.

:class:`LearnedAssist` is the arbitration rule; :class:`AssistNet` the network with its
normaliser and its checkpoint format (``jaco-assist-net-v1``: a ``torch.save`` dict
read back with ``weights_only=True``, so loading runs no code);
:func:`load_assist_policy` the shared-autonomy policy of a checkpoint. The DAgger
recipe that trains it from the hindsight rule's labels is
``benchmarks/train_assist_net.py``.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from jaco_env.kinematics import rotation_errors
from jaco_env.users.joystick import Mode
from jaco_env.users.models import clip_norm
from policies.assist.arbitration import (
    TRACK_WEIGHTS,
    TWIST_SCALE,
    Arbitration,
    ArbitrationContext,
    ArbitrationStep,
    HindsightAssist,
    track_twist,
)
from policies.assist.intent import belief_margin
from policies.core.observation import ParsedObservation
from policies.core.references import ApproachConfig, approach_targets
from policies.learning.dagger import TrainConfig, regress
from policies.learning.file_format import check_archive, read_checked
from policies.learning.mlp import build_mlp

#: Checkpoint format of :class:`AssistNet`.
ASSIST_FORMAT = "jaco-assist-net-v1"
#: Features per candidate (:func:`assist_features`).
PER_GOAL = 16
#: Features that are not per candidate: user twist 6, idle stick, belief margin, mode 3.
GLOBAL_FEATURES = 11
#: Squashing scales of the fine features: position (m), rotation (rad).
FINE_SCALES = (0.02, 0.05)
#: The reference is clipped at this multiple of the stick's full scale per block: the
#: NMPC's EE limits (0.4 m/s, 0.8 rad/s), the hindsight rule's ``speed_scale``.
SPEED_SCALE = 2.0
#: Largest assistance per axis, in multiples of :data:`TWIST_SCALE`: the hindsight
#: rule's clipped reference (<= 2) minus a full-deflection user (<= 1).
OUTPUT_SCALE = 3.0
_KEYS = ("format", "state_dict", "n_goals", "hidden_sizes", "feature_mean", "feature_std", "meta")
_MIN_STD = 1e-6


def assist_features(
    obs: ParsedObservation, belief, approach: ApproachConfig, n_goals: int
) -> np.ndarray:
    """The network's input (``n_goals * PER_GOAL + GLOBAL_FEATURES``,).

    Per candidate, in decreasing belief (the ``n_goals`` likeliest; zeros where there
    are fewer): its belief, position error to its approach target (3), its norm, its
    ``tanh(e / 0.02 m)`` (3), rotation error (3), its norm, its ``tanh(e / 0.05 rad)``
    (3) and the distance to the goal itself. Then the user's twist over the stick's
    full scale (6), 1 if the stick is idle, the belief margin ``p1 - p2`` and the
    joystick mode (one-hot, 3).
    """
    b = np.asarray(belief, dtype=np.float64)
    goals = np.asarray(obs.goals, dtype=np.float64)
    order = np.argsort(-b, kind="stable")[:n_goals]
    tgt = approach_targets(obs.ee_pos, obs.ee_quat, goals, approach)
    dp = tgt[:, :3] - obs.ee_pos
    dr = rotation_errors(tgt[:, 3:7], obs.ee_quat)
    per = np.concatenate(
        [
            b[:, None],
            dp,
            np.linalg.norm(dp, axis=1, keepdims=True),
            np.tanh(dp / FINE_SCALES[0]),
            dr,
            np.linalg.norm(dr, axis=1, keepdims=True),
            np.tanh(dr / FINE_SCALES[1]),
            np.linalg.norm(goals[:, :3] - obs.ee_pos, axis=1, keepdims=True),
        ],
        axis=1,
    )
    blocks = np.zeros((n_goals, PER_GOAL))
    blocks[: order.size] = per[order]
    margin = belief_margin(b)
    mode = np.zeros(3)
    mode[int(obs.mode) - int(Mode.POSITION)] = 1.0
    idle = 0.0 if np.any(obs.twist) else 1.0
    return np.concatenate([blocks.ravel(), obs.twist / TWIST_SCALE, [idle, margin], mode])


class AssistNet:
    """The assistance network: standardised :func:`assist_features` -> ``tanh`` MLP ->
    assistance twist (6,), ``OUTPUT_SCALE * TWIST_SCALE`` times the output.

    Args:
        n_goals: candidates it sees (the likeliest ones).
        hidden_sizes: widths of the ReLU hidden layers.
        meta: provenance stored in the checkpoint and its sidecar.
    """

    def __init__(
        self, n_goals: int = 3, hidden_sizes=(256, 256), meta: dict[str, Any] | None = None
    ):
        if not (isinstance(n_goals, int) and n_goals >= 1):
            raise ValueError(f"n_goals must be an int >= 1, got {n_goals!r}")
        self.n_goals = n_goals
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        self.n_features = n_goals * PER_GOAL + GLOBAL_FEATURES
        self.net = build_mlp(self.n_features, 6, self.hidden_sizes, "relu")
        self.feature_mean = np.zeros(self.n_features)
        self.feature_std = np.ones(self.n_features)
        self.meta = dict(meta or {})
        self.sync()

    @property
    def output_scale(self) -> np.ndarray:
        """Largest assistance per axis (6,), [m/s; rad/s]."""
        return OUTPUT_SCALE * TWIST_SCALE

    def fit_normaliser(self, features: np.ndarray) -> None:
        """Mean and standard deviation of a batch of features (N, F)."""
        self.feature_mean = features.mean(axis=0)
        self.feature_std = np.maximum(features.std(axis=0), _MIN_STD)

    def _normalised(self, features: np.ndarray) -> np.ndarray:
        return (np.asarray(features, dtype=np.float64) - self.feature_mean) / self.feature_std

    def sync(self) -> None:
        """Copy the torch weights to the numpy inference path (after training)."""
        self._layers = [
            (m.weight.detach().numpy().T.astype(np.float32), m.bias.detach().numpy().copy())
            for m in self.net
            if isinstance(m, nn.Linear)
        ]

    def assist(self, features: np.ndarray) -> np.ndarray:
        """The assistance twist (6,) or (N, 6) of :func:`assist_features` (numpy path)."""
        x = self._normalised(features).astype(np.float32)
        last = len(self._layers) - 1
        for i, (w, b) in enumerate(self._layers):
            x = x @ w + b
            x = np.maximum(x, 0.0) if i < last else np.tanh(x)
        return x.astype(np.float64) * self.output_scale

    def fit(
        self,
        features: np.ndarray,
        labels: np.ndarray,
        epochs: int,
        batch_size: int = 256,
        learning_rate: float = 1e-3,
        lr_final_fraction: float = 0.1,
        seed: int = 0,
    ) -> list[float]:
        """Regress ``labels`` (N, 6, twists) from ``features`` (N, F), warm-starting
        from the current weights (MSE in units of :attr:`output_scale`, cosine-decayed
        Adam: :func:`policies.learning.dagger.regress`). Returns the mean loss of each
        epoch."""
        x = torch.as_tensor(self._normalised(features), dtype=torch.float32)
        unit = np.clip(np.asarray(labels) / self.output_scale, -1.0, 1.0)
        y = torch.as_tensor(unit, dtype=torch.float32)
        config = TrainConfig(
            epochs=epochs,
            batch_size=batch_size,
            learning_rate=learning_rate,
            lr_final_fraction=lr_final_fraction,
            seed=seed,
        )
        losses = regress(self.net, x, y, config)
        self.sync()
        return losses

    def state(self) -> dict[str, Any]:
        """Everything a worker needs to rebuild the network (plain arrays)."""
        return {
            "n_goals": self.n_goals,
            "hidden_sizes": list(self.hidden_sizes),
            "state_dict": {k: v.detach().clone() for k, v in self.net.state_dict().items()},
            "feature_mean": self.feature_mean.copy(),
            "feature_std": self.feature_std.copy(),
        }

    @classmethod
    def from_state(cls, state: dict[str, Any], meta: dict[str, Any] | None = None) -> AssistNet:
        """The network of :meth:`state` (or of a checkpoint's entries)."""
        net = cls(int(state["n_goals"]), tuple(state["hidden_sizes"]), meta)
        net.net.load_state_dict(state["state_dict"])
        net.feature_mean = np.asarray(state["feature_mean"], dtype=np.float64)
        net.feature_std = np.asarray(state["feature_std"], dtype=np.float64)
        net.sync()
        return net

    def save(self, path: str | Path) -> Path:
        """Write the checkpoint (``.pt``) and its sidecar (``.json``, the meta)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        state = self.state()
        state["feature_mean"] = torch.as_tensor(state["feature_mean"])
        state["feature_std"] = torch.as_tensor(state["feature_std"])
        torch.save({"format": ASSIST_FORMAT, **state, "meta": self.meta}, path)
        sidecar = {"format": ASSIST_FORMAT, **self.meta}
        path.with_suffix(".json").write_text(json.dumps(sidecar, indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> AssistNet:
        """Read a checkpoint of :meth:`save` (``weights_only``: nothing is unpickled).

        Raises:
            ValueError: not such a checkpoint, or weights that do not fit (the message
                names the file).
        """
        ckpt = read_assist_checkpoint(path)
        try:
            state = {**ckpt, "feature_mean": ckpt["feature_mean"].numpy()}
            state["feature_std"] = ckpt["feature_std"].numpy()
            return cls.from_state(state, ckpt["meta"])
        except (RuntimeError, ValueError, TypeError, AttributeError) as exc:
            raise ValueError(f"{path}: the weights do not fit the network ({exc})") from exc


def read_assist_checkpoint(path: str | Path) -> dict[str, Any]:
    """The entries of an :class:`AssistNet` checkpoint, or a ``ValueError`` naming the
    file and what is wrong."""
    if zipfile.is_zipfile(path):
        check_archive(path)

    def read(p: Path) -> Any:
        return torch.load(p, map_location="cpu", weights_only=True)

    def problem(exc: Exception) -> str:
        return f"torch cannot read it ({type(exc).__name__}: {exc})"

    return read_checked(path, "checkpoint", ASSIST_FORMAT, _KEYS, read, problem)


def is_assist_checkpoint(path: str | Path) -> bool:
    """Whether ``path`` is a readable ``jaco-assist-net-v1`` checkpoint."""
    try:
        read_assist_checkpoint(path)
    except ValueError:
        return False
    return True


def clip_reference(ref: np.ndarray, speed_scale: float = SPEED_SCALE) -> np.ndarray:
    """``ref`` (6,) with its linear and angular blocks clipped at ``speed_scale`` times
    the stick's full scale (a new array)."""
    out = np.array(ref, dtype=np.float64)
    out[:3] = clip_norm(out[:3], speed_scale * TWIST_SCALE[0])
    out[3:] = clip_norm(out[3:], speed_scale * TWIST_SCALE[3])
    return out


class LearnedAssist(Arbitration):
    """Arbitration by an :class:`AssistNet`: the NMPC tracks the user's twist plus the
    network's assistance, clipped at the EE limits (:func:`clip_reference`), as
    :class:`HindsightAssist` tracks its own; the recorded alpha is the user's share of
    the reference (:meth:`HindsightAssist.user_share`)."""

    name = "learned_assist"

    def __init__(self, net: AssistNet, track_weights=TRACK_WEIGHTS):
        self.net = net
        self.track_weights = track_weights

    def features(self, context: ArbitrationContext) -> np.ndarray:
        """This step's :func:`assist_features`."""
        return assist_features(
            context.obs, context.belief, context.robot.approach, self.net.n_goals
        )

    def assistance(self, context: ArbitrationContext) -> np.ndarray:
        """The network's assistance twist (6,) of this step."""
        return self.net.assist(self.features(context))

    def step(self, context: ArbitrationContext) -> ArbitrationStep:
        assist = self.assistance(context)
        ref = clip_reference(context.obs.twist + assist)
        alpha = HindsightAssist.user_share(context.obs.twist, assist)
        return track_twist(context, ref, self.track_weights, alpha)


class LabellingAssist(Arbitration):
    """DAgger's rollout rule (Ross et al. 2011): every step is labelled with the
    expert's assistance, its clipped reference minus the user's twist (what
    :class:`LearnedAssist` must output to track the same reference), and acts with the
    expert's reference with probability ``beta``, else with the learner's (the expert's
    always without a learner). ``noise`` adds DART noise (Laskey et al. 2017) to the
    executed reference, a normal draw of that fraction of the stick's full scale per
    axis; the labels stay clean.

    Attributes:
        features, labels: one entry per step since the rule was built.
    """

    name = "labelling_assist"

    def __init__(
        self,
        expert: HindsightAssist,
        learner: LearnedAssist | None,
        beta: float,
        rng: np.random.Generator,
        n_goals: int,
        noise: float = 0.0,
    ):
        self.expert, self.learner, self.beta = expert, learner, float(beta)
        self.rng, self.n_goals, self.noise = rng, int(n_goals), float(noise)
        self.features: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []

    def step(self, context: ArbitrationContext) -> ArbitrationStep:
        obs = context.obs
        ref, assist = self.expert.reference(context)
        self.features.append(
            assist_features(obs, context.belief, context.robot.approach, self.n_goals)
        )
        self.labels.append(ref - obs.twist)
        if self.learner is not None and self.rng.random() >= self.beta:
            assist = self.learner.net.assist(self.features[-1])
            ref = clip_reference(obs.twist + assist)
        if self.noise > 0:
            ref = clip_reference(ref + self.noise * TWIST_SCALE * self.rng.standard_normal(6))
        alpha = HindsightAssist.user_share(obs.twist, assist)
        return track_twist(context, ref, self.expert.track_weights, alpha)


def load_assist_policy(path: str | Path):
    """The shared-autonomy policy of an :class:`AssistNet` checkpoint: its rule, an NMPC
    for the control period and a goal predictor at the beta it was trained with (both
    in the checkpoint's meta), the reach task. ``policy.meta`` is the checkpoint's."""
    from policies.blending import GoalPredictor, PredictorConfig, SharedAutonomyPolicy
    from policies.nmpc import nmpc_expert

    net = AssistNet.load(path)
    dt = float(net.meta.get("control_dt_s", 0.05))
    beta = net.meta.get("rationality_per_s")
    predictor = GoalPredictor(
        PredictorConfig() if beta is None else PredictorConfig(rationality_per_s=float(beta))
    )
    policy = SharedAutonomyPolicy(nmpc_expert(dt), LearnedAssist(net), predictor, dt_s=dt)
    policy.meta = net.meta
    return policy


__all__ = [
    "ASSIST_FORMAT",
    "AssistNet",
    "LabellingAssist",
    "LearnedAssist",
    "assist_features",
    "clip_reference",
    "is_assist_checkpoint",
    "load_assist_policy",
    "read_assist_checkpoint",
]
