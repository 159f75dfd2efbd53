<?xml version="1.0"?>
<!--
  panda7: a 7-DoF arm with the kinematics and joint limits of the Franka Emika Panda, written for qphybrid
  (no meshes, no collision geometry). Sources:
  - kinematics: the Panda's modified (Craig) Denavit-Hartenberg table, Franka Control Interface documentation,
    "Robot and interface specifications" (a, d, alpha, theta of joints 1-7 and the flange d = 0.107 m);
    each joint origin below is Rot_x(alpha_{i-1}) Trans_x(a_{i-1}) Trans_z(d_i) of that table;
  - joint position, velocity and torque limits: the same page (its "limits in the joint space" table);
  - link masses: rounded from Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca, "Dynamic identification of the
    Franka Emika Panda robot with retrieval of feasible parameters using penalty-based optimization",
    IEEE RA-L 4(4), 2019; the centres of mass and inertias are solid-cylinder approximations made here,
    NOT identified values: use this arm for tests and demos, not to control a real Panda;
  - the hand: -45 deg about the flange z axis, two prismatic fingers (finger_joint2 mimics finger_joint1),
    and the tool centre point "tcp" 0.1034 m along the hand z axis.
-->
<robot name="panda7">
  <link name="link0">
    <inertial>
      <origin xyz="-0.04 0 0.06" rpy="0 0 0"/>
      <mass value="0.63"/>
      <inertia ixx="0.001764" ixy="0" ixz="0" iyy="0.001764" iyz="0" izz="0.002016"/>
    </inertial>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0 -0.03 -0.12" rpy="0 0 0"/>
      <mass value="4.97"/>
      <inertia ixx="0.0433632" ixy="0" ixz="0" iyy="0.0433632" iyz="0" izz="0.0121765"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="link0"/>
    <child link="link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87.0"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0 -0.1 0.03" rpy="0 0 0"/>
      <mass value="0.65"/>
      <inertia ixx="0.00275167" ixy="0" ixz="0" iyy="0.00117" iyz="0" izz="0.00275167"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" velocity="2.175" effort="87.0"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.04 0.02 -0.07" rpy="0 0 0"/>
      <mass value="3.23"/>
      <inertia ixx="0.0197299" ixy="0" ixz="0" iyy="0.0197299" iyz="0" izz="0.005814"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87.0"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="-0.05 0.1 0.03" rpy="0 0 0"/>
      <mass value="3.59"/>
      <inertia ixx="0.0219289" ixy="0" ixz="0" iyy="0.006462" iyz="0" izz="0.0219289"/>
    </inertial>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" velocity="2.175" effort="87.0"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0 0.04 -0.11" rpy="0 0 0"/>
      <mass value="1.23"/>
      <inertia ixx="0.00999375" ixy="0" ixz="0" iyy="0.00999375" iyz="0" izz="0.0015375"/>
    </inertial>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12.0"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0.06 -0.01 0.01" rpy="0 0 0"/>
      <mass value="1.67"/>
      <inertia ixx="0.0020875" ixy="0" ixz="0" iyy="0.004175" iyz="0" izz="0.004175"/>
    </inertial>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" velocity="2.61" effort="12.0"/>
  </joint>
  <link name="link7">
    <inertial>
      <origin xyz="0.01 0.01 0.08" rpy="0 0 0"/>
      <mass value="0.74"/>
      <inertia ixx="0.001184" ixy="0" ixz="0" iyy="0.001184" iyz="0" izz="0.000592"/>
    </inertial>
  </link>
  <joint name="joint7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12.0"/>
  </joint>
  <link name="link8"/>
  <joint name="joint8" type="fixed">
    <parent link="link7"/>
    <child link="link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <link name="hand">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="0.73"/>
      <inertia ixx="0.000845583" ixy="0" ixz="0" iyy="0.0009125" iyz="0" izz="0.000845583"/>
    </inertial>
  </link>
  <joint name="hand_joint" type="fixed">
    <parent link="link8"/>
    <child link="hand"/>
    <origin xyz="0 0 0" rpy="0 0 -0.78539816339744828"/>
  </joint>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed">
    <parent link="hand"/>
    <child link="tcp"/>
    <origin xyz="0 0 0.1034" rpy="0 0 0"/>
  </joint>
  <link name="leftfinger">
    <inertial>
      <origin xyz="0 0.01 0.02" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="3.5e-06" ixy="0" ixz="0" iyy="3.5e-06" iyz="0" izz="7.5e-07"/>
    </inertial>
  </link>
  <link name="rightfinger">
    <inertial>
      <origin xyz="0 -0.01 0.02" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="3.5e-06" ixy="0" ixz="0" iyy="3.5e-06" iyz="0" izz="7.5e-07"/>
    </inertial>
  </link>
  <joint name="finger_joint1" type="prismatic">
    <parent link="hand"/>
    <child link="leftfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.04" velocity="0.2" effort="20"/>
  </joint>
  <joint name="finger_joint2" type="prismatic">
    <parent link="hand"/>
    <child link="rightfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.04" velocity="0.2" effort="20"/>
    <mimic joint="finger_joint1"/>
  </joint>
</robot>
