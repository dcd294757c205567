<?xml version="1.0"?>
<!-- The planar 2-link arm of Table I (Wang, Li, Ge, Lee): m1 = 2.00 kg, m2 = 0.85 kg, l1 = l2 = 0.40 m,
     I1 = I2 = 0.02 kg m^2 about z through the centre of mass. Revolute joints about z; the links lie
     along their x axes. The table names the centre-of-mass distance lc without a value: this file puts
     it at half the link length (0.20 m); toolkit.robot.load_robot(..., com_distance=...) changes it.
     Ixx, Iyy are not in the table and play no role in planar motion; they are chosen so that the
     inertia is physically valid (Ixx + Iyy >= Izz). The frame "ee" is the end-effector at the tip of link 2. -->
<robot name="planar2">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="100" velocity="20"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.20 0 0" rpy="0 0 0"/>
      <mass value="2.00"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.40 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="100" velocity="20"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.20 0 0" rpy="0 0 0"/>
      <mass value="0.85"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/>
    </inertial>
  </link>
  <joint name="ee_joint" type="fixed">
    <parent link="link2"/>
    <child link="ee"/>
    <origin xyz="0.40 0 0" rpy="0 0 0"/>
  </joint>
  <link name="ee"/>
</robot>
