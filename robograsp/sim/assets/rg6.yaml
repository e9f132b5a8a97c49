# Robot spec of RG6, the built-in arm. A spec like this is all it takes to run RoboGrasp on
# another MJCF arm: every joint, actuator, site and geom the code touches is named here.
name: rg6
mjcf: rg6.xml                     # relative to this file
arm_joints: [rg6_j1_pan, rg6_j2_lift, rg6_j3_elbow, rg6_j4_wrist_pitch, rg6_j5_wrist_yaw, rg6_j6_wrist_roll]
arm_actuators: [rg6_a1, rg6_a2, rg6_a3, rg6_a4, rg6_a5, rg6_a6]
ee_site: rg6_tool                 # fingertip centre; the IK target frame
gripper:
  actuators: [rg6_grip_left, rg6_grip_right]
  ctrl_open: 0.05
  ctrl_closed: 0.0
  joints: [rg6_finger_left_joint, rg6_finger_right_joint]
  joint_open: 0.05
  joint_closed: 0.0
  pads: [rg6_pad_left, rg6_pad_right]   # the two contact surfaces, left then right
  max_opening: 0.104                     # [m] between the pads when fully open
home_qpos: [0.0, -1.327, 1.518, -0.191, 0.0, 0.0]   # tool at (0.45, 0, 0.30), pointing down
velocity_limits: [1.5, 1.5, 1.5, 2.5, 2.5, 2.5]   # [rad/s] per arm joint
wrist_camera:
  body: rg6_hand
  pos: [-0.07, 0.0, -0.05]
  xyaxes: [0, -1, 0, 0.87, 0, 0.5]
  fovy: 80
