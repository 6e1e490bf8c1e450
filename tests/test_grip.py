"""A grip that holds (``JacoPickUp-v0``): what the pick-up expert lifted stays in the hand
while the arm holds still and through a carry, and creeps at most a fraction of a
millimetre a second (``benchmarks.grip_hold``; the physics in ``scene_pickup.xml`` and
:func:`jaco_env.envs.pickup.configure_hand`). With MuJoCo's default ``impratio=1`` a
lifted cup crept out of the hand at ~3 mm/s and fell ~12 s after the lift, a bottle
crept at ~1 mm/s and fell after ~34 s."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from benchmarks.grip_hold import GripConfig, grip_episode, make_env, trapezoid
from jaco_env.envs.pickup import (
    FINGER_PAD_GEOMS,
    PAD_CONDIM,
    PICKUP_SCENE_XML,
    JacoPickUpEnv,
    load_pickup_model,
)
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.robot import ASSETS_DIR, FINGER_JOINTS
from policies.assist.grasping import PickUpExpert

#: Creep bound (mm/s) over the hold: the old physics crept at 1-3 mm/s (cup 2.9, bottle
#: 1.0), this one at ~0.01 (cup 0.012, bottle 0.003).
SLIP_RATE_MAX_MM_S = 0.1
#: The fast check: a 20 s hold, then 0.1 m sideways and back at 0.2 m/s.
SHORT = GripConfig(hold_s=20.0, carry_m=0.1, settle_s=1.0)


@pytest.fixture(scope="module")
def runner():
    env = make_env(SHORT)
    expert = PickUpExpert(env.unwrapped.dt)
    yield env, expert
    env.close()


def check_kept(row: dict) -> None:
    kind = row["kind"]
    assert row["lifted"], f"{kind} was not lifted"
    assert row["held"], f"{kind} fell {row['fell_at_s']:.1f} s after the lift"
    assert row["carried"], f"{kind}: no reachable side to carry it to"
    assert not row["fell_during_carry"], f"{kind} fell during the carry"
    assert row["slip_rate_mm_s"] < SLIP_RATE_MAX_MM_S, (
        f"{kind} crept {row['slip_rate_mm_s']:.3f} mm/s ({row['slip_mm']:.1f} mm)"
    )


@pytest.mark.parametrize(
    ("kind", "grip"), [("cup", "expert"), ("bottle", "expert"), ("cup", "idle")]
)
def test_a_lifted_object_stays_in_the_hand_20_s_and_through_a_carry(runner, kind, grip):
    env, expert = runner
    config = GripConfig(**{**SHORT.__dict__, "grip": grip})
    row = grip_episode(env, expert, kind, 0, config)
    check_kept(row)
    assert row["held_s"] == pytest.approx(SHORT.hold_s)
    assert 0.18 < row["carry_peak_speed_mps"] < 0.25  # the carry ran at ~0.2 m/s
    assert row["carry_slip_mm"] < 5.0


@pytest.mark.slow
@pytest.mark.parametrize("kind", OBJECT_NAMES)
def test_every_kind_stays_in_the_hand_60_s_and_through_a_0_3_m_carry(kind):
    config = GripConfig(hold_s=60.0)
    env = make_env(config)
    expert = PickUpExpert(env.unwrapped.dt)
    for seed in range(3):
        check_kept(grip_episode(env, expert, kind, seed, config))


def test_the_grip_physics_is_the_pickup_scenes_alone():
    m = load_pickup_model()
    assert m.opt.impratio == 300 and m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    for name in FINGER_PAD_GEOMS:
        g = m.geom(name)
        assert g.condim[0] == PAD_CONDIM == 6 and g.priority[0] > m.geom("cup").priority[0]
    for joint in FINGER_JOINTS:
        assert m.dof_solimp[m.joint(joint).dofadr[0], 0] == pytest.approx(0.999)
    reach = mujoco.MjModel.from_xml_path(str(ASSETS_DIR / "scene.xml"))
    assert reach.opt.impratio == 1.0  # the reaching and joystick scenes keep theirs
    assert all(reach.geom(n).condim[0] == 3 for n in FINGER_PAD_GEOMS)
    assert PICKUP_SCENE_XML.name == "scene_pickup.xml"


def test_the_goal_object_reset_option_picks_the_goal_and_keeps_the_draw():
    env = JacoPickUpEnv(n_objects=3)
    _, info = env.reset(seed=7)
    drawn = list(env.objects)
    spots = [env.scene.object_position(n)[:2] for n in drawn]
    _, info = env.reset(seed=7, options={"goal_object": drawn[1]})
    assert info["goal_object"] == env.objects[0] == drawn[1]
    assert env.objects == [drawn[1], drawn[0], drawn[2]]  # the first two swap spots
    np.testing.assert_allclose(env.scene.object_position(drawn[1])[:2], spots[0], atol=0.01)
    other = next(n for n in OBJECT_NAMES if n not in drawn)
    _, info = env.reset(seed=7, options={"goal_object": other})
    assert env.objects == [other, *drawn[1:]]
    _, info = env.reset(seed=7)
    assert env.objects == drawn  # without the option the draw decides, as before
    with pytest.raises(ValueError, match="goal_object"):
        env.reset(seed=7, options={"goal_object": "mug"})


def test_the_carry_profile_is_a_rest_to_rest_trapezoid():
    s, v = trapezoid(0.3, 0.2, 0.5, 0.0)
    assert s == 0.0 and v == 0.0
    assert trapezoid(0.3, 0.2, 0.5, 1.0) == pytest.approx((0.5 * 0.5 * 0.16 + 0.2 * 0.6, 0.2))
    assert trapezoid(0.3, 0.2, 0.5, 10.0) == pytest.approx((0.3, 0.0))
    s, v = trapezoid(0.01, 0.2, 0.5, 10.0)  # too short to cruise: a triangle
    assert s == pytest.approx(0.01) and v == pytest.approx(0.0)
