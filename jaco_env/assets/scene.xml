<!--
  The jaco_env workspace of JacoReach-v0, JacoTeleop-v0 and JacoSharedAutonomy-v0: the
  arm on its bench, the work table, lights and camera of scene_common.xml, and five
  graspable objects of the kinds the thesis used (bottle, cup, box, can, jar).

  Objects are mocap bodies: the environments place them at reset; they collide with
  the arm (contype 2) but not with each other or the table, which keeps the physics
  cost at the arm's own. (scene_pickup.xml has the same objects as free bodies.)
-->
<mujoco model="jaco_scene">
  <include file="scene_common.xml"/>

  <default>
    <default class="object">
      <geom group="1" contype="2" conaffinity="0" friction="1 0.01 0.001"/>
    </default>
  </default>

  <worldbody>
    <body name="bottle" mocap="true" pos="0.3 -0.45 0.11">
      <geom name="bottle" class="object" type="cylinder" size="0.033 0.11" material="bottle"/>
      <geom name="bottle_neck" class="object" type="cylinder" size="0.014 0.025" pos="0 0 0.13"
            material="bottle"/>
    </body>
    <body name="cup" mocap="true" pos="0.0 -0.5 0.06">
      <geom name="cup" class="object" type="cylinder" size="0.04 0.06" material="cup"/>
    </body>
    <body name="box" mocap="true" pos="-0.2 -0.55 0.08">
      <geom name="box" class="object" type="box" size="0.028 0.028 0.08" material="box"/>
    </body>
    <!-- Two more objects so that up to five candidate goals can be placed. -->
    <body name="can" mocap="true" pos="0.15 -0.7 0.06">
      <geom name="can" class="object" type="cylinder" size="0.033 0.06" material="can"/>
    </body>
    <body name="jar" mocap="true" pos="-0.1 -0.7 0.075">
      <geom name="jar" class="object" type="cylinder" size="0.045 0.075" material="jar"/>
    </body>
  </worldbody>
</mujoco>
