<?xml version="1.0"?>
<!--
  A small dual-arm robot for the workbench's tests, written for this project (boxes and
  cylinders only, no meshes). A fixed torso; a chest on a vertical lift (prismatic); two
  planar arms on the chest, each a shoulder, an elbow and a wrist turning about the
  vertical, the wrist continuous; each hand hangs 14 cm below its wrist, a pad facing the
  box, with a hand frame at the pad's face (the hook while the hand holds the box).

  7 degrees of freedom: the hands' poses are upright (every axis vertical), so each hand
  reaches a position and a yaw (4 numbers), the lift giving both the same height: the
  grasp of an upright box (x, y, z, yaw) leaves the arms' elbows as the only choice.

  Frames: the base at the floor, x forward, z up. With the chest's lift at 0 the hand
  frames are 0.926 m up (the task's resting 10 cm cube on the lab's table, 0.875 m).
  The wrists' zero is turned (rpy) so that the hands' usual grasps have the wrist angle
  near a half turn: a carry that turns the box takes a wrist across +-pi.
-->
<robot name="two_arm">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.45"/>
      <mass value="10.0"/>
      <inertia ixx="0.75" ixy="0" ixz="0" iyy="0.7083" iyz="0" izz="0.1083"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.45"/>
      <geometry><box size="0.2 0.3 0.9"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.45"/>
      <geometry><box size="0.2 0.3 0.9"/></geometry>
    </collision>
  </link>

  <joint name="lift" type="prismatic">
    <parent link="base_link"/>
    <child link="chest"/>
    <origin xyz="0 0 1.066"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.03" upper="0.35" effort="300" velocity="0.3"/>
  </joint>

  <link name="chest">
    <inertial>
      <mass value="2.0"/>
      <inertia ixx="0.04227" ixy="0" ixz="0" iyy="0.003867" iyz="0" izz="0.04493"/>
    </inertial>
    <visual>
      <geometry><box size="0.14 0.5 0.06"/></geometry>
    </visual>
    <collision>
      <geometry><box size="0.14 0.5 0.06"/></geometry>
    </collision>
  </link>

  <!-- The left arm. -->
  <joint name="left_shoulder" type="revolute">
    <parent link="chest"/>
    <child link="left_upper_arm"/>
    <origin xyz="0 0.2 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="40" velocity="1.5"/>
  </joint>

  <link name="left_upper_arm">
    <inertial>
      <origin xyz="0.175 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0002133" ixy="0" ixz="0" iyy="0.01025" iyz="0" izz="0.01025"/>
    </inertial>
    <visual>
      <origin xyz="0.175 0 0"/>
      <geometry><box size="0.39 0.04 0.04"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.175 0 0"/>
      <geometry><box size="0.39 0.04 0.04"/></geometry>
    </collision>
  </link>

  <joint name="left_elbow" type="revolute">
    <parent link="left_upper_arm"/>
    <child link="left_forearm"/>
    <origin xyz="0.35 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="30" velocity="1.5"/>
  </joint>

  <link name="left_forearm">
    <inertial>
      <origin xyz="0.15 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0001021" ixy="0" ixz="0" iyy="0.004868" iyz="0" izz="0.004868"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0"/>
      <geometry><box size="0.34 0.035 0.035"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.15 0 0"/>
      <geometry><box size="0.34 0.035 0.035"/></geometry>
    </collision>
  </link>

  <joint name="left_wrist" type="continuous">
    <parent link="left_forearm"/>
    <child link="left_hand"/>
    <origin xyz="0.3 0 0" rpy="0 0 -3.44"/>
    <axis xyz="0 0 1"/>
    <limit effort="10" velocity="2.0"/>
  </joint>

  <link name="left_hand">
    <inertial>
      <origin xyz="0.003 0 -0.08"/>
      <mass value="0.3"/>
      <inertia ixx="0.00068" ixy="0" ixz="0" iyy="0.00066" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <geometry><cylinder radius="0.025" length="0.04"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 -0.075"/>
      <geometry><box size="0.02 0.03 0.15"/></geometry>
    </visual>
    <visual>
      <origin xyz="0.007 0 -0.14"/>
      <geometry><box size="0.012 0.05 0.05"/></geometry>
    </visual>
    <collision>
      <geometry><cylinder radius="0.025" length="0.04"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 -0.075"/>
      <geometry><box size="0.02 0.03 0.15"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.007 0 -0.14"/>
      <geometry><box size="0.012 0.05 0.05"/></geometry>
    </collision>
  </link>

  <!-- The hand frame: at the pad's face, its +y axis out of the box's face, z up. -->
  <joint name="left_grip_joint" type="fixed">
    <parent link="left_hand"/>
    <child link="left_grip"/>
    <origin xyz="0.012 0 -0.14" rpy="0 0 1.5707963267948966"/>
  </joint>
  <link name="left_grip"/>

  <!-- The right arm: the left one mirrored. -->
  <joint name="right_shoulder" type="revolute">
    <parent link="chest"/>
    <child link="right_upper_arm"/>
    <origin xyz="0 -0.2 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="40" velocity="1.5"/>
  </joint>

  <link name="right_upper_arm">
    <inertial>
      <origin xyz="0.175 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0002133" ixy="0" ixz="0" iyy="0.01025" iyz="0" izz="0.01025"/>
    </inertial>
    <visual>
      <origin xyz="0.175 0 0"/>
      <geometry><box size="0.39 0.04 0.04"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.175 0 0"/>
      <geometry><box size="0.39 0.04 0.04"/></geometry>
    </collision>
  </link>

  <joint name="right_elbow" type="revolute">
    <parent link="right_upper_arm"/>
    <child link="right_forearm"/>
    <origin xyz="0.35 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="30" velocity="1.5"/>
  </joint>

  <link name="right_forearm">
    <inertial>
      <origin xyz="0.15 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0001021" ixy="0" ixz="0" iyy="0.004868" iyz="0" izz="0.004868"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0"/>
      <geometry><box size="0.34 0.035 0.035"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.15 0 0"/>
      <geometry><box size="0.34 0.035 0.035"/></geometry>
    </collision>
  </link>

  <joint name="right_wrist" type="continuous">
    <parent link="right_forearm"/>
    <child link="right_hand"/>
    <origin xyz="0.3 0 0" rpy="0 0 -2.24"/>
    <axis xyz="0 0 1"/>
    <limit effort="10" velocity="2.0"/>
  </joint>

  <link name="right_hand">
    <inertial>
      <origin xyz="0.003 0 -0.08"/>
      <mass value="0.3"/>
      <inertia ixx="0.00068" ixy="0" ixz="0" iyy="0.00066" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <geometry><cylinder radius="0.025" length="0.04"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 -0.075"/>
      <geometry><box size="0.02 0.03 0.15"/></geometry>
    </visual>
    <visual>
      <origin xyz="0.007 0 -0.14"/>
      <geometry><box size="0.012 0.05 0.05"/></geometry>
    </visual>
    <collision>
      <geometry><cylinder radius="0.025" length="0.04"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 -0.075"/>
      <geometry><box size="0.02 0.03 0.15"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.007 0 -0.14"/>
      <geometry><box size="0.012 0.05 0.05"/></geometry>
    </collision>
  </link>

  <joint name="right_grip_joint" type="fixed">
    <parent link="right_hand"/>
    <child link="right_grip"/>
    <origin xyz="0.012 0 -0.14" rpy="0 0 1.5707963267948966"/>
  </joint>
  <link name="right_grip"/>
</robot>
