<!--
  The pick-up scene of JacoPickUp-v0: the arm, bench, work table, lights, materials and
  camera of scene_common.xml (shared with scene.xml), and the same five objects (same
  names, geometry and materials, so the camera pipeline finds them as in scene.xml) as
  FREE bodies: they rest on the table under gravity and collide with the table, with
  each other and with the arm.

  Collision bits (geom contype / conaffinity; two geoms touch when one's contype meets
  the other's conaffinity):
    arm (jaco_j2n6s300.xml)   1 / 3   the arm and the scene geoms (bit 2)
    bench, table, floor       2 / 0   touched by the arm only, as in scene.xml
    objects                   4 / 5   each other (bit 4) and the arm (bit 1)
    table_top                 0 / 4   the objects only
  The objects stand on "table_top", a collision plane at the table's top z = 0 (a
  plane gives a cylinder or box resting on it 3-4 analytic contacts, where the table
  box would give the convex collider's single point and a wobbling object), and touch
  every arm geom, so that a link sweeping through an object knocks it over.

  Masses (kg), uniform density over each object's geoms: bottle 0.25 (a 0.75 l bottle a
  third full), cup 0.10 (a plastic mug), box 0.15 (a small carton), can 0.20 (a part-
  full 330 ml can), jar 0.30 (a glass jar with some content); all well under the KG-3
  hand's ~1-2 kg payload.

  Contacts of the objects: priority="1", so a pair of an object and an arm geom takes
  the object's parameters whole (MuJoCo's geom priority; the arm file's geoms keep
  priority 0 and their defaults), except the finger pads (below):
    condim 4      sliding plus torsional friction: a two- or three-point grasp does not
                  spin the object about the contact normals, and an object on the table
                  does not spin when a finger brushes it
    friction      1.0 sliding (rubber finger pads on plastic, glass, card: 0.6-1.2),
                  0.005 m torsional, 0.0001 m rolling (unused at condim 4)
    solref        0.01 1: time constant 10 ms (two physics steps, MuJoCo's stable
                  minimum), critically damped: stiffer than the default 0.02, so a
                  squeezed object sinks ~1 mm into the fingers instead of ~4 mm
    solimp        0.99 0.999 0.001: impedance close to 1 from first contact (with the
                  default 0.9 0.95 a held cup slipped out in under 5 s)
  The finger pads (the six finger capsules; jaco_env/envs/pickup.py, configure_hand,
  on the compiled model) take these same values with priority 2 and condim 6 with a
  rolling friction of 0.005 m (a rubber pad's ~5 mm contact patch, as the torsional
  one): the rolling rows resist an object pivoting on a fingertip, which a box
  gripped by two opposite vertical edges (its diagonal across the hand, when the
  approach is 30-60 degrees off its faces) does. With condim 4 one box of 20 fell out
  of the hand in each of a 0.5 s, 60 s and 180 s hold followed by the carry (tuning
  seeds 0-19), with 6 none. Only pad-object pairs get the extra rows; the objects'
  resting contacts on the table keep condim 4. The elliptic friction cones are the
  common option (scene_common.xml).

  Static friction (impratio="300", the option below): MuJoCo solves every constraint,
  friction included, as a soft one. A friction row has no position to return to: under
  a steady tangential load it settles at a slip speed of about
      v = (1 - d) / (d * impratio) * a * dmax * timeconst / 2
  (d the impedance, a the acceleration the load would give the object alone), so
  below the friction limit a held object does not stick, it creeps. The load is mostly
  the squeeze itself: the fingertips close a little behind a round object's equator,
  the contact normals lean ~17 degrees out of the hand, and ~30 % of each squeeze
  force pushes the object out along the approach axis (a real pad with friction 1 >
  tan 17 degrees holds it); the light cup, squeezed as hard as the rest, creeps
  fastest. With impratio 1 (MuJoCo's default, and the arm scene's) the lifted objects
  crept out along the approach axis at 1-3 mm/s and fell within 60 s of the lift
  while the arm held still: cup 20 of 20 (median after 12.4 s, 2.9 mm/s), jar 20
  (27.4 s), can 20 (28.5 s), bottle 20 (34.0 s), box 8 (37.6 s; tuning seeds 0-19,
  benchmarks/grip_hold.py). impratio makes the friction rows' impedance that many
  times harder than the normal ones' (elliptic cones only) without changing the
  friction coefficient or the sliding at the friction limit: the creep falls in
  proportion (cup 2.9 mm/s -> 0.030 at 100, 0.012 at 300, 0.004 at 1000) and, with the
  pads and the hand below, every object stays in the hand 60 s and through a 0.2 m/s
  carry (20 of 20 per kind, also at 100). 300 keeps a 180 s hold of the cup to ~2
  mm; 1000 let some objects jump up to 7 mm in the hand. MuJoCo's noslip solver
  (noslip_iterations) removes the creep altogether but cost 25-30 % of
  JacoPickUp-v0's steps/s (2 or 5 iterations); impratio costs nothing measurable.

  The hand: jaco_env/envs/pickup.py (configure_hand) gives the compiled model's finger
  joints a frictionloss of 0.6 N m (the KG-3's worm gears do not backdrive), made
  nearly rigid (solreffriction 0.01 1, solimpfriction 0.999: MuJoCo's default 0.9 let
  the thumb's 2 N m slowly push the two other fingers open, a held box moving up to 2
  cm across the hand in 30 s), and their velocity servos a torque limit of +-1.0 N m
  instead of the arm file's +-2 (the thumb +-2): a closing finger squeezes with 0.4 N
  m (~6 N), and the two fingers facing the thumb cannot push it open (that needs > 1.6
  N m). MJCF cannot override what the included arm file declares, and that file must
  stay as scene.xml uses it. While the finger command is idle the hand keeps closing
  at the closing command (WormGearHand, FINGER_GRIP_RADPS), so a grip left alone
  squeezes as hard as a closing one. Load this scene through
  jaco_env.envs.pickup.load_pickup_model() to get the simulated model.
-->
<mujoco model="jaco_scene_pickup">
  <include file="scene_common.xml"/>
  <!-- On top of scene_common.xml's option (timestep 5 ms, implicitfast, elliptic
       cones), which scene.xml keeps as it is: see "Static friction" above. -->
  <option impratio="300"/>

  <default>
    <default class="pickup_object">
      <geom group="1" contype="4" conaffinity="5" condim="4" priority="1"
            friction="1.0 0.005 0.0001" solref="0.01 1" solimp="0.99 0.999 0.001"/>
      <joint damping="0"/>
    </default>
  </default>

  <asset>
    <material name="side_table" rgba="0.5 0.42 0.32 1"/>
  </asset>

  <worldbody>
    <!-- The objects' table top: a plane at z = 0 that only they touch. -->
    <geom name="table_top" type="plane" size="0.45 0.3 0.01" pos="0.05 -0.55 0" contype="0"
          conaffinity="4" condim="4" priority="1" friction="1.0 0.005 0.0001" solref="0.01 1"
          solimp="0.99 0.999 0.001" group="3" rgba="0 0 0 0"/>
    <!-- Behind the camera, out of its view: where the objects not in play wait,
         standing on table_top's plane (its top is z = 0). Only for looks. -->
    <geom name="side_table" type="box" size="0.45 0.15 0.375" pos="1.9 2.0 -0.375" contype="0"
          conaffinity="0" group="1" material="side_table"/>

    <body name="bottle" pos="0.3 -0.45 0.11">
      <freejoint name="bottle"/>
      <geom name="bottle" class="pickup_object" type="cylinder" size="0.033 0.11" mass="0.24"
            material="bottle"/>
      <geom name="bottle_neck" class="pickup_object" type="cylinder" size="0.014 0.025"
            pos="0 0 0.13" mass="0.01" material="bottle"/>
    </body>
    <body name="cup" pos="0.0 -0.5 0.06">
      <freejoint name="cup"/>
      <geom name="cup" class="pickup_object" type="cylinder" size="0.04 0.06" mass="0.10"
            material="cup"/>
    </body>
    <body name="box" pos="-0.2 -0.55 0.08">
      <freejoint name="box"/>
      <geom name="box" class="pickup_object" type="box" size="0.028 0.028 0.08" mass="0.15"
            material="box"/>
    </body>
    <body name="can" pos="0.15 -0.7 0.06">
      <freejoint name="can"/>
      <geom name="can" class="pickup_object" type="cylinder" size="0.033 0.06" mass="0.20"
            material="can"/>
    </body>
    <body name="jar" pos="-0.1 -0.7 0.075">
      <freejoint name="jar"/>
      <geom name="jar" class="pickup_object" type="cylinder" size="0.045 0.075" mass="0.30"
            material="jar"/>
    </body>
  </worldbody>
</mujoco>
