<?xml version="1.0"?>
<!--
  The paper's simulated hexarotor (section 3.2): a fully-actuated rigid body with six
  fixed-tilt rotors pointing in different directions, Crazyflie-sized.

  hamnav reads this file with urdf-rs (hamnav_sim::Hexarotor::from_urdf_file):
  - the mass and inertia of every link rigidly attached to the root link are combined into
    the rigid body M = diag(m I, J); only base_link has an <inertial> here, so
    m = 0.027 kg and J = 1e-5 diag(2.4, 2.4, 3.2) kg m^2 about the centre of mass;
  - every link whose name contains "rotor" or "prop" is a rotor: its joint origin is the
    rotor centre and the z axis of its frame is the thrust direction;
  - a rotor's propeller radius is the radius of the cylinder in its link (0.0225 m here);
  - the collision radius is the radius of the sphere about the centre of mass that bounds
    every <collision> shape and every rotor disc: arm 0.04 m + propeller 0.0225 m = 0.0625 m,
    set by the rotor discs (base_link's collision sphere, 0.04 m, lies inside it).

  Rotor i sits on an arm at yaw i * 60 deg, is tilted about its arm by +/-20 deg
  (alternating) and outward by 10 deg (rpy = (+/-20 deg, 10 deg, i * 60 deg)), so the six
  thrust axes all point in different directions and span every force and torque.
-->
<robot name="hexarotor">
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="prop"><color rgba="0.2 0.2 0.2 0.6"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.027"/>
      <inertia ixx="2.4e-5" ixy="0" ixz="0" iyy="2.4e-5" iyz="0" izz="3.2e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.015" length="0.01"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
  </link>

  <link name="rotor_0">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0225" length="0.004"/></geometry>
      <material name="prop"/>
    </visual>
  </link>
  <joint name="arm_0" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_0"/>
    <origin xyz="0.04 0 0" rpy="0.3490658503988659 0.17453292519943295 0"/>
  </joint>

  <link name="rotor_1">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0225" length="0.004"/></geometry>
      <material name="prop"/>
    </visual>
  </link>
  <joint name="arm_1" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_1"/>
    <origin xyz="0.02 0.034641016151377546 0" rpy="-0.3490658503988659 0.17453292519943295 1.0471975511965976"/>
  </joint>

  <link name="rotor_2">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0225" length="0.004"/></geometry>
      <material name="prop"/>
    </visual>
  </link>
  <joint name="arm_2" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_2"/>
    <origin xyz="-0.02 0.034641016151377546 0" rpy="0.3490658503988659 0.17453292519943295 2.0943951023931953"/>
  </joint>

  <link name="rotor_3">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0225" length="0.004"/></geometry>
      <material name="prop"/>
    </visual>
  </link>
  <joint name="arm_3" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_3"/>
    <origin xyz="-0.04 0 0" rpy="-0.3490658503988659 0.17453292519943295 3.141592653589793"/>
  </joint>

  <link name="rotor_4">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0225" length="0.004"/></geometry>
      <material name="prop"/>
    </visual>
  </link>
  <joint name="arm_4" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_4"/>
    <origin xyz="-0.02 -0.034641016151377546 0" rpy="0.3490658503988659 0.17453292519943295 4.1887902047863905"/>
  </joint>

  <link name="rotor_5">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0225" length="0.004"/></geometry>
      <material name="prop"/>
    </visual>
  </link>
  <joint name="arm_5" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_5"/>
    <origin xyz="0.02 -0.034641016151377546 0" rpy="-0.3490658503988659 0.17453292519943295 5.235987755982989"/>
  </joint>
</robot>
