<?xml version="1.0"?>
<!-- TurtleBot3 Waffle from primitives, numbers from turtlebot3_description
     (turtlebot3_waffle.urdf): base box, two wheels, two casters, LDS-01, camera.
     base_footprint is the root with its inertial frame at its origin, so
     PyBullet's base pose is the footprint pose (the frame Nav2 tracks). -->
<robot name="turtlebot3_waffle">
  <material name="dark"><color rgba="0.25 0.25 0.28 1"/></material>
  <material name="grey"><color rgba="0.6 0.6 0.62 1"/></material>
  <material name="black"><color rgba="0.05 0.05 0.05 1"/></material>

  <link name="base_footprint">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
  </link>

  <joint name="base_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.010" rpy="0 0 0"/>
  </joint>

  <link name="base_link">
    <visual>
      <origin xyz="-0.064 0 0.047"/>
      <geometry><box size="0.266 0.266 0.094"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="-0.064 0 0.047"/>
      <geometry><box size="0.266 0.266 0.094"/></geometry>
    </collision>
    <inertial>
      <origin xyz="-0.064 0 0.047"/>
      <mass value="1.3729"/>
      <inertia ixx="0.0091" ixy="0" ixz="0" iyy="0.0091" iyz="0" izz="0.0162"/>
    </inertial>
  </link>

  <joint name="wheel_left_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_left_link"/>
    <origin xyz="0 0.144 0.023" rpy="-1.5707963 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="wheel_left_link">
    <visual><geometry><cylinder radius="0.033" length="0.018"/></geometry><material name="black"/></visual>
    <collision><geometry><cylinder radius="0.033" length="0.018"/></geometry></collision>
    <inertial>
      <mass value="0.0285"/>
      <inertia ixx="1.1e-5" ixy="0" ixz="0" iyy="1.1e-5" iyz="0" izz="2.0e-5"/>
    </inertial>
  </link>

  <joint name="wheel_right_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_right_link"/>
    <origin xyz="0 -0.144 0.023" rpy="-1.5707963 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="wheel_right_link">
    <visual><geometry><cylinder radius="0.033" length="0.018"/></geometry><material name="black"/></visual>
    <collision><geometry><cylinder radius="0.033" length="0.018"/></geometry></collision>
    <inertial>
      <mass value="0.0285"/>
      <inertia ixx="1.1e-5" ixy="0" ixz="0" iyy="1.1e-5" iyz="0" izz="2.0e-5"/>
    </inertial>
  </link>

  <joint name="caster_back_left_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_back_left_link"/>
    <origin xyz="-0.177 0.064 -0.004"/>
  </joint>
  <link name="caster_back_left_link">
    <collision><geometry><sphere radius="0.006"/></geometry></collision>
    <inertial><mass value="0.005"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>
  </link>

  <joint name="caster_back_right_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_back_right_link"/>
    <origin xyz="-0.177 -0.064 -0.004"/>
  </joint>
  <link name="caster_back_right_link">
    <collision><geometry><sphere radius="0.006"/></geometry></collision>
    <inertial><mass value="0.005"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>
  </link>

  <joint name="scan_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base_scan"/>
    <origin xyz="-0.064 0 0.122"/>
  </joint>
  <link name="base_scan">
    <visual><geometry><cylinder radius="0.035" length="0.03"/></geometry><material name="grey"/></visual>
    <inertial><mass value="0.114"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
  </link>

  <joint name="camera_joint" type="fixed">
    <parent link="base_link"/>
    <child link="camera_link"/>
    <origin xyz="0.064 -0.065 0.094"/>
  </joint>
  <link name="camera_link">
    <visual><geometry><box size="0.015 0.13 0.022"/></geometry><material name="grey"/></visual>
    <inertial><mass value="0.01"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>
  </link>
</robot>
