<?xml version="1.0"?>
<!-- Elfin 3, the stand-in for the Elfin E03: the kinematic chain of hans-robot elfin_robot
     elfin3.urdf.xacro (expanded, meshes and inertia left out), with the rounded angles 1.5708 and
     3.1416 written as exact pi/2 and pi so the wrist axes 4-6 meet in one point. -->
<robot name="elfin3">
  <link name="elfin_base"/>
  <link name="elfin_link1"/>
  <joint name="elfin_joint1" type="revolute">
    <origin xyz="0 0 0.1925" rpy="0 0 0"/>
    <parent link="elfin_base"/>
    <child link="elfin_link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="100" velocity="1.57"/>
  </joint>
  <link name="elfin_link2"/>
  <joint name="elfin_joint2" type="revolute">
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <parent link="elfin_link1"/>
    <child link="elfin_link2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.35" upper="2.35" effort="100" velocity="1.57"/>
  </joint>
  <link name="elfin_link3"/>
  <joint name="elfin_joint3" type="revolute">
    <origin xyz="0 0.266 0" rpy="3.141592653589793 0 1.5707963267948966"/>
    <parent link="elfin_link2"/>
    <child link="elfin_link3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.61" upper="2.61" effort="100" velocity="1.57"/>
  </joint>
  <link name="elfin_link4"/>
  <joint name="elfin_joint4" type="revolute">
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
    <parent link="elfin_link3"/>
    <child link="elfin_link4"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="100" velocity="1.57"/>
  </joint>
  <link name="elfin_link5"/>
  <joint name="elfin_joint5" type="revolute">
    <origin xyz="0 0 0.324" rpy="-1.5707963267948966 0 0"/>
    <parent link="elfin_link4"/>
    <child link="elfin_link5"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.56" upper="2.56" effort="100" velocity="1.57"/>
  </joint>
  <link name="elfin_link6"/>
  <joint name="elfin_joint6" type="revolute">
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <parent link="elfin_link5"/>
    <child link="elfin_link6"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="100" velocity="1.57"/>
  </joint>
  <link name="flange"/>
  <joint name="elfin_end_joint" type="fixed">
    <origin xyz="0 0 0.1565" rpy="0 0 0"/>
    <parent link="elfin_link6"/>
    <child link="flange"/>
  </joint>
</robot>
