<!-- RG6: RoboGrasp's built-in 6-DoF tabletop arm with a parallel-jaw gripper.
     Sized like a UR5e-class industrial arm (0.16 m shoulder, 0.40 + 0.36 m links, spherical
     wrist). Every name used by the code is declared in rg6.yaml, the robot spec; nothing
     outside that spec may assume this file. Base frame: origin on the table top, z up. -->
<mujoco model="rg6">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="rg6">
      <joint armature="0.1" damping="1.0" frictionloss="0.0"/>
      <position kp="2500" kv="150" forcerange="-150 150"/>
      <geom contype="1" conaffinity="1" condim="3" friction="0.8 0.02 0.001" rgba="0.75 0.77 0.8 1"/>
      <default class="rg6_finger">
        <joint damping="5" armature="0.01"/>
        <position kp="1500" kv="30" forcerange="-40 40" ctrlrange="0 0.05"/>
        <geom condim="4" friction="1.5 0.05 0.002" solref="0.004 1" solimp="0.95 0.99 0.001" rgba="0.2 0.2 0.22 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="rg6_base" childclass="rg6">
      <geom name="rg6_base_geom" type="cylinder" size="0.07 0.04" pos="0 0 0.04" rgba="0.25 0.27 0.3 1"/>
      <body name="rg6_shoulder" pos="0 0 0.08" gravcomp="1">
        <inertial pos="0 0 0.04" mass="3.7" diaginertia="0.01 0.01 0.007"/>
        <joint name="rg6_j1_pan" axis="0 0 1" range="-3.1 3.1"/>
        <geom type="cylinder" size="0.06 0.05" pos="0 0 0.04"/>
        <body name="rg6_upper_arm" pos="0 0 0.08" gravcomp="1">
          <inertial pos="0.2 0 0" mass="8.4" diaginertia="0.02 0.13 0.13"/>
          <joint name="rg6_j2_lift" axis="0 1 0" range="-3.1 0.6"/>
          <geom type="cylinder" size="0.06 0.055" quat="0.7071 0.7071 0 0"/>
          <geom type="capsule" size="0.045" fromto="0.0 0 0 0.40 0 0" rgba="0.3 0.55 0.85 1"/>
          <body name="rg6_forearm" pos="0.40 0 0" gravcomp="1">
            <inertial pos="0.18 0 0" mass="2.3" diaginertia="0.005 0.03 0.03"/>
            <joint name="rg6_j3_elbow" axis="0 1 0" range="-0.1 3.0"/>
            <geom type="cylinder" size="0.05 0.05" quat="0.7071 0.7071 0 0"/>
            <geom type="capsule" size="0.035" fromto="0.0 0 0 0.36 0 0" rgba="0.3 0.55 0.85 1"/>
            <body name="rg6_wrist_1" pos="0.36 0 0" gravcomp="1">
              <inertial pos="0 0 0" mass="1.2" diaginertia="0.002 0.002 0.002"/>
              <joint name="rg6_j4_wrist_pitch" axis="0 1 0" range="-3.1 3.1"/>
              <geom type="cylinder" size="0.04 0.045" quat="0.7071 0.7071 0 0"/>
              <body name="rg6_wrist_2" gravcomp="1">
                <inertial pos="0 0 -0.03" mass="1.0" diaginertia="0.002 0.002 0.002"/>
                <joint name="rg6_j5_wrist_yaw" axis="0 0 1" range="-3.1 3.1"/>
                <geom type="cylinder" size="0.035 0.03" pos="0 0 -0.05"/>
                <body name="rg6_wrist_3" gravcomp="1">
                  <inertial pos="0 0 -0.08" mass="0.4" diaginertia="0.001 0.001 0.001"/>
                  <joint name="rg6_j6_wrist_roll" axis="1 0 0" range="-3.1 3.1"/>
                  <geom type="cylinder" size="0.035 0.01" pos="0 0 -0.09" rgba="0.25 0.27 0.3 1"/>
                  <body name="rg6_hand" pos="0 0 -0.10" gravcomp="1">
                    <inertial pos="0 0 -0.03" mass="0.6" diaginertia="0.001 0.001 0.001"/>
                    <geom name="rg6_palm" type="box" size="0.03 0.065 0.02" pos="0 0 -0.02" rgba="0.25 0.27 0.3 1"/>
                    <body name="rg6_finger_left" pos="0 0 -0.04" gravcomp="1">
                      <inertial pos="0 0.01 -0.03" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
                      <joint name="rg6_finger_left_joint" class="rg6_finger" type="slide" axis="0 1 0" range="0 0.05"/>
                      <geom class="rg6_finger" type="box" size="0.01 0.006 0.03" pos="0 0.012 -0.03"/>
                      <geom name="rg6_pad_left" class="rg6_finger" type="box" size="0.01 0.002 0.02" pos="0 0.004 -0.04" rgba="0.9 0.5 0.1 1"/>
                    </body>
                    <body name="rg6_finger_right" pos="0 0 -0.04" gravcomp="1">
                      <inertial pos="0 -0.01 -0.03" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
                      <joint name="rg6_finger_right_joint" class="rg6_finger" type="slide" axis="0 -1 0" range="0 0.05"/>
                      <geom class="rg6_finger" type="box" size="0.01 0.006 0.03" pos="0 -0.012 -0.03"/>
                      <geom name="rg6_pad_right" class="rg6_finger" type="box" size="0.01 0.002 0.02" pos="0 -0.004 -0.04" rgba="0.9 0.5 0.1 1"/>
                    </body>
                    <site name="rg6_tool" pos="0 0 -0.08" size="0.006" rgba="1 0 0 0.5" group="3"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="rg6_base" body2="rg6_shoulder"/>
    <exclude body1="rg6_forearm" body2="rg6_wrist_2"/>
    <exclude body1="rg6_hand" body2="rg6_finger_left"/>
    <exclude body1="rg6_hand" body2="rg6_finger_right"/>
    <exclude body1="rg6_finger_left" body2="rg6_finger_right"/>
  </contact>

  <actuator>
    <position name="rg6_a1" class="rg6" joint="rg6_j1_pan" ctrlrange="-3.1 3.1"/>
    <position name="rg6_a2" class="rg6" joint="rg6_j2_lift" ctrlrange="-3.1 0.6"/>
    <position name="rg6_a3" class="rg6" joint="rg6_j3_elbow" ctrlrange="-0.1 3.0"/>
    <position name="rg6_a4" class="rg6" joint="rg6_j4_wrist_pitch" ctrlrange="-3.1 3.1" kp="800" kv="40"/>
    <position name="rg6_a5" class="rg6" joint="rg6_j5_wrist_yaw" ctrlrange="-3.1 3.1" kp="800" kv="40"/>
    <position name="rg6_a6" class="rg6" joint="rg6_j6_wrist_roll" ctrlrange="-3.1 3.1" kp="800" kv="40"/>
    <position name="rg6_grip_left" class="rg6_finger" joint="rg6_finger_left_joint"/>
    <position name="rg6_grip_right" class="rg6_finger" joint="rg6_finger_right_joint"/>
  </actuator>
</mujoco>
