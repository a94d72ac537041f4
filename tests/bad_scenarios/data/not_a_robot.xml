<?xml version="1.0"?>
<!-- Well-formed XML that is not a URDF (its root is not <robot>).
     Used by tests/bad_scenarios/urdf_not_a_robot.toml. -->
<mujoco model="not_a_robot">
  <worldbody/>
</mujoco>
