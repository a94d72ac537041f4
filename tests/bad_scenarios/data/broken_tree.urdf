<?xml version="1.0"?>
<!-- A URDF whose joint names a child link that does not exist: urdfdom cannot build its tree.
     Used by tests/bad_scenarios/urdf_broken_tree.toml. -->
<robot name="broken_tree">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="missing_link"/>
    <axis xyz="0 1 0"/>
    <limit effort="1" lower="-1" upper="1" velocity="1"/>
  </joint>
</robot>
