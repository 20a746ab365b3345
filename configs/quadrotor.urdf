<?xml version="1.0"?>
<!--
  A Crazyflie-class quadrotor: four rotors in an X, every thrust along body z, so the input
  matrix is 6 x 4 and the robot is under-actuated (it cannot hold an arbitrary attitude while
  translating). hamnav reads it with hamnav_sim::Hexarotor::from_urdf_file (the reading rules
  are in configs/hexarotor.urdf and crates/hamnav-sim/src/robot.rs).

  Sources:
  - mass 0.027 kg, inertia diag(1.4e-5, 1.4e-5, 2.17e-5) kg m^2, propeller radius 0.0231 m
    and the drag torque-to-thrust ratio km / kf = 7.94e-12 / 3.16e-10 = 0.0251 m: the
    Crazyflie 2.x model `cf2x.urdf` of gym-pybullet-drones (Panerati et al., 2021), the
    PyBullet simulator the authors' quadrotor data come from, whose values follow
    J. Foerster, "System identification of the Crazyflie 2.0 nano quadrocopter", BSc thesis,
    ETH Zurich, 2015;
  - arm 0.046 m (centre of mass to rotor hub): half the Crazyflie 2.x's 92 mm motor-to-motor
    size (Bitcraze's specification; cf2x.urdf uses 0.0397 m);
  - thrust limits (not in URDF; in the configurations that fly it): 0 to 0.1489 N per rotor,
    cf2x.urdf's thrust-to-weight ratio 2.25 over four rotors (2.25 m g / 4).

  Inputs: the four rotor thrusts in N (B = the rotor map, column i = [e3; r_i x e3 - s_i k e3]
  with spin s_i from the joint axis: +z counter-clockwise, -z clockwise, and k = 0.0251 m).
  Collision radius: arm 0.046 m + propeller 0.0231 m = 0.0691 m (the rotor discs).
-->
<robot name="quadrotor">
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="prop"><color rgba="0.2 0.2 0.2 0.6"/></material>
  <rotor_drag torque_per_thrust_m="0.0251"/>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.027"/>
      <inertia ixx="1.4e-5" ixy="0" ixz="0" iyy="1.4e-5" iyz="0" izz="2.17e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.03 0.03 0.01"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.03 0.03 0.01"/></geometry>
    </collision>
  </link>

  <link name="rotor_0">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231" length="0.004"/></geometry>
      <material name="prop"/>
    </visual>
  </link>
  <joint name="arm_0" type="continuous">
    <parent link="base_link"/>
    <child link="rotor_0"/>
    <origin xyz="0.03252691193458119 0.03252691193458118 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="rotor_1">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231" length="0.004"/></geometry>
      <material name="prop"/>
    </visual>
  </link>
  <joint name="arm_1" type="continuous">
    <parent link="base_link"/>
    <child link="rotor_1"/>
    <origin xyz="-0.03252691193458118 0.03252691193458119 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
  </joint>
  <link name="rotor_2">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231" length="0.004"/></geometry>
      <material name="prop"/>
    </visual>
  </link>
  <joint name="arm_2" type="continuous">
    <parent link="base_link"/>
    <child link="rotor_2"/>
    <origin xyz="-0.032526911934581196 -0.03252691193458118 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="rotor_3">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231" length="0.004"/></geometry>
      <material name="prop"/>
    </visual>
  </link>
  <joint name="arm_3" type="continuous">
    <parent link="base_link"/>
    <child link="rotor_3"/>
    <origin xyz="0.032526911934581175 -0.032526911934581196 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
  </joint>
</robot>
