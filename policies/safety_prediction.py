"""Which constraints a proposal meets along its own prediction: the safety filter's
way to name them (``FilterRecord.active``) when its QP back end keeps no row states
(qpOASES), from one batched forward-kinematics pass over the horizon."""

from __future__ import annotations

import casadi as ca
import numpy as np

from jaco_env import kinematics as kin
from policies.nmpc.ocp import ARM_POINTS, P_LAYOUT, WHOLE_ARM_POINTS

#: The filter's constraint names, in the order a record lists them.
CONSTRAINTS = (
    "joint_speed",
    "joint_acceleration",
    "ee_speed",
    "ee_angular_speed",
    "ground",
    "joint_box",
    "occlusion",
    "obstacle",
)

_CHAIN_FUNCTIONS: dict[int, ca.Function] = {}


def _chain(thetas: np.ndarray, qdot: np.ndarray):
    """Origins of DH frames 0..6 (``kinematics.frame_chain``) for a batch of joint
    vectors (K, 6), the EE twist ``J(theta) qdot`` (``kinematics.jacobian``) and the EE
    rotation at each: (K, 7, 3), (K, 6) and (K, 3, 3), from one call of a CasADi
    function of those mapped over the batch (about 5 times faster than the numpy forms
    on 6 rows)."""
    th = np.asarray(thetas, dtype=float)
    k = th.shape[0]
    fn = _CHAIN_FUNCTIONS.get(k)
    if fn is None:
        theta, u = ca.SX.sym("theta", 6), ca.SX.sym("qdot", 6)
        frames = kin.frame_chain(theta)
        origins = ca.horzcat(*[f[0:3, 3] for f in frames])
        twist = ca.mtimes(kin.jacobian(theta), u)
        rot = ca.vec(frames[-1][0:3, 0:3].T)  # row-major
        out = ca.vertcat(ca.vec(origins), twist, rot)
        fn = _CHAIN_FUNCTIONS[k] = ca.Function("dh_chain", [theta, u], [out]).map(k)
    out = np.asarray(fn(th.T, np.asarray(qdot, dtype=float))).T  # (K, 36)
    return out[:, :21].reshape(k, 7, 3), out[:, 21:27], out[:, 27:].reshape(k, 3, 3)


def _arm_points(frames: np.ndarray, ee: np.ndarray, name: str, rot: np.ndarray) -> np.ndarray:
    """:func:`policies.nmpc.ocp.arm_point` over a batch: ``frames`` (K, 6, 3) are
    frames 1..6, ``ee`` (K, 3), ``rot`` the EE rotations (K, 3, 3)."""
    pt = ARM_POINTS[name]
    pa = ee if pt.a == 6 else frames[:, pt.a - 1]
    pb = ee if pt.b == 6 else frames[:, pt.b - 1]
    p = pa if pt.t == 0.0 else (1.0 - pt.t) * pa + pt.t * pb
    return p if pt.offset is None else p + rot @ np.asarray(pt.offset, dtype=float)


def active_along_prediction(expert, proposed, qpos, tol: float) -> tuple[str, ...]:
    """The constraints (``policies.safety.CONSTRAINTS``) the proposal breaks or comes
    within ``tol`` (m, rad) of, at its EE speeds now and along its prediction held
    over the horizon: one batched forward-kinematics pass (:func:`_chain`). The
    filter's naming with a QP back end that keeps no row states (qpOASES)."""
    cfg = expert.config
    spec = expert.spec
    out = []
    steps = np.arange(cfg.horizon + 1, dtype=float)[:, None]
    origins, twists, rots = _chain(qpos + steps * cfg.ts_s * proposed, proposed)
    v, w = twists[0, :3], twists[0, 3:]  # the proposal's EE twist now
    f = cfg.speed_filter_margin
    if cfg.ee_speed_bound and np.linalg.norm(v) > f * cfg.ee_speed_max_mps:
        out.append("ee_speed")
    if cfg.ee_angular_speed_bound and np.linalg.norm(w) > f * cfg.ee_angular_speed_max_radps:
        out.append("ee_angular_speed")
    frames, ee = origins[1:, 1:], origins[1:, 6]  # frames 1..6 over k = 1..H
    q = qpos + steps[1:] * cfg.ts_s * proposed
    hit = set()
    if spec.ee_height_min_m is not None and np.any(ee[:, 2] < spec.ee_height_min_m + tol):
        hit.add("ground")
    if spec.joint_low is not None and (
        np.any(q < np.array(spec.joint_low) + tol) or np.any(q > np.array(spec.joint_high) - tol)
    ):
        hit.add("joint_box")
    params = expert.parameters
    cam, target = params[P_LAYOUT["camera"]], params[P_LAYOUT["p_obj"]]
    if spec.occlusion_radius_m is not None and spec.occlusion_frames:
        alpha = target - cam
        beta = frames[:, [i - 1 for i in spec.occlusion_frames]] - cam  # (H, F, 3)
        d2 = alpha @ alpha - (beta @ alpha) ** 2 / np.einsum("hfk,hfk->hf", beta, beta)
        if np.any(d2 < (spec.occlusion_radius_m + tol) ** 2):
            hit.add("occlusion")
    rows = expert.obstacles[: spec.obstacles]
    whole_slot = np.arange(spec.obstacles) >= spec.obstacles - spec.whole_arm_slots
    live = rows[:, 4] > 0.0
    rows, whole_slot = rows[live], whole_slot[live]
    if rows.size and spec.arm_points:
        fingers_open = params[P_LAYOUT["fingers_open"].start] > 0.0
        names = [n for n in spec.arm_points if fingers_open or ARM_POINTS[n].offset is None]
        pts = np.stack([_arm_points(frames, ee, n, rots[1:]) for n in names], axis=1)
        r_pt = np.array([ARM_POINTS[n][3] for n in names])
        is_hand = np.array([ARM_POINTS[n][4] for n in names])
        x, y, z_lo, z_hi, radius, hand = (rows[:, i] for i in range(6))
        z = pts[..., 2:3]
        dz = np.maximum(np.maximum(z_lo - z, z - z_hi), 0.0)  # (H, P, M)
        d2 = (pts[..., 0:1] - x) ** 2 + (pts[..., 1:2] - y) ** 2 + dz**2
        inside = d2 < (radius + r_pt[:, None] + tol) ** 2
        counts = ~(is_hand[:, None] & (hand == 0.0)[None, :])  # hand points: flagged rows
        whole = np.array([n in WHOLE_ARM_POINTS for n in names])
        counts &= ~(whole[:, None] & ~whole_slot[None, :])  # the whole arm: a person's slots
        if np.any(inside & counts):
            hit.add("obstacle")
    out += [c for c in CONSTRAINTS if c in hit]
    return tuple(out)


__all__ = ["CONSTRAINTS", "active_along_prediction"]
