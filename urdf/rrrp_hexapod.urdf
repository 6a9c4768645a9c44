<robot name="rrrp_hexapod">
  <link name="base">
    <visual>
      <origin xyz="0.0 0.0 0.022000000000000002" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.184" length="0.01" />
      </geometry>
    </visual>
  </link>
  <link name="leg1_L1">
    <inertial>
      <origin xyz="0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg1_joint1" type="continuous">
    <parent link="base" />
    <child link="leg1_L1" />
    <origin xyz="0.10706089701741732 -0.11890317207638308 0.027" rpy="-1.5707963267948966 -1.1997635954845962 1.4085617553432979" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg1_L2">
    <inertial>
      <origin xyz="0.0 -0.067 0.0" rpy="0 0 0" />
      <mass value="2.0" />
      <inertia ixx="0.0032" ixy="0.0" ixz="0.0" iyy="0.0021" iyz="0.0" izz="0.0032" />
    </inertial>
    <visual>
      <origin xyz="0.0 -0.067 0.0" rpy="1.5707963267948966 0.0 0.0" />
      <geometry>
        <cylinder radius="0.022" length="0.134" />
      </geometry>
    </visual>
  </link>
  <joint name="leg1_joint2" type="continuous">
    <parent link="leg1_L1" />
    <child link="leg1_L2" />
    <origin xyz="0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg1_L3">
    <inertial>
      <origin xyz="0.0 0.0 0.133" rpy="0 0 0" />
      <mass value="0.43" />
      <inertia ixx="0.00088" ixy="0.0" ixz="0.0" iyy="0.00088" iyz="0.0" izz="3e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.1" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.012" length="0.2" />
      </geometry>
    </visual>
  </link>
  <joint name="leg1_joint3" type="continuous">
    <parent link="leg1_L2" />
    <child link="leg1_L3" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg1_L4">
    <inertial>
      <origin xyz="0.0 0.0 -0.066" rpy="0 0 0" />
      <mass value="0.8" />
      <inertia ixx="0.0014" ixy="0.0" ixz="0.0" iyy="0.0014" iyz="0.0" izz="3.2e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 -0.065" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.007" length="0.13" />
      </geometry>
    </visual>
  </link>
  <joint name="leg1_joint4" type="prismatic">
    <parent link="leg1_L3" />
    <child link="leg1_L4" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0 0 1" />
    <limit lower="0.2" upper="0.28" effort="1000.0" velocity="1.0" />
  </joint>
  <link name="leg1_L5">
    <inertial>
      <origin xyz="-0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="-0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg1_joint5" type="continuous">
    <parent link="leg1_L4" />
    <child link="leg1_L5" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg1_tip" />
  <joint name="leg1_joint6" type="continuous">
    <parent link="leg1_L5" />
    <child link="leg1_tip" />
    <origin xyz="-0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg2_L1">
    <inertial>
      <origin xyz="0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg2_joint1" type="continuous">
    <parent link="base" />
    <child link="leg2_L1" />
    <origin xyz="0.10706089701741732 0.11890317207638308 0.027" rpy="-1.5707963267948966 -1.1997635954845962 -1.4085617553432979" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg2_L2">
    <inertial>
      <origin xyz="0.0 -0.067 0.0" rpy="0 0 0" />
      <mass value="2.0" />
      <inertia ixx="0.0032" ixy="0.0" ixz="0.0" iyy="0.0021" iyz="0.0" izz="0.0032" />
    </inertial>
    <visual>
      <origin xyz="0.0 -0.067 0.0" rpy="1.5707963267948966 0.0 0.0" />
      <geometry>
        <cylinder radius="0.022" length="0.134" />
      </geometry>
    </visual>
  </link>
  <joint name="leg2_joint2" type="continuous">
    <parent link="leg2_L1" />
    <child link="leg2_L2" />
    <origin xyz="0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg2_L3">
    <inertial>
      <origin xyz="0.0 0.0 0.133" rpy="0 0 0" />
      <mass value="0.43" />
      <inertia ixx="0.00088" ixy="0.0" ixz="0.0" iyy="0.00088" iyz="0.0" izz="3e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.1" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.012" length="0.2" />
      </geometry>
    </visual>
  </link>
  <joint name="leg2_joint3" type="continuous">
    <parent link="leg2_L2" />
    <child link="leg2_L3" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg2_L4">
    <inertial>
      <origin xyz="0.0 0.0 -0.066" rpy="0 0 0" />
      <mass value="0.8" />
      <inertia ixx="0.0014" ixy="0.0" ixz="0.0" iyy="0.0014" iyz="0.0" izz="3.2e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 -0.065" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.007" length="0.13" />
      </geometry>
    </visual>
  </link>
  <joint name="leg2_joint4" type="prismatic">
    <parent link="leg2_L3" />
    <child link="leg2_L4" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0 0 1" />
    <limit lower="0.2" upper="0.28" effort="1000.0" velocity="1.0" />
  </joint>
  <link name="leg2_L5">
    <inertial>
      <origin xyz="-0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="-0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg2_joint5" type="continuous">
    <parent link="leg2_L4" />
    <child link="leg2_L5" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg2_tip" />
  <joint name="leg2_joint6" type="continuous">
    <parent link="leg2_L5" />
    <child link="leg2_tip" />
    <origin xyz="-0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg3_L1">
    <inertial>
      <origin xyz="0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg3_joint1" type="continuous">
    <parent link="base" />
    <child link="leg3_L1" />
    <origin xyz="0.04944271909999163 0.15216904260722458 0.027" rpy="-1.5707963267948966 -1.1997635954845962 -2.780228449443093" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg3_L2">
    <inertial>
      <origin xyz="0.0 -0.067 0.0" rpy="0 0 0" />
      <mass value="2.0" />
      <inertia ixx="0.0032" ixy="0.0" ixz="0.0" iyy="0.0021" iyz="0.0" izz="0.0032" />
    </inertial>
    <visual>
      <origin xyz="0.0 -0.067 0.0" rpy="1.5707963267948966 0.0 0.0" />
      <geometry>
        <cylinder radius="0.022" length="0.134" />
      </geometry>
    </visual>
  </link>
  <joint name="leg3_joint2" type="continuous">
    <parent link="leg3_L1" />
    <child link="leg3_L2" />
    <origin xyz="0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg3_L3">
    <inertial>
      <origin xyz="0.0 0.0 0.133" rpy="0 0 0" />
      <mass value="0.43" />
      <inertia ixx="0.00088" ixy="0.0" ixz="0.0" iyy="0.00088" iyz="0.0" izz="3e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.1" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.012" length="0.2" />
      </geometry>
    </visual>
  </link>
  <joint name="leg3_joint3" type="continuous">
    <parent link="leg3_L2" />
    <child link="leg3_L3" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg3_L4">
    <inertial>
      <origin xyz="0.0 0.0 -0.066" rpy="0 0 0" />
      <mass value="0.8" />
      <inertia ixx="0.0014" ixy="0.0" ixz="0.0" iyy="0.0014" iyz="0.0" izz="3.2e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 -0.065" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.007" length="0.13" />
      </geometry>
    </visual>
  </link>
  <joint name="leg3_joint4" type="prismatic">
    <parent link="leg3_L3" />
    <child link="leg3_L4" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0 0 1" />
    <limit lower="0.2" upper="0.28" effort="1000.0" velocity="1.0" />
  </joint>
  <link name="leg3_L5">
    <inertial>
      <origin xyz="-0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="-0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg3_joint5" type="continuous">
    <parent link="leg3_L4" />
    <child link="leg3_L5" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg3_tip" />
  <joint name="leg3_joint6" type="continuous">
    <parent link="leg3_L5" />
    <child link="leg3_tip" />
    <origin xyz="-0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg4_L1">
    <inertial>
      <origin xyz="0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg4_joint1" type="continuous">
    <parent link="base" />
    <child link="leg4_L1" />
    <origin xyz="-0.1565036161174089 0.033265870530841554 0.027" rpy="-1.5707963267948966 -1.1997635954845962 0.6858333470498972" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg4_L2">
    <inertial>
      <origin xyz="0.0 -0.067 0.0" rpy="0 0 0" />
      <mass value="2.0" />
      <inertia ixx="0.0032" ixy="0.0" ixz="0.0" iyy="0.0021" iyz="0.0" izz="0.0032" />
    </inertial>
    <visual>
      <origin xyz="0.0 -0.067 0.0" rpy="1.5707963267948966 0.0 0.0" />
      <geometry>
        <cylinder radius="0.022" length="0.134" />
      </geometry>
    </visual>
  </link>
  <joint name="leg4_joint2" type="continuous">
    <parent link="leg4_L1" />
    <child link="leg4_L2" />
    <origin xyz="0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg4_L3">
    <inertial>
      <origin xyz="0.0 0.0 0.133" rpy="0 0 0" />
      <mass value="0.43" />
      <inertia ixx="0.00088" ixy="0.0" ixz="0.0" iyy="0.00088" iyz="0.0" izz="3e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.1" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.012" length="0.2" />
      </geometry>
    </visual>
  </link>
  <joint name="leg4_joint3" type="continuous">
    <parent link="leg4_L2" />
    <child link="leg4_L3" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg4_L4">
    <inertial>
      <origin xyz="0.0 0.0 -0.066" rpy="0 0 0" />
      <mass value="0.8" />
      <inertia ixx="0.0014" ixy="0.0" ixz="0.0" iyy="0.0014" iyz="0.0" izz="3.2e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 -0.065" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.007" length="0.13" />
      </geometry>
    </visual>
  </link>
  <joint name="leg4_joint4" type="prismatic">
    <parent link="leg4_L3" />
    <child link="leg4_L4" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0 0 1" />
    <limit lower="0.2" upper="0.28" effort="1000.0" velocity="1.0" />
  </joint>
  <link name="leg4_L5">
    <inertial>
      <origin xyz="-0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="-0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg4_joint5" type="continuous">
    <parent link="leg4_L4" />
    <child link="leg4_L5" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg4_tip" />
  <joint name="leg4_joint6" type="continuous">
    <parent link="leg4_L5" />
    <child link="leg4_tip" />
    <origin xyz="-0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg5_L1">
    <inertial>
      <origin xyz="0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg5_joint1" type="continuous">
    <parent link="base" />
    <child link="leg5_L1" />
    <origin xyz="-0.15650361611740893 -0.03326587053084138 0.027" rpy="-1.5707963267948966 -1.199763595484596 -0.6858333470498984" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg5_L2">
    <inertial>
      <origin xyz="0.0 -0.067 0.0" rpy="0 0 0" />
      <mass value="2.0" />
      <inertia ixx="0.0032" ixy="0.0" ixz="0.0" iyy="0.0021" iyz="0.0" izz="0.0032" />
    </inertial>
    <visual>
      <origin xyz="0.0 -0.067 0.0" rpy="1.5707963267948966 0.0 0.0" />
      <geometry>
        <cylinder radius="0.022" length="0.134" />
      </geometry>
    </visual>
  </link>
  <joint name="leg5_joint2" type="continuous">
    <parent link="leg5_L1" />
    <child link="leg5_L2" />
    <origin xyz="0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg5_L3">
    <inertial>
      <origin xyz="0.0 0.0 0.133" rpy="0 0 0" />
      <mass value="0.43" />
      <inertia ixx="0.00088" ixy="0.0" ixz="0.0" iyy="0.00088" iyz="0.0" izz="3e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.1" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.012" length="0.2" />
      </geometry>
    </visual>
  </link>
  <joint name="leg5_joint3" type="continuous">
    <parent link="leg5_L2" />
    <child link="leg5_L3" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg5_L4">
    <inertial>
      <origin xyz="0.0 0.0 -0.066" rpy="0 0 0" />
      <mass value="0.8" />
      <inertia ixx="0.0014" ixy="0.0" ixz="0.0" iyy="0.0014" iyz="0.0" izz="3.2e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 -0.065" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.007" length="0.13" />
      </geometry>
    </visual>
  </link>
  <joint name="leg5_joint4" type="prismatic">
    <parent link="leg5_L3" />
    <child link="leg5_L4" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0 0 1" />
    <limit lower="0.2" upper="0.28" effort="1000.0" velocity="1.0" />
  </joint>
  <link name="leg5_L5">
    <inertial>
      <origin xyz="-0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="-0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg5_joint5" type="continuous">
    <parent link="leg5_L4" />
    <child link="leg5_L5" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg5_tip" />
  <joint name="leg5_joint6" type="continuous">
    <parent link="leg5_L5" />
    <child link="leg5_tip" />
    <origin xyz="-0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg6_L1">
    <inertial>
      <origin xyz="0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg6_joint1" type="continuous">
    <parent link="base" />
    <child link="leg6_L1" />
    <origin xyz="0.04944271909999156 -0.15216904260722458 0.027" rpy="-1.5707963267948966 -1.1997635954845962 2.780228449443093" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg6_L2">
    <inertial>
      <origin xyz="0.0 -0.067 0.0" rpy="0 0 0" />
      <mass value="2.0" />
      <inertia ixx="0.0032" ixy="0.0" ixz="0.0" iyy="0.0021" iyz="0.0" izz="0.0032" />
    </inertial>
    <visual>
      <origin xyz="0.0 -0.067 0.0" rpy="1.5707963267948966 0.0 0.0" />
      <geometry>
        <cylinder radius="0.022" length="0.134" />
      </geometry>
    </visual>
  </link>
  <joint name="leg6_joint2" type="continuous">
    <parent link="leg6_L1" />
    <child link="leg6_L2" />
    <origin xyz="0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg6_L3">
    <inertial>
      <origin xyz="0.0 0.0 0.133" rpy="0 0 0" />
      <mass value="0.43" />
      <inertia ixx="0.00088" ixy="0.0" ixz="0.0" iyy="0.00088" iyz="0.0" izz="3e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.1" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.012" length="0.2" />
      </geometry>
    </visual>
  </link>
  <joint name="leg6_joint3" type="continuous">
    <parent link="leg6_L2" />
    <child link="leg6_L3" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg6_L4">
    <inertial>
      <origin xyz="0.0 0.0 -0.066" rpy="0 0 0" />
      <mass value="0.8" />
      <inertia ixx="0.0014" ixy="0.0" ixz="0.0" iyy="0.0014" iyz="0.0" izz="3.2e-05" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 -0.065" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.007" length="0.13" />
      </geometry>
    </visual>
  </link>
  <joint name="leg6_joint4" type="prismatic">
    <parent link="leg6_L3" />
    <child link="leg6_L4" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
    <axis xyz="0 0 1" />
    <limit lower="0.2" upper="0.28" effort="1000.0" velocity="1.0" />
  </joint>
  <link name="leg6_L5">
    <inertial>
      <origin xyz="-0.005 0.0 0.0" rpy="0 0 0" />
      <mass value="0.155" />
      <inertia ixx="2.5e-05" ixy="0.0" ixz="0.0" iyy="2.6e-05" iyz="0.0" izz="2.6e-05" />
    </inertial>
    <visual>
      <origin xyz="-0.005 0.0 0.0" rpy="0.0 0.0 0.0" />
      <geometry>
        <box size="0.02 0.012 0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg6_joint5" type="continuous">
    <parent link="leg6_L4" />
    <child link="leg6_L5" />
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="leg6_tip" />
  <joint name="leg6_joint6" type="continuous">
    <parent link="leg6_L5" />
    <child link="leg6_tip" />
    <origin xyz="-0.01 0.0 0.0" rpy="1.5707963267948966 0.0 0.0" />
    <axis xyz="0 0 1" />
  </joint>
  <link name="platform">
    <inertial>
      <origin xyz="0.0 0.0 -0.011" rpy="0 0 0" />
      <mass value="3.5" />
      <inertia ixx="0.025" ixy="0.0" ixz="0.0" iyy="0.025" iyz="0.0" izz="0.048" />
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 -0.019999999999999997" rpy="0.0 0.0 0.0" />
      <geometry>
        <cylinder radius="0.14375" length="0.012" />
      </geometry>
    </visual>
  </link>
  <joint name="leg1_tip_to_platform" type="fixed">
    <parent link="leg1_tip" />
    <child link="platform" />
    <origin xyz="-0.026369428380085595 -0.003929971818167989 -0.12486075671889843" rpy="-1.5707963267948966 -1.4085617553432979 1.9418290581051971" />
  </joint>
</robot>
