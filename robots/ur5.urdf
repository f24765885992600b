<?xml version="1.0"?>
<!-- UR5 (CB3) kinematic model from its standard DH table: d1 0.089159, a2 -0.425, a3 -0.39225,
     d4 0.10915, d5 0.09465, d6 0.0823 m, alpha [pi/2, 0, 0, pi/2, -pi/2, 0]. Joint i+1 sits at
     Tz(d_i) Tx(a_i) Rx(alpha_i) of link i, so FK equals the DH product exactly. Velocity limit 180 deg/s. -->
<robot name="ur5">
  <link name="base_link"/>
  <link name="shoulder_pan_link"/>
  <joint name="shoulder_pan_joint" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="shoulder_pan_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>
  <link name="shoulder_lift_link"/>
  <joint name="shoulder_lift_joint" type="revolute">
    <origin xyz="0 0 0.089159" rpy="1.5707963267948966 0 0"/>
    <parent link="shoulder_pan_link"/>
    <child link="shoulder_lift_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>
  <link name="elbow_link"/>
  <joint name="elbow_joint" type="revolute">
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <parent link="shoulder_lift_link"/>
    <child link="elbow_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>
  <link name="wrist_1_link"/>
  <joint name="wrist_1_joint" type="revolute">
    <origin xyz="-0.39225 0 0" rpy="0 0 0"/>
    <parent link="elbow_link"/>
    <child link="wrist_1_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>
  <link name="wrist_2_link"/>
  <joint name="wrist_2_joint" type="revolute">
    <origin xyz="0 0 0.10915" rpy="1.5707963267948966 0 0"/>
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>
  <link name="wrist_3_link"/>
  <joint name="wrist_3_joint" type="revolute">
    <origin xyz="0 0 0.09465" rpy="-1.5707963267948966 0 0"/>
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>
  <link name="flange"/>
  <joint name="flange_joint" type="fixed">
    <origin xyz="0 0 0.0823" rpy="0 0 0"/>
    <parent link="wrist_3_link"/>
    <child link="flange"/>
  </joint>
</robot>
