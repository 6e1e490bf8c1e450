<mujoco model="jaco_place">
  <include file="scene_pickup.xml"/>
  <worldbody>
    <site name="place_target" type="cylinder" size="0.04 0.0005" pos="0 -0.6 0.0005" rgba="0.1 0.8 0.2 0.6"/>
  </worldbody>
</mujoco>
