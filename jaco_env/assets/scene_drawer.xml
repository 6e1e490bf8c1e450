<!--
  The drawer scene of JacoDrawer-v0: scene_pickup.xml (the arm, bench, work table,
  camera, the worm-gear hand's physics, the five free objects, which wait on the side
  table in this task) and a desk cabinet standing on the work table, its front facing
  the robot, with one drawer on a slide joint and a vertical bar handle.

  Frames. The cabinet is a mocap body: its origin is the centre of its front face at
  the table top (z = 0), its +y axis points out of the front (the drawer's opening
  direction), and the task (jaco_env/tasks/drawer.py) draws its position and yaw at
  every reset (data.mocap_pos / mocap_quat): front centre x 0.26-0.33 m, y -0.575 to
  -0.545 m, yaw +-0.1 rad. At x 0.30, y -0.56, yaw 0 the handle's bar stands at
  (0.30, -0.505, 0.19) m, 0.59 m from the arm's axis, and comes 0.44 m near it when
  the drawer is 0.18 m open. The MJCF pose below is where the cabinet waits until the
  first reset: on the floor behind the camera, out of its view, so that the camera's
  click calibration (jaco_env/perception/calibration.py, run on the model's default
  state) sees its four marker poses unoccluded, as in the other scenes (on the table,
  the cabinet hid the third one, and the fit was 22 cm off).

  Geometry (m): the carcass is 0.30 wide, 0.28 deep, 0.30 tall (a desk drawer unit): a
  plinth 0.09 tall, two side walls, a back wall and a top, 2 cm boards. The drawer
  front is 0.26 x 0.18 (z 0.10-0.28), the drawer box 0.24 wide, 0.26 deep, 0.10 tall
  inside the carcass. The handle is a vertical bar, radius 0.011 (a 22 mm rail, as
  furniture bar handles are 12-25 mm thick; the open KG-3 spans ~13 cm), 0.14 long,
  its axis 0.055 in front of the drawer front on two standoffs (radius 6 mm) 0.12
  apart: 4.4 cm of clearance between the bar and the front, where the closing
  fingertips wrap behind the bar (they reach ~2 cm past the tool point).

  The slide joint ("drawer", along the cabinet's +y): range 0 - 0.22 m (a stop 4 cm
  before the box would leave the carcass), damping 15 N s / m (the runners' viscous
  drag: 1.5 N at 0.1 m/s) and frictionloss 5 N (the dry friction of a loaded drawer on
  plastic runners: 3 - 10 N break-away force, measured on kitchen drawers). The
  drawer weighs 1.5 kg (boards 1.0, contents 0.5), the handle 0.1 kg. Pulling it at
  the expert's ~9 cm/s takes 6 - 9 N; the task's bound on the hand's pull
  (pull_force_bound_n, 40 N by default) is crossed by yanking it against its stop or
  ramming it shut.

  Collision bits (scene_pickup.xml's scheme): the carcass, the drawer and the handle
  are scene geoms, contype 2 / conaffinity 0: the arm (1 / 3) touches them, they touch
  neither each other (the slide joint is the runners), nor the table, nor the objects
  (4 / 5). The handle and the drawer front take the objects' contact parameters
  (condim 4, friction 1, solref 0.01 1, solimp 0.99 0.999 0.001, priority 1), so a
  finger pad on the bar makes the same contact as on a cup (the pads' priority 2
  gives them their condim 6 there, configure_hand). The other boards keep MuJoCo's
  defaults, as the table does.
-->
<mujoco model="jaco_drawer">
  <include file="scene_pickup.xml"/>

  <default>
    <default class="cabinet">
      <geom type="box" group="1" contype="2" conaffinity="0" material="cabinet"/>
    </default>
    <default class="drawer_touch">
      <geom group="1" contype="2" conaffinity="0" condim="4" priority="1"
            friction="1.0 0.005 0.0001" solref="0.01 1" solimp="0.99 0.999 0.001"/>
    </default>
  </default>

  <asset>
    <material name="cabinet" rgba="0.78 0.74 0.66 1" specular="0.1"/>
    <material name="drawer" rgba="0.70 0.62 0.50 1" specular="0.1"/>
    <material name="handle" rgba="0.55 0.57 0.6 1" specular="0.8" shininess="0.8"/>
  </asset>

  <worldbody>
    <body name="cabinet" mocap="true" pos="1.0 1.2 -0.75">
      <geom name="cabinet_plinth" class="cabinet" size="0.15 0.14 0.045" pos="0 -0.14 0.045"/>
      <geom name="cabinet_top" class="cabinet" size="0.15 0.14 0.01" pos="0 -0.14 0.29"/>
      <geom name="cabinet_left" class="cabinet" size="0.01 0.14 0.095" pos="-0.14 -0.14 0.185"/>
      <geom name="cabinet_right" class="cabinet" size="0.01 0.14 0.095" pos="0.14 -0.14 0.185"/>
      <geom name="cabinet_back" class="cabinet" size="0.13 0.01 0.095" pos="0 -0.27 0.185"/>
      <body name="drawer">
        <joint name="drawer" type="slide" axis="0 1 0" range="0 0.22" damping="15"
               frictionloss="5"/>
        <geom name="drawer_front" class="drawer_touch" type="box" size="0.13 0.01 0.09"
              pos="0 -0.01 0.19" mass="0.4" material="drawer"/>
        <geom name="drawer_bottom" class="cabinet" size="0.12 0.13 0.005" pos="0 -0.15 0.105"
              mass="0.8" material="drawer"/>
        <geom name="drawer_left" class="cabinet" size="0.005 0.13 0.045" pos="-0.115 -0.15 0.155"
              mass="0.1" material="drawer"/>
        <geom name="drawer_right" class="cabinet" size="0.005 0.13 0.045" pos="0.115 -0.15 0.155"
              mass="0.1" material="drawer"/>
        <geom name="drawer_back" class="cabinet" size="0.11 0.005 0.045" pos="0 -0.275 0.155"
              mass="0.1" material="drawer"/>
        <body name="handle" pos="0 0.055 0.19">
          <geom name="handle_bar" class="drawer_touch" type="cylinder" size="0.011 0.07"
                mass="0.08" material="handle"/>
          <geom name="handle_upper" class="drawer_touch" type="cylinder" size="0.006 0.0275"
                pos="0 -0.0275 0.06" quat="0.7071068 0.7071068 0 0" mass="0.01"
                material="handle"/>
          <geom name="handle_lower" class="drawer_touch" type="cylinder" size="0.006 0.0275"
                pos="0 -0.0275 -0.06" quat="0.7071068 0.7071068 0 0" mass="0.01"
                material="handle"/>
          <site name="handle_grasp" pos="0 0 0" size="0.005" group="5"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
