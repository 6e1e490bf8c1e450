<!--
  Kinova Jaco v2, j2n6s300 (6 joints, 3-finger hand), written for jaco_env.

  Kinematic tree and masses: kinova-ros j2n6s300 URDF (FACTS section 2). Every joint is
  a hinge about its body's z axis; MuJoCo qpos of the arm joints equals the thesis
  angles. Visual geoms are Kinova's meshes (BSD-3, meshes/LICENSE); collision geoms
  are primitives. The arm bodies are gravity-compensated (gravcomp="1"), as the real
  arm's firmware does, so a zero velocity command holds the arm still.

  This file is included by scene.xml; it holds only the arm body and its actuators.
-->
<mujoco model="jaco_j2n6s300">
  <default>
    <default class="jaco">
      <joint axis="0 0 1" damping="0.01"/>
      <default class="jaco_big">
        <joint armature="4" frictionloss="2"/>
        <velocity kv="500" ctrlrange="-0.628 0.628" forcerange="-30.5 30.5"/>
      </default>
      <default class="jaco_small">
        <joint armature="2" frictionloss="1"/>
        <velocity kv="500" ctrlrange="-0.838 0.838" forcerange="-6.8 6.8"/>
      </default>
      <default class="jaco_finger">
        <joint range="0.15 1.35" armature="0.01" frictionloss="0.01" damping="0.05"/>
        <velocity kv="10" ctrlrange="-1.0 1.0" forcerange="-2 2"/>
      </default>
      <default class="jaco_visual">
        <geom type="mesh" contype="0" conaffinity="0" group="2" material="jaco_carbon"/>
      </default>
      <default class="jaco_collision">
        <!-- contype 1: the arm; conaffinity 3: touches the arm and the scene (bit 2). -->
        <geom contype="1" conaffinity="3" group="3" rgba="0.9 0.4 0.2 0.4" friction="1 0.01 0.001"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="jaco_carbon" rgba="0.15 0.15 0.16 1" specular="0.4" shininess="0.5"/>
    <material name="jaco_ring" rgba="0.65 0.65 0.68 1" specular="0.6" shininess="0.6"/>
    <mesh name="jaco_base" file="base.stl"/>
    <mesh name="jaco_shoulder" file="shoulder.stl"/>
    <mesh name="jaco_arm" file="arm.stl"/>
    <mesh name="jaco_forearm" file="forearm.stl"/>
    <mesh name="jaco_wrist" file="wrist.stl"/>
    <mesh name="jaco_hand_main" file="hand_3finger_main.stl"/>
    <mesh name="jaco_hand_insert" file="hand_3finger_insert.stl"/>
    <mesh name="jaco_finger_proximal" file="finger_proximal.stl"/>
    <mesh name="jaco_finger_distal" file="finger_distal.stl"/>
  </asset>

  <worldbody>
    <body name="base" childclass="jaco">
      <inertial pos="0 0 0.08" mass="0.718306" diaginertia="0.0021 0.0021 0.0008"/>
      <geom class="jaco_visual" mesh="jaco_base"/>
      <body name="link1" pos="0 0 0.15675" quat="0 0 1 0" gravcomp="1">
        <inertial pos="0 -0.002 -0.0605" mass="0.643205" diaginertia="0.00152 0.00152 0.00059"/>
        <joint name="joint1" class="jaco_big"/>
        <geom class="jaco_visual" mesh="jaco_shoulder"/>
        <geom name="link1_collision" class="jaco_collision" type="capsule" size="0.042"
              fromto="0 0 -0.02 0 0 -0.10"/>
        <body name="link2" pos="0 0.0016 -0.11875" quat="0 0 -0.707107 0.707107" gravcomp="1">
          <inertial pos="0 -0.2065 -0.01" mass="1.16915" diaginertia="0.0171 0.0171 0.0008"/>
          <joint name="joint2" class="jaco_big" range="0.820305 5.462881"/>
          <geom class="jaco_visual" mesh="jaco_arm"/>
          <geom name="link2_collision" class="jaco_collision" type="capsule" size="0.037"
                fromto="0 -0.06 -0.02 0 -0.36 -0.02"/>
          <body name="link3" pos="0 -0.41 0" quat="0 0 1 0" gravcomp="1">
            <inertial pos="0 0.081 -0.0086" mass="0.673443" diaginertia="0.0024 0.0024 0.0004"/>
            <joint name="joint3" class="jaco_big" range="0.331613 5.951573"/>
            <geom class="jaco_visual" mesh="jaco_forearm"/>
            <geom name="link3_collision" class="jaco_collision" type="capsule" size="0.032"
                  fromto="0 0.04 -0.015 0 0.16 -0.015"/>
            <body name="link4" pos="0 0.2073 -0.0114" quat="0 0 -0.707107 0.707107" gravcomp="1">
              <inertial pos="0 -0.0378 -0.0256" mass="0.221432" diaginertia="0.00024 0.00024 0.00011"/>
              <joint name="joint4" class="jaco_small"/>
              <geom class="jaco_visual" mesh="jaco_wrist"/>
              <geom name="link4_collision" class="jaco_collision" type="capsule" size="0.03"
                    fromto="0 -0.005 -0.02 0 -0.025 -0.055"/>
              <body name="link5" pos="0 -0.03703 -0.06414" quat="0 0 0.5 0.866025" gravcomp="1">
                <inertial pos="0 -0.0378 -0.0256" mass="0.221432" diaginertia="0.00024 0.00024 0.00011"/>
                <joint name="joint5" class="jaco_small"/>
                <geom class="jaco_visual" mesh="jaco_wrist"/>
                <geom name="link5_collision" class="jaco_collision" type="capsule" size="0.03"
                      fromto="0 -0.005 -0.02 0 -0.025 -0.055"/>
                <body name="hand" pos="0 -0.03703 -0.06414" quat="0 0 0.5 0.866025" gravcomp="1">
                  <inertial pos="0 0 -0.06" mass="0.54719" diaginertia="0.0012 0.0012 0.0006"/>
                  <joint name="joint6" class="jaco_small"/>
                  <geom class="jaco_visual" mesh="jaco_hand_main" material="jaco_ring"/>
                  <geom class="jaco_visual" mesh="jaco_hand_insert"/>
                  <geom name="hand_collision" class="jaco_collision" type="capsule" size="0.04"
                        fromto="0 0 -0.01 0 0 -0.085"/>
                  <site name="ee" pos="0 0 -0.1687" quat="0 0.7071068 0.7071068 0" size="0.01"
                        rgba="0.2 0.8 0.2 0.6" group="4"/>
                  <!-- Red calibration marker (thesis 4.2) at the tool point, held between the
                       fingers: a site, so no mass, inertia or contact; group 5 is hidden
                       unless a camera capture shows it. -->
                  <site name="calibration_marker" type="sphere" pos="0 0 -0.1687" size="0.015"
                        rgba="0.9 0.05 0.05 1" group="5"/>
                  <body name="finger1" pos="0.00279 0.03126 -0.11467"
                        quat="0.24396 -0.63159 -0.38818 0.62521" gravcomp="1">
                    <inertial pos="0.022 0 0" mass="0.0255204" diaginertia="1.2e-6 6e-6 6e-6"/>
                    <joint name="finger1" class="jaco_finger"/>
                    <geom class="jaco_visual" mesh="jaco_finger_proximal"/>
                    <geom name="finger1_collision" class="jaco_collision" type="capsule"
                          size="0.009" fromto="0.005 -0.004 0 0.038 -0.008 0"/>
                    <body name="finger1_tip" pos="0.044 -0.003 0">
                      <inertial pos="0.018 0 0" mass="0.0132655" diaginertia="5e-7 3e-6 3e-6"/>
                      <geom class="jaco_visual" mesh="jaco_finger_distal"/>
                      <geom name="finger1_tip_collision" class="jaco_collision" type="capsule"
                            size="0.008" fromto="0.004 -0.003 0 0.03 -0.006 0"/>
                    </body>
                  </body>
                  <body name="finger2" pos="-0.02226 -0.02707 -0.11482"
                        quat="0.601679 -0.254671 0.659653 -0.37146" gravcomp="1">
                    <inertial pos="0.022 0 0" mass="0.0255204" diaginertia="1.2e-6 6e-6 6e-6"/>
                    <joint name="finger2" class="jaco_finger"/>
                    <geom class="jaco_visual" mesh="jaco_finger_proximal"/>
                    <geom name="finger2_collision" class="jaco_collision" type="capsule"
                          size="0.009" fromto="0.005 -0.004 0 0.038 -0.008 0"/>
                    <body name="finger2_tip" pos="0.044 -0.003 0">
                      <inertial pos="0.018 0 0" mass="0.0132655" diaginertia="5e-7 3e-6 3e-6"/>
                      <geom class="jaco_visual" mesh="jaco_finger_distal"/>
                      <geom name="finger2_tip_collision" class="jaco_collision" type="capsule"
                            size="0.008" fromto="0.004 -0.003 0 0.03 -0.006 0"/>
                    </body>
                  </body>
                  <body name="finger3" pos="0.02226 -0.02707 -0.11482"
                        quat="0.659653 -0.37146 0.601679 -0.254671" gravcomp="1">
                    <inertial pos="0.022 0 0" mass="0.0255204" diaginertia="1.2e-6 6e-6 6e-6"/>
                    <joint name="finger3" class="jaco_finger"/>
                    <geom class="jaco_visual" mesh="jaco_finger_proximal"/>
                    <geom name="finger3_collision" class="jaco_collision" type="capsule"
                          size="0.009" fromto="0.005 -0.004 0 0.038 -0.008 0"/>
                    <body name="finger3_tip" pos="0.044 -0.003 0">
                      <inertial pos="0.018 0 0" mass="0.0132655" diaginertia="5e-7 3e-6 3e-6"/>
                      <geom class="jaco_visual" mesh="jaco_finger_distal"/>
                      <geom name="finger3_tip_collision" class="jaco_collision" type="capsule"
                            size="0.008" fromto="0.004 -0.003 0 0.03 -0.006 0"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="base" body2="link1"/>
    <exclude body1="link4" body2="hand"/>
    <exclude body1="hand" body2="finger1_tip"/>
    <exclude body1="hand" body2="finger2_tip"/>
    <exclude body1="hand" body2="finger3_tip"/>
    <exclude body1="finger1" body2="finger2"/>
    <exclude body1="finger1" body2="finger3"/>
    <exclude body1="finger2" body2="finger3"/>
  </contact>

  <actuator>
    <velocity name="joint1" joint="joint1" class="jaco_big"/>
    <velocity name="joint2" joint="joint2" class="jaco_big"/>
    <velocity name="joint3" joint="joint3" class="jaco_big"/>
    <velocity name="joint4" joint="joint4" class="jaco_small"/>
    <velocity name="joint5" joint="joint5" class="jaco_small"/>
    <velocity name="joint6" joint="joint6" class="jaco_small"/>
    <velocity name="finger1" joint="finger1" class="jaco_finger"/>
    <velocity name="finger2" joint="finger2" class="jaco_finger"/>
    <velocity name="finger3" joint="finger3" class="jaco_finger"/>
  </actuator>
</mujoco>
