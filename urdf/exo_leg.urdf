<?xml version="1.0"?>
<!-- GENERATED FILE: do not edit by hand.
     Regenerate with: exo urdf
     Parameters: urdf/default.toml
     Subject: default (75 kg, 1.75 m)
     Frames: x forward, y left, z up; q = 0 is the leg hanging straight down.
     Hip flexion positive about -y, knee flexion positive about +y (SI units, radians). -->
<robot name="exo_leg">
  <link name="pelvis">
    <visual>
      <geometry><sphere radius="0.07"/></geometry>
      <material name="frame"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
  </link>
  <joint name="hip_flexion" type="revolute">
    <parent link="pelvis"/>
    <child link="thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.174532925199" upper="1.91986217719" effort="33.8" velocity="7.12"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="thigh">
    <inertial>
      <origin xyz="0 0 -0.190436458333" rpy="0 0 0"/>
      <mass value="9"/>
      <inertia ixx="0.167848127904" ixy="0" ixz="0" iyy="0.167848127904" iyz="0" izz="0.0167848127904"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.214375" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.42875"/></geometry>
      <material name="shell"><color rgba="0.2 0.45 0.8 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.214375" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.42875"/></geometry>
    </collision>
  </link>
  <joint name="knee_flexion" type="revolute">
    <parent link="thigh"/>
    <child link="shank"/>
    <origin xyz="0 0 -0.42875" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="2.35619449019" effort="30.6" velocity="7.86"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="shank">
    <inertial>
      <origin xyz="0 0 -0.25269770852" rpy="0 0 0"/>
      <mass value="5.575"/>
      <inertia ixx="0.163884780012" ixy="0" ixz="0" iyy="0.163884780012" iyz="0" izz="0.0163884780012"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.21525" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.4305"/></geometry>
      <material name="shell"><color rgba="0.2 0.45 0.8 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.21525" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.4305"/></geometry>
    </collision>
  </link>
  <joint name="ankle_fixed" type="fixed">
    <parent link="shank"/>
    <child link="ankle"/>
    <origin xyz="0 0 -0.4305" rpy="0 0 0"/>
  </joint>
  <link name="ankle"/>
  <transmission name="hip_flexion_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="hip_flexion">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="hip_motor">
      <mechanicalReduction>4.9</mechanicalReduction>
    </actuator>
  </transmission>
  <transmission name="knee_flexion_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="knee_flexion">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="knee_motor">
      <mechanicalReduction>4.44</mechanicalReduction>
    </actuator>
  </transmission>
</robot>
