# Robot spec of Arm B, a test-only 7-DoF arm (see arm_b.xml). Nothing in it is shared with
# the built-in arm: the tests load it by path to prove that the twin, the IK and the tasks
# only use names and numbers read from a spec.
name: arm_b
mjcf: arm_b.xml                   # relative to this file
arm_joints: [armb_yaw, armb_shoulder, armb_upper_roll, armb_elbow, armb_fore_roll, armb_wrist_pitch, armb_flange_yaw]
arm_actuators: [armb_m_yaw, armb_m_shoulder, armb_m_upper_roll, armb_m_elbow, armb_m_fore_roll, armb_m_wrist_pitch, armb_m_flange_yaw]
ee_site: armb_tcp                 # between the jaw pads; the IK target frame
gripper:
  actuators: [armb_m_jaws]        # one motor; jaw b follows jaw a through a joint equality
  ctrl_open: 0.048
  ctrl_closed: 0.0
  joints: [armb_jaw_a_slide, armb_jaw_b_slide]
  joint_open: 0.048
  joint_closed: 0.0
  pads: [armb_jaw_a_pad, armb_jaw_b_pad]
  max_opening: 0.101              # [m] 2 * (0.048 + 0.005 - 0.0025)
home_qpos: [0.0, 0.17484, 0.0, 1.62974, 0.0, 1.33701, 0.0]   # IK: tool at (0.45, 0, 0.30), pointing down
velocity_limits: [1.4, 1.4, 2.0, 1.6, 2.4, 2.4, 3.0]   # [rad/s] per arm joint
wrist_camera:
  body: armb_gripper
  pos: [-0.06, 0.0, -0.02]
  xyaxes: [0, -1, 0, 0.9, 0, 0.44]
  fovy: 75
