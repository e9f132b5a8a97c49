<!-- Arm B: a second, independent tabletop arm used only by the tests, to prove that nothing
     outside a robot spec assumes the built-in arm. It differs from the built-in one in more
     than names: 7 joints (a redundant upper-arm roll and a forearm roll), links that stand
     vertically at zero configuration (0.12 m shoulder, 0.35 + 0.40 m links), a wrist of
     pitch + flange yaw, and a gripper with ONE actuator whose second finger is coupled to
     the first by a joint equality. Base frame: origin on the table top, z up; no floor. -->
<mujoco model="arm_b">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="armb">
      <joint armature="0.08" damping="1.5"/>
      <position kp="2200" kv="140" forcerange="-160 160"/>
      <geom contype="1" conaffinity="1" condim="3" friction="0.8 0.02 0.001" rgba="0.82 0.80 0.74 1"/>
      <default class="armb_wrist">
        <joint armature="0.04" damping="1.0"/>
        <position kp="700" kv="35" forcerange="-60 60"/>
      </default>
      <default class="armb_jaw">
        <joint damping="4" armature="0.01"/>
        <position kp="1800" kv="40" forcerange="-60 60" ctrlrange="0 0.048"/>
        <geom condim="4" friction="1.5 0.05 0.002" solref="0.004 1" solimp="0.95 0.99 0.001" rgba="0.15 0.16 0.18 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="armb_pedestal" childclass="armb">
      <geom name="armb_pedestal_geom" type="cylinder" size="0.08 0.05" pos="0 0 0.05" rgba="0.2 0.22 0.25 1"/>
      <body name="armb_turret" pos="0 0 0.10" gravcomp="1">
        <inertial pos="0 0 0.05" mass="3.0" diaginertia="0.012 0.012 0.008"/>
        <joint name="armb_yaw" axis="0 0 1" range="-2.9 2.9"/>
        <geom type="cylinder" size="0.065 0.05" pos="0 0 0.05"/>
        <body name="armb_upper_lo" pos="0 0 0.12" gravcomp="1">
          <inertial pos="0 0 0.08" mass="4.0" diaginertia="0.03 0.03 0.006"/>
          <joint name="armb_shoulder" axis="0 1 0" range="-2.0 2.0"/>
          <geom type="cylinder" size="0.06 0.06" quat="0.7071 0.7071 0 0"/>
          <geom type="capsule" size="0.045" fromto="0 0 0.02 0 0 0.16" rgba="0.85 0.45 0.15 1"/>
          <body name="armb_upper_hi" pos="0 0 0.18" gravcomp="1">
            <inertial pos="0 0 0.08" mass="2.5" diaginertia="0.015 0.015 0.004"/>
            <joint name="armb_upper_roll" axis="0 0 1" range="-2.9 2.9"/>
            <geom type="capsule" size="0.042" fromto="0 0 0.0 0 0 0.14" rgba="0.85 0.45 0.15 1"/>
            <body name="armb_fore_lo" pos="0 0 0.17" gravcomp="1">
              <inertial pos="0 0 0.1" mass="2.0" diaginertia="0.012 0.012 0.003"/>
              <joint name="armb_elbow" axis="0 1 0" range="-0.3 2.8"/>
              <geom type="cylinder" size="0.05 0.05" quat="0.7071 0.7071 0 0"/>
              <geom type="capsule" size="0.035" fromto="0 0 0.02 0 0 0.18" rgba="0.85 0.45 0.15 1"/>
              <body name="armb_fore_hi" pos="0 0 0.20" gravcomp="1">
                <inertial pos="0 0 0.08" mass="1.2" diaginertia="0.006 0.006 0.0015"/>
                <joint name="armb_fore_roll" class="armb_wrist" axis="0 0 1" range="-2.9 2.9"/>
                <geom type="capsule" size="0.032" fromto="0 0 0.0 0 0 0.17" rgba="0.85 0.45 0.15 1"/>
                <body name="armb_wrist" pos="0 0 0.20" gravcomp="1">
                  <inertial pos="0 0 0.03" mass="0.8" diaginertia="0.0015 0.0015 0.0015"/>
                  <joint name="armb_wrist_pitch" class="armb_wrist" axis="0 1 0" range="-2.6 2.6"/>
                  <geom type="cylinder" size="0.035 0.04" quat="0.7071 0.7071 0 0"/>
                  <body name="armb_flange" pos="0 0 0.05" gravcomp="1">
                    <inertial pos="0 0 0.01" mass="0.3" diaginertia="0.0005 0.0005 0.0005"/>
                    <joint name="armb_flange_yaw" class="armb_wrist" axis="0 0 1" range="-2.9 2.9"/>
                    <geom type="cylinder" size="0.032 0.012" pos="0 0 0.012" rgba="0.2 0.22 0.25 1"/>
                    <!-- The gripper is flipped 180 deg about y: its fingers extend along its -z,
                         which is the arm's outward direction. Tool site frame = gripper frame. -->
                    <body name="armb_gripper" pos="0 0 0.05" quat="0 0 1 0" gravcomp="1">
                      <inertial pos="0 0 -0.02" mass="0.5" diaginertia="0.0008 0.0008 0.0008"/>
                      <geom name="armb_gripper_housing" type="box" size="0.025 0.06 0.018" pos="0 0 -0.01" rgba="0.2 0.22 0.25 1"/>
                      <body name="armb_jaw_a" pos="0 0 -0.03" gravcomp="1">
                        <inertial pos="0 0.01 -0.03" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
                        <joint name="armb_jaw_a_slide" class="armb_jaw" type="slide" axis="0 1 0" range="0 0.048"/>
                        <geom class="armb_jaw" type="box" size="0.009 0.006 0.032" pos="0 0.0135 -0.03"/>
                        <geom name="armb_jaw_a_pad" class="armb_jaw" type="box" size="0.009 0.0025 0.02" pos="0 0.005 -0.042" rgba="0.1 0.7 0.4 1"/>
                      </body>
                      <body name="armb_jaw_b" pos="0 0 -0.03" gravcomp="1">
                        <inertial pos="0 -0.01 -0.03" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
                        <joint name="armb_jaw_b_slide" class="armb_jaw" type="slide" axis="0 -1 0" range="0 0.048"/>
                        <geom class="armb_jaw" type="box" size="0.009 0.006 0.032" pos="0 -0.0135 -0.03"/>
                        <geom name="armb_jaw_b_pad" class="armb_jaw" type="box" size="0.009 0.0025 0.02" pos="0 -0.005 -0.042" rgba="0.1 0.7 0.4 1"/>
                      </body>
                      <site name="armb_tcp" pos="0 0 -0.072" size="0.006" rgba="0 1 0 0.5" group="3"/>
                    </body>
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
    <exclude body1="armb_pedestal" body2="armb_turret"/>
    <exclude body1="armb_turret" body2="armb_upper_lo"/>
    <exclude body1="armb_upper_lo" body2="armb_fore_lo"/>
    <exclude body1="armb_upper_hi" body2="armb_fore_hi"/>
    <exclude body1="armb_fore_lo" body2="armb_wrist"/>
    <exclude body1="armb_fore_hi" body2="armb_flange"/>
    <exclude body1="armb_fore_hi" body2="armb_gripper"/>
    <exclude body1="armb_wrist" body2="armb_gripper"/>
    <exclude body1="armb_gripper" body2="armb_jaw_a"/>
    <exclude body1="armb_gripper" body2="armb_jaw_b"/>
    <exclude body1="armb_jaw_a" body2="armb_jaw_b"/>
  </contact>

  <equality>
    <!-- jaw_b mirrors jaw_a: q_b = q_a -->
    <joint name="armb_jaw_coupling" joint1="armb_jaw_b_slide" joint2="armb_jaw_a_slide" polycoef="0 1 0 0 0" solref="0.005 1"/>
  </equality>

  <actuator>
    <position name="armb_m_yaw" class="armb" joint="armb_yaw" ctrlrange="-2.9 2.9"/>
    <position name="armb_m_shoulder" class="armb" joint="armb_shoulder" ctrlrange="-2.0 2.0"/>
    <position name="armb_m_upper_roll" class="armb" joint="armb_upper_roll" ctrlrange="-2.9 2.9" kp="1200" kv="80"/>
    <position name="armb_m_elbow" class="armb" joint="armb_elbow" ctrlrange="-0.3 2.8"/>
    <position name="armb_m_fore_roll" class="armb_wrist" joint="armb_fore_roll" ctrlrange="-2.9 2.9"/>
    <position name="armb_m_wrist_pitch" class="armb_wrist" joint="armb_wrist_pitch" ctrlrange="-2.6 2.6"/>
    <position name="armb_m_flange_yaw" class="armb_wrist" joint="armb_flange_yaw" ctrlrange="-2.9 2.9"/>
    <position name="armb_m_jaws" class="armb_jaw" joint="armb_jaw_a_slide"/>
  </actuator>
</mujoco>
