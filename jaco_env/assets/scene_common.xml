<!--
  What the jaco_env scenes share (included by scene.xml and scene_pickup.xml): the
  options, the arm mounted at the world origin on its bench, whose top is the ground
  plane z = 0 (the thesis's "ground": the plane removed from the point cloud), a work
  table in front of the arm (-y, "forward" in the thesis), the lights, the materials and
  a RealSense D435-like RGB-D camera beside the arm. Each scene adds its five graspable
  objects (bottle, cup, box, can, jar) and their contact classes.
-->
<mujoco model="jaco_scene_common">
  <compiler angle="radian" meshdir="meshes" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" cone="elliptic"/>
  <size memory="2M"/>

  <visual>
    <global offwidth="1280" offheight="720" azimuth="120" elevation="-25"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.4 0.4 0.4" specular="0.1 0.1 0.1"/>
    <map znear="0.01" zfar="20"/>
  </visual>

  <include file="jaco_j2n6s300.xml"/>

  <default>
    <default class="scene">
      <geom contype="2" conaffinity="0" group="1"/>
    </default>
  </default>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.65 0.8" rgb2="0.1 0.12 0.16"
             width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.34 0.36" rgb2="0.26 0.28 0.3"
             width="256" height="256" mark="edge" markrgb="0.4 0.42 0.44"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05"/>
    <texture name="wood" type="2d" builtin="flat" rgb1="0.62 0.5 0.36" width="32" height="32"/>
    <material name="table" texture="wood" specular="0.2" shininess="0.2"/>
    <material name="bench" rgba="0.45 0.46 0.48 1"/>
    <material name="bottle" rgba="0.2 0.55 0.85 0.9" specular="0.6" shininess="0.8"/>
    <material name="cup" rgba="0.85 0.3 0.25 1" specular="0.3"/>
    <material name="box" rgba="0.95 0.75 0.2 1" specular="0.2"/>
    <material name="can" rgba="0.75 0.78 0.8 1" specular="0.8" shininess="0.9"/>
    <material name="jar" rgba="0.35 0.7 0.35 0.85" specular="0.5"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.6 0.8 2.0" dir="-0.3 -0.5 -1" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <light name="fill" pos="-1.0 -1.0 1.8" dir="0.5 0.5 -1" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <!-- The room floor sits 0.75 m below the bench top; only for looks. -->
    <geom name="floor" class="scene" type="plane" size="3 3 0.1" pos="0 0 -0.75" material="floor"/>
    <!-- Bench the arm is mounted on; its top is the ground plane z = 0. -->
    <geom name="bench" class="scene" type="box" size="0.2 0.2 0.375" pos="0 0.05 -0.375" material="bench"/>
    <!-- Work table in front of the arm, top at z = 0. -->
    <geom name="table" class="scene" type="box" size="0.45 0.3 0.375" pos="0.05 -0.55 -0.375"
          material="table"/>
    <!-- RealSense D435 beside the arm, looking at the table: colour stream 69 x 42 deg
         field of view (fovy = 42), 1280 x 720 in the environments' renders. -->
    <camera name="scene_camera" pos="0.75 0.15 0.6" xyaxes="-0.7328 0.6805 0 -0.3395 -0.3656 0.8666"
            fovy="42" resolution="1280 720"/>
    <camera name="overview" pos="1.3 0.6 1.0" xyaxes="-0.5 0.866 0 -0.38 -0.22 0.9" fovy="50"/>
  </worldbody>
</mujoco>
