<!--
  The drink scene of JacoDrink-v0: scene_pickup.xml (the arm, the table, the five free
  objects, the worm-gear hand) and a seated person beside the arm, facing the table
  (the user of a wheelchair-mounted Jaco). The person is one mocap body, "person",
  whose frame is the head's centre; the task moves it at reset (jaco_env/tasks/drink.py)
  and it stays still in the episode.

  Collision geometry (contype 2 / conaffinity 4): the arm's geoms (1 / 3) and the
  objects (4 / 5) touch it, the table, bench and floor (2 / 0) and table_top (0 / 4) do
  not:
    head    sphere, radius 0.095 m (an adult head's half breadth is 7-8 cm, its half
            length 9-10 cm: the sphere covers the face to the nose's tip)
    torso   capsule, radius 0.13 m, its axis 0.06 m behind the head's centre, from 0.20
            m below the mouth down past the table top: the chest and shoulders
  The face and the neck between them are not modelled apart: below the mouth the
  sphere falls away, so a cup held with its rim at the lips (its body in front of the
  chin) touches nothing.

  The mouth (site "mouth") lies on the head sphere 0.086 m in front of its centre and
  0.040 m below it (|(0.086, 0.040)| = 0.0948 m, within 0.2 mm of the surface); the
  face looks along the body's -y. The eyes and nose are visual only (group 1).
-->
<mujoco model="jaco_drink">
  <include file="scene_pickup.xml"/>

  <asset>
    <material name="skin" rgba="0.87 0.69 0.56 1"/>
    <material name="shirt" rgba="0.25 0.38 0.60 1"/>
    <material name="eye" rgba="0.15 0.12 0.10 1"/>
  </asset>

  <worldbody>
    <body name="person" mocap="true" pos="-0.42 -0.07 0.44">
      <geom name="head" type="sphere" size="0.095" material="skin" contype="2"
            conaffinity="4" group="2"/>
      <geom name="torso" type="capsule" size="0.13" fromto="0 0.06 -0.24 0 0.06 -0.65"
            material="shirt" contype="2" conaffinity="4" group="2"/>
      <geom name="nose" type="capsule" size="0.012" fromto="0 -0.09 0.01 0 -0.102 -0.01"
            material="skin" contype="0" conaffinity="0" group="1"/>
      <geom name="eye_left" type="sphere" size="0.011" pos="0.032 -0.082 0.03"
            material="eye" contype="0" conaffinity="0" group="1"/>
      <geom name="eye_right" type="sphere" size="0.011" pos="-0.032 -0.082 0.03"
            material="eye" contype="0" conaffinity="0" group="1"/>
      <site name="mouth" type="ellipsoid" size="0.022 0.004 0.007" pos="0 -0.086 -0.040"
            rgba="0.65 0.25 0.25 1"/>
    </body>
  </worldbody>
</mujoco>
