<?xml version="1.0"?>
<robot name="archimede_low_grousers">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="1.61" />
      <inertia ixx="0.0076341" ixy="0" ixz="0" iyy="0.0143424" iyz="0" izz="0.0174417" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.3 0.2 0.13" />
      </geometry>
      <material name="body">
        <color rgba="0.80 0.80 0.78 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.3 0.2 0.13" />
      </geometry>
    </collision>
  </link>
  <link name="left_leg">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.78" />
      <inertia ixx="0.000208" ixy="0" ixz="0" iyy="0.037648" iyz="0" izz="0.037648" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.76 0.04 0.04" />
      </geometry>
      <material name="leg">
        <color rgba="0.25 0.27 0.30 1" />
      </material>
    </visual>
  </link>
  <joint name="left_bogie_joint" type="revolute">
    <parent link="base_link" />
    <child link="left_leg" />
    <origin xyz="0 0.2215 0" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit lower="-0.35" upper="0.35" effort="0" velocity="10" />
    <dynamics damping="0" friction="0" />
  </joint>
  <link name="fl_steer_link">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0" />
      <mass value="0.15" />
      <inertia ixx="0.0001113" ixy="0" ixz="0" iyy="0.0001113" iyz="0" izz="0.0000625" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.04" rpy="0 0 0" />
      <geometry>
        <box size="0.05 0.05 0.08" />
      </geometry>
      <material name="steer">
        <color rgba="0.10 0.35 0.75 1" />
      </material>
    </visual>
  </link>
  <joint name="fl_steer_joint" type="revolute">
    <parent link="left_leg" />
    <child link="fl_steer_link" />
    <origin xyz="0.36 0 -0.02" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-1.6057029" upper="0.5875145" effort="4.1" velocity="4.8" />
    <dynamics damping="0" friction="0" />
  </joint>
  <link name="fl_wheel_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.25" />
      <inertia ixx="0.0005266" ixy="0" ixz="0" iyy="0.0009031" iyz="0" izz="0.0005266" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0" />
      <geometry>
        <cylinder radius="0.085" length="0.06" />
      </geometry>
      <material name="wheel">
        <color rgba="0.08 0.08 0.08 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.085" />
      </geometry>
    </collision>
  </link>
  <joint name="fl_wheel_joint" type="continuous">
    <parent link="fl_steer_link" />
    <child link="fl_wheel_link" />
    <origin xyz="0 0 -0.18" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="4.1" velocity="4.8" />
    <dynamics damping="0" friction="0" />
  </joint>
  <link name="rl_steer_link">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0" />
      <mass value="0.15" />
      <inertia ixx="0.0001113" ixy="0" ixz="0" iyy="0.0001113" iyz="0" izz="0.0000625" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.04" rpy="0 0 0" />
      <geometry>
        <box size="0.05 0.05 0.08" />
      </geometry>
      <material name="steer">
        <color rgba="0.10 0.35 0.75 1" />
      </material>
    </visual>
  </link>
  <joint name="rl_steer_joint" type="revolute">
    <parent link="left_leg" />
    <child link="rl_steer_link" />
    <origin xyz="-0.36 0 -0.02" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-0.5875145" upper="1.6057029" effort="4.1" velocity="4.8" />
    <dynamics damping="0" friction="0" />
  </joint>
  <link name="rl_wheel_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.25" />
      <inertia ixx="0.0005266" ixy="0" ixz="0" iyy="0.0009031" iyz="0" izz="0.0005266" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0" />
      <geometry>
        <cylinder radius="0.085" length="0.06" />
      </geometry>
      <material name="wheel">
        <color rgba="0.08 0.08 0.08 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.085" />
      </geometry>
    </collision>
  </link>
  <joint name="rl_wheel_joint" type="continuous">
    <parent link="rl_steer_link" />
    <child link="rl_wheel_link" />
    <origin xyz="0 0 -0.18" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="4.1" velocity="4.8" />
    <dynamics damping="0" friction="0" />
  </joint>
  <link name="right_leg">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.78" />
      <inertia ixx="0.000208" ixy="0" ixz="0" iyy="0.037648" iyz="0" izz="0.037648" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.76 0.04 0.04" />
      </geometry>
      <material name="leg">
        <color rgba="0.25 0.27 0.30 1" />
      </material>
    </visual>
  </link>
  <joint name="right_bogie_joint" type="revolute">
    <parent link="base_link" />
    <child link="right_leg" />
    <origin xyz="0 -0.2215 0" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit lower="-0.35" upper="0.35" effort="0" velocity="10" />
    <dynamics damping="0" friction="0" />
  </joint>
  <link name="fr_steer_link">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0" />
      <mass value="0.15" />
      <inertia ixx="0.0001113" ixy="0" ixz="0" iyy="0.0001113" iyz="0" izz="0.0000625" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.04" rpy="0 0 0" />
      <geometry>
        <box size="0.05 0.05 0.08" />
      </geometry>
      <material name="steer">
        <color rgba="0.10 0.35 0.75 1" />
      </material>
    </visual>
  </link>
  <joint name="fr_steer_joint" type="revolute">
    <parent link="right_leg" />
    <child link="fr_steer_link" />
    <origin xyz="0.36 0 -0.02" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-0.5875145" upper="1.6057029" effort="4.1" velocity="4.8" />
    <dynamics damping="0" friction="0" />
  </joint>
  <link name="fr_wheel_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.25" />
      <inertia ixx="0.0005266" ixy="0" ixz="0" iyy="0.0009031" iyz="0" izz="0.0005266" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0" />
      <geometry>
        <cylinder radius="0.085" length="0.06" />
      </geometry>
      <material name="wheel">
        <color rgba="0.08 0.08 0.08 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.085" />
      </geometry>
    </collision>
  </link>
  <joint name="fr_wheel_joint" type="continuous">
    <parent link="fr_steer_link" />
    <child link="fr_wheel_link" />
    <origin xyz="0 0 -0.18" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="4.1" velocity="4.8" />
    <dynamics damping="0" friction="0" />
  </joint>
  <link name="rr_steer_link">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0" />
      <mass value="0.15" />
      <inertia ixx="0.0001113" ixy="0" ixz="0" iyy="0.0001113" iyz="0" izz="0.0000625" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.04" rpy="0 0 0" />
      <geometry>
        <box size="0.05 0.05 0.08" />
      </geometry>
      <material name="steer">
        <color rgba="0.10 0.35 0.75 1" />
      </material>
    </visual>
  </link>
  <joint name="rr_steer_joint" type="revolute">
    <parent link="right_leg" />
    <child link="rr_steer_link" />
    <origin xyz="-0.36 0 -0.02" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-1.6057029" upper="0.5875145" effort="4.1" velocity="4.8" />
    <dynamics damping="0" friction="0" />
  </joint>
  <link name="rr_wheel_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.25" />
      <inertia ixx="0.0005266" ixy="0" ixz="0" iyy="0.0009031" iyz="0" izz="0.0005266" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0" />
      <geometry>
        <cylinder radius="0.085" length="0.06" />
      </geometry>
      <material name="wheel">
        <color rgba="0.08 0.08 0.08 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.085" />
      </geometry>
    </collision>
  </link>
  <joint name="rr_wheel_joint" type="continuous">
    <parent link="rr_steer_link" />
    <child link="rr_wheel_link" />
    <origin xyz="0 0 -0.18" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit effort="4.1" velocity="4.8" />
    <dynamics damping="0" friction="0" />
  </joint>
</robot>
