"""Kinematics of the Kinova Jaco v2 (j2n6s300) from the thesis DH table.

Every function here is written once and works on numpy arrays and on CasADi
symbols (``SX``/``MX``/``DM``): the backend is picked from the argument's type, so
the NMPC builds its symbolic model from exactly the code the tests check against
MuJoCo.

Conventions: angles in rad, lengths in m, quaternions ``(w, x, y, z)``, the base
frame is the DH base frame (= MuJoCo world), the Jacobian has rows ``[v; w]``.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import casadi as ca
import mujoco
import numpy as np

# Thesis DH parameters (Kinova user guide, appendix A of the thesis).
D1, D2, D3, D4, D5, D6 = 0.2755, 0.4100, 0.2073, 0.0743, 0.0743, 0.1687
E2 = 0.0098
AA = math.pi / 6.0
_K = math.sin(AA) / math.sin(2.0 * AA)
DH_ALPHA = (math.pi / 2, math.pi, math.pi / 2, 2 * AA, 2 * AA, math.pi)
DH_A = (0.0, D2, 0.0, 0.0, 0.0, 0.0)
DH_D = (D1, 0.0, -E2, -(D3 + _K * D4), -_K * (D4 + D5), -(_K * D5 + D6))
# q_i = sign_i * theta_i + offset_i  (the arm's joint angles to DH angles).
DH_SIGN = (-1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
DH_OFFSET = (0.0, -math.pi / 2, math.pi / 2, 0.0, -math.pi, math.pi / 2)

#: Default threshold angle of the intuitive frame (eq. 4.2), rad.
EE2_MIN_ANGLE_RAD = math.radians(5.0)

#: Joint boxes the thesis NMPC imposes (section 4.5.1), rad. The NMPC's soft boxes
#: and the environments' IK-checked goal sampling both use them.
THESIS_JOINT_LOW_RAD = (3.14, 2.50, 0.33, -6.28, -6.28, -6.28)
THESIS_JOINT_HIGH_RAD = (6.28, 5.46, 5.95, 6.28, 6.28, 6.28)


def _is_symbolic(*args) -> bool:
    return any(isinstance(a, (ca.SX, ca.MX, ca.DM)) for a in args)


_NP = SimpleNamespace(
    sin=np.sin,
    cos=np.cos,
    sqrt=np.sqrt,
    matmul=lambda a, b: a @ b,
    cross=lambda a, b: np.cross(a, b),
    dot=lambda a, b: float(np.dot(a, b)),
    hcat=lambda cols: np.stack(cols, axis=1),
    vcat=lambda parts: np.concatenate([np.reshape(p, -1) for p in parts]),
    mat=lambda rows: np.array(rows, dtype=float),
    where=lambda c, a, b: np.where(c, a, b),
    vec=lambda v: np.asarray(v, dtype=float).reshape(-1),
)
_CA = SimpleNamespace(
    sin=ca.sin,
    cos=ca.cos,
    sqrt=ca.sqrt,
    matmul=ca.mtimes,
    cross=lambda a, b: ca.cross(a, b),
    dot=lambda a, b: ca.dot(a, b),
    hcat=lambda cols: ca.horzcat(*cols),
    vcat=lambda parts: ca.vertcat(*parts),
    mat=lambda rows: ca.vertcat(*[ca.horzcat(*r) for r in rows]),
    where=lambda c, a, b: ca.if_else(c, a, b),
    vec=lambda v: v if isinstance(v, (ca.SX, ca.MX, ca.DM)) else ca.DM(v),
)


def _backend(*args):
    return _CA if _is_symbolic(*args) else _NP


def _dh_transform(bk, q, d, a, alpha):
    """T = Rz(q) Tz(d) Tx(a) Rx(alpha) as a 4x4 matrix."""
    cq, sq = bk.cos(q), bk.sin(q)
    cal, sal = math.cos(alpha), math.sin(alpha)
    return bk.mat(
        [
            [cq, -sq * cal, sq * sal, a * cq],
            [sq, cq * cal, -cq * sal, a * sq],
            [0.0, sal, cal, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def _theta_entry(theta, i):
    return theta[i]


def frame_chain(theta):
    """Base-frame homogeneous transforms of DH frames 0..6 (frame 6 = tool).

    Args:
        theta: joint angles (6,), numpy or CasADi.

    Returns:
        List of seven 4x4 transforms ``T_0^i``; ``T_0^0`` is the identity.
    """
    bk = _backend(theta)
    if bk is _NP:
        theta = np.asarray(theta, dtype=float).reshape(-1)
        if theta.shape != (6,):
            raise ValueError(f"theta must have shape (6,), got {theta.shape}")
    frames = [np.eye(4) if bk is _NP else ca.DM.eye(4)]
    for i in range(6):
        q = DH_SIGN[i] * _theta_entry(theta, i) + DH_OFFSET[i]
        frames.append(bk.matmul(frames[-1], _dh_transform(bk, q, DH_D[i], DH_A[i], DH_ALPHA[i])))
    return frames


def forward_kinematics(theta):
    """Tool (end-effector) pose from joint angles.

    Returns:
        ``(position (3,), rotation matrix (3, 3))`` in the base frame.
    """
    t = frame_chain(theta)[-1]
    return t[0:3, 3], t[0:3, 0:3]


def joint_positions(theta):
    """Base-frame origins of DH frames 1..6 as a list of (3,) vectors.

    Frame ``i`` sits on the axis of joint ``i + 1``; the occlusion constraint uses
    the origins of frames 3 and 5 (the elbow and the wrist).
    """
    return [t[0:3, 3] for t in frame_chain(theta)[1:]]


def jacobian(theta):
    """Geometric Jacobian (6, 6) with rows ``[v; w]`` in the base frame.

    Column ``i`` is ``s_i [z_{i-1} x (p - o_{i-1}); z_{i-1}]`` where ``s_i`` is
    dq_i/dtheta_i (-1 for joint 1, whose DH angle is ``-theta_1``).
    """
    frames = frame_chain(theta)
    bk = _backend(theta)
    p = frames[-1][0:3, 3]
    cols = []
    for i in range(6):
        z = frames[i][0:3, 2]
        o = frames[i][0:3, 3]
        s = DH_SIGN[i]
        cols.append(bk.vcat([s * bk.cross(z, p - o), s * z]))
    return bk.hcat(cols)


def quat_error(q_ref, q):
    """Thesis quaternion error (eq. 3.4) of ``q`` against the reference ``q_ref``.

    ``dq = w1 v2 - w2 v1 - v1 x v2`` with ``q_ref = (w1, v1)`` and ``q = (w2, v2)``;
    ``dq = 0`` exactly when the two frames coincide (for unit quaternions of the
    same hemisphere; ``q`` and ``-q`` give opposite signs, see ``quat_angle``).
    """
    bk = _backend(q_ref, q)
    q_ref, q = bk.vec(q_ref), bk.vec(q)
    w1, v1 = q_ref[0], q_ref[1:4]
    w2, v2 = q[0], q[1:4]
    return w1 * v2 - w2 * v1 - bk.cross(v1, v2)


def quat_mul(a, b):
    """Hamilton product ``a b`` of quaternions (w, x, y, z).

    Numpy in, numpy (4,) out; CasADi symbols (or sequences mixing numbers and symbols)
    in, a CasADi column (4,) out.
    """
    w1, x1, y1, z1 = (a[i] for i in range(4))
    w2, x2, y2, z2 = (b[i] for i in range(4))
    parts = [
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ]
    if _is_symbolic(*parts):
        return ca.vertcat(*parts)
    return np.array(parts, dtype=float)


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    """Spherical interpolation of unit quaternions from ``q0`` (t = 0) to ``q1`` (t = 1),
    the shorter way round; a normalised lerp where the two are within ~1.8 deg."""
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    dot = float(q0 @ q1)
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + t * (q1 - q0)
    else:
        ang = math.acos(dot)
        q = (math.sin((1 - t) * ang) * q0 + math.sin(t * ang) * q1) / math.sin(ang)
    return q / np.linalg.norm(q)


def quat_z_axis(quat) -> np.ndarray:
    """Third column (the hand's approach axis z) of the rotation of unit quaternion(s)
    (..., 4), w first; returns (..., 3)."""
    quat = np.asarray(quat, dtype=float)
    if quat.shape == (4,):  # one quaternion (every env step): the same arithmetic on floats
        w, x, y, z = quat.tolist()
        return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], -1)


def mat_to_quat(rot) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (MuJoCo's own)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=float).reshape(9))
    return q if q[0] >= 0 else -q


def quat_error_batch(q_ref, q) -> np.ndarray:
    """The thesis quaternion error (:func:`quat_error`) on (..., 4) arrays, with ``q``
    flipped to the hemisphere of ``q_ref`` so that it is sign-invariant."""
    q_ref, q = np.broadcast_arrays(np.asarray(q_ref, dtype=float), np.asarray(q, dtype=float))
    sign = np.where(np.sum(q_ref * q, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
    q = q * sign
    w1, v1 = q_ref[..., :1], q_ref[..., 1:]
    w2, v2 = q[..., :1], q[..., 1:]
    # v1 x v2 written out: np.cross costs ~20 us a call, most of a learner's step.
    a1, a2, a3 = v1[..., 0], v1[..., 1], v1[..., 2]
    b1, b2, b3 = v2[..., 0], v2[..., 1], v2[..., 2]
    cross = np.stack([a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1], axis=-1)
    return w1 * v2 - w2 * v1 - cross


def quat_rate_matrix(omega):
    """The 4x4 matrix ``Omega(w)`` of eq. 3.5, ``q_dot = 0.5 Omega(w) q``."""
    bk = _backend(omega)
    wx, wy, wz = omega[0], omega[1], omega[2]
    return bk.mat(
        [
            [0.0, -wx, -wy, -wz],
            [wx, 0.0, -wz, wy],
            [wy, wz, 0.0, -wx],
            [wz, -wy, wx, 0.0],
        ]
    )


def quat_rate(q, omega):
    """Quaternion derivative for a base-frame angular velocity (eq. 3.5)."""
    bk = _backend(q, omega)
    return 0.5 * bk.matmul(quat_rate_matrix(omega), bk.vec(q))


def quat_angle(q_ref, q) -> np.ndarray:
    """Rotation angle (rad, in [0, pi]) between two unit quaternions; sign-invariant.

    Uses ``4 atan2(|q_ref - q|, |q_ref + q|)`` (``q`` sign-aligned), exact at zero and
    accurate for small angles, unlike ``2 acos(|q_ref . q|)``. Works on (..., 4) arrays.
    """
    q_ref = np.asarray(q_ref, dtype=float)
    q = np.asarray(q, dtype=float)
    sign = np.where(np.sum(q_ref * q, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
    q = sign * q
    diff = np.sqrt(np.sum((q_ref - q) ** 2, axis=-1))
    total = np.sqrt(np.sum((q_ref + q) ** 2, axis=-1))
    return 4.0 * np.arctan2(diff, total)


def pose_error(achieved, desired) -> tuple[float, float]:
    """Position (m) and orientation (rad, :func:`quat_angle`'s formula) error of one
    pose (7,) against one goal in plain float arithmetic (squares by ``** 2``,
    ``math.atan2``): the single-target envs' per-step path (``JacoBaseEnv.pose_errors``).

    This and :func:`pose_errors_to_goals` are the same formula in two float paths
    that the environments' figures were made with; they differ in the last bit for
    about 1 input in 1000 (``x ** 2`` is not always ``x * x``), so merging them would
    move every recorded episode by an ulp and is left to a change allowed to."""
    ax, ay, az, aw, a1, a2, a3 = np.asarray(achieved, dtype=float).tolist()
    dx, dy, dz, dw, d1, d2, d3 = np.asarray(desired, dtype=float).tolist()
    pos = math.sqrt((ax - dx) ** 2 + (ay - dy) ** 2 + (az - dz) ** 2)
    if aw * dw + a1 * d1 + a2 * d2 + a3 * d3 < 0.0:
        aw, a1, a2, a3 = -aw, -a1, -a2, -a3
    diff = math.sqrt((dw - aw) ** 2 + (d1 - a1) ** 2 + (d2 - a2) ** 2 + (d3 - a3) ** 2)
    total = math.sqrt((dw + aw) ** 2 + (d1 + a1) ** 2 + (d2 + a2) ** 2 + (d3 + a3) ** 2)
    return pos, 4.0 * math.atan2(diff, total)


def pose_errors_to_goals(
    pose: list[float], goals: list[list[float]]
) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and orientation (rad, :func:`quat_angle`'s formula) errors of one
    pose (7 floats) against ``n`` goals, the per-goal work in plain floats (products,
    sums left to right), the angles by numpy's arctan2: the joystick envs' per-step
    path (``JacoBaseEnv.goal_errors``)."""
    x, y, z, w, a, b, c = pose
    pos, diff, total = [], [], []
    for gx, gy, gz, gw, ga, gb, gc in goals:
        dx, dy, dz = x - gx, y - gy, z - gz
        pos.append(math.sqrt(dx * dx + dy * dy + dz * dz))
        if w * gw + a * ga + b * gb + c * gc < 0.0:
            gw, ga, gb, gc = -gw, -ga, -gb, -gc
        dw, da, db, dc = w - gw, a - ga, b - gb, c - gc
        diff.append(math.sqrt(dw * dw + da * da + db * db + dc * dc))
        sw, sa, sb, sc = w + gw, a + ga, b + gb, c + gc
        total.append(math.sqrt(sw * sw + sa * sa + sb * sb + sc * sc))
    return np.array(pos), 4.0 * np.arctan2(np.array(diff), np.array(total))


def damped_least_squares(jac: np.ndarray, twist: np.ndarray, damping: float) -> np.ndarray:
    """Joint velocities ``J^T (J J^T + damping^2 I)^-1 twist`` (6,) for a 6 x 6 Jacobian
    (the reference teleoperation, the residual's assist, the scene's IK)."""
    return jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(6), twist)


def rotation_error(q_goal, q) -> np.ndarray:
    """Rotation vector (3,), rad, base frame, that turns ``q`` into ``q_goal`` (numpy
    only; MuJoCo's quaternion functions, shortest way round)."""
    neg = np.empty(4)
    dq = np.empty(4)
    vel = np.empty(3)
    mujoco.mju_negQuat(neg, np.asarray(q, dtype=float))
    mujoco.mju_mulQuat(dq, np.asarray(q_goal, dtype=float), neg)
    if dq[0] < 0.0:
        dq = -dq
    mujoco.mju_quat2Vel(vel, dq, 1.0)
    return vel


def rotation_errors(q_goals, q) -> np.ndarray:
    """Rotation vectors (n, 3), rad, base frame, that turn ``q`` into each of
    ``q_goals`` (n, 4): :func:`rotation_error` for many goals in one numpy pass (same
    shortest-way-round convention)."""
    qg = np.asarray(q_goals, dtype=float).reshape(-1, 4)
    w1, x1, y1, z1 = np.asarray(q, dtype=float)
    x1, y1, z1 = -x1, -y1, -z1  # conjugate of q
    w0, x0, y0, z0 = qg.T
    w = w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1
    v = np.empty((len(qg), 3))
    v[:, 0] = w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1
    v[:, 1] = w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1
    v[:, 2] = w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1
    neg = w < 0.0
    w = np.abs(w)
    v[neg] *= -1.0
    s = np.sqrt(np.einsum("ij,ij->i", v, v))
    angle = 2.0 * np.arctan2(s, w)
    scale = np.full_like(s, 2.0)
    big = s > 1e-12
    scale[big] = angle[big] / s[big]
    return v * scale[:, None]


def intuitive_frame(rotation, min_angle_rad: float = EE2_MIN_ANGLE_RAD):
    """The intuitive frame EE2 of Campeau-Lecours et al. (thesis eqs. 4.1-4.3).

    ``z2`` is the hand's z axis; ``x2 = (z0 x z2) / |z0 x z2|`` is horizontal. Where
    ``z2`` is within ``min_angle_rad`` of the vertical (up or down) the cross product
    vanishes and ``x2`` falls back to ``x0`` projected off ``z2`` (eq. 4.2), so the
    frame is defined at every pose.

    Args:
        rotation: EE rotation matrix (3, 3), base frame.
        min_angle_rad: threshold angle alpha_min of eq. 4.2.

    Returns:
        Rotation matrix (3, 3) with columns ``[x2, y2, z2]``.
    """
    bk = _backend(rotation)
    if bk is _NP:
        return _intuitive_frame_np(np.asarray(rotation, dtype=float), min_angle_rad)
    z2 = rotation[0:3, 2]
    z0 = bk.vec([0.0, 0.0, 1.0])
    x0 = bk.vec([1.0, 0.0, 0.0])
    c = bk.cross(z0, z2)
    n = bk.sqrt(bk.dot(c, c))
    degenerate = n < math.sin(min_angle_rad)
    x_fallback = x0 - bk.dot(x0, z2) * z2
    x_fallback = x_fallback / bk.sqrt(bk.dot(x_fallback, x_fallback))
    safe_n = bk.where(degenerate, 1.0, n)
    x2 = bk.where(degenerate, x_fallback, c / safe_n)
    y2 = bk.cross(z2, x2)
    return bk.hcat([x2, y2, z2])


def _intuitive_frame_np(rotation: np.ndarray, min_angle_rad: float) -> np.ndarray:
    """The numpy branch of :func:`intuitive_frame` with np.cross, np.where and np.stack
    written out in floats (the same products, differences and quotients) and the dots
    left to numpy, so every bit is the same at a fifth of the time."""
    z2 = rotation[0:3, 2]
    zx, zy, zz = z2.tolist()
    c = np.array([0.0 * zz - 1.0 * zy, 1.0 * zx - 0.0 * zz, 0.0 * zy - 0.0 * zx])  # z0 x z2
    n = math.sqrt(float(np.dot(c, c)))
    if n < math.sin(min_angle_rad):
        x0 = np.array([1.0, 0.0, 0.0])
        x_fallback = x0 - float(np.dot(x0, z2)) * z2
        xx, xy, xz = (x_fallback / math.sqrt(float(np.dot(x_fallback, x_fallback)))).tolist()
    else:
        cx, cy, cz = c.tolist()
        xx, xy, xz = cx / n, cy / n, cz / n
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx  # z2 x x2
    return np.array([[xx, yx, zx], [xy, yy, zy], [xz, yz, zz]])


def speed_filter(
    u: np.ndarray, jac_t: np.ndarray, v_max_mps: float | None, w_max_radps: float | None
) -> None:
    """Scale the joint velocities ``u`` (6,) down in place, direction kept, so that the
    EE twist ``u @ jac_t`` respects the linear and angular speed limits exactly (None:
    no limit). The NMPC filters its applied command with it (the QP's RTI
    linearisation of the norms alone can overshoot the limits by a few cm/s), and the
    joint-space homing (``policies.core.homing``) its whole motion."""
    if v_max_mps is None and w_max_radps is None:
        return
    tw = u @ jac_t
    scale = 1.0
    if v_max_mps is not None:
        v = math.sqrt(float(tw[0:3] @ tw[0:3]))
        if v > v_max_mps:
            scale = v_max_mps / v
    if w_max_radps is not None:
        w = math.sqrt(float(tw[3:6] @ tw[3:6]))
        if w * scale > w_max_radps:
            scale = w_max_radps / w
    if scale < 1.0:
        u *= scale


#: The 64 corners of a box of joint velocities (rows of 0/1 per joint).
_BOX_CORNERS = np.array([[(k >> j) & 1 for j in range(6)] for k in range(64)], dtype=float)


def speed_filter_lagging(
    u: np.ndarray,
    qvel,
    jac_t: np.ndarray,
    v_max_mps: float | None,
    w_max_radps: float | None,
) -> None:
    """:func:`speed_filter` for servos that lag: scale the command ``u`` down in place,
    direction kept, until every joint-velocity vector between the measured ``qvel``
    and it, joint by joint (the 64 corners of that box: some joints already at the
    command, the others still at their measured velocity), keeps the EE twist within
    the limits (corners of the measured velocities alone that exceed a limit cannot be
    helped and are left out); then :func:`speed_filter` on the result. With ``u``
    alone within the limits, a wrist lagging behind a reversal left the EE 13 % over
    its command's speed (0.406 against 0.36 m/s, assisted pick-up, seed 103000).
    Scaling ``u`` (not the change from ``qvel``) never pushes a joint further toward a
    limit than the command does. A cheap bound (each joint's largest speed times its
    Jacobian column's norm, summed) skips the corners when it already keeps the limits."""
    if v_max_mps is None and w_max_radps is None:
        return
    inf = math.inf
    limits = np.array([inf if v_max_mps is None else v_max_mps,
                       inf if w_max_radps is None else w_max_radps])  # fmt: skip
    qv = np.asarray(qvel, dtype=float)
    cols = np.sqrt((jac_t * jac_t).reshape(6, 2, 3).sum(axis=2))  # (joint, lin/ang)
    if np.all(np.maximum(np.abs(qv), np.abs(u)) @ cols <= limits):
        speed_filter(u, jac_t, v_max_mps, w_max_radps)
        return
    # corner b: a_b = J'((1 - b) qv), d_b = J'(b u); one product for both
    m = np.concatenate((qv[:, None] * jac_t, u[:, None] * jac_t), axis=1)  # (6, 12)
    bm = _BOX_CORNERS @ m
    a = ((qv @ jac_t) - bm[:, :6]).reshape(64, 2, 3)
    d = bm[:, 6:].reshape(64, 2, 3)
    aa = np.einsum("bki,bki->bk", a, a)
    dd = np.einsum("bki,bki->bk", d, d)
    ad = np.einsum("bki,bki->bk", a, d)
    lim2 = limits * limits
    keep = (aa <= lim2) & (dd > 1e-18)
    if keep.any():
        disc = np.maximum(ad * ad - dd * (aa - lim2), 0.0)
        roots = (np.sqrt(disc) - ad) / np.where(keep, dd, 1.0)
        s = float(roots[keep].min())
        if s < 1.0:
            u *= max(0.0, s)
    speed_filter(u, jac_t, v_max_mps, w_max_radps)


def ground_filter(
    u: np.ndarray, ee_height_m: float, jac_t: np.ndarray, height_min_m: float, horizon_s: float
) -> None:
    """Raise the EE's vertical speed of the joint velocities ``u`` (6,) in place, by the
    least-norm change, to at least ``(height_min_m - ee_height_m) / horizon_s``: a
    control barrier function on the EE height (it may near ``height_min_m`` only
    exponentially, within ``horizon_s``; below it, it must climb back). The NMPC's
    ground rows hold on its prediction, one shooting interval ahead; this holds the
    command in between (a plan whose first step dips, an escape from an obstacle)."""
    jz = jac_t[:, 2]
    need = (height_min_m - ee_height_m) / horizon_s
    vz = float(u @ jz)
    nn = float(jz @ jz)
    if vz < need and nn > 1e-12:
        u += ((need - vz) / nn) * jz
