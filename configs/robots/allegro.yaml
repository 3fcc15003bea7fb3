# Wonik Allegro Hand V4, right. Description: example-robot-data
# (BSD, from allegro_hand_ros). Its `link_*_tip` frames sit at the centre of
# the 12 mm fingertip spheres; dex-urdf's reference moves them 12 mm further,
# to the fingertip surface. We keep the sphere centres (the natural point for
# distance and contact maths) and offset by the radius where a surface point
# is needed.
# Joints 0-3 index, 4-7 middle, 8-11 ring, 12-15 thumb (12 opposition, 13
# thumb abduction). Effort 0.7 N m: the V4's rated joint torque (the
# description's 15 N m is not the hardware's).
name: allegro
kind: hand
description:
  package: example-robot-data
  path: robots/allegro_hand_description/urdf/allegro_right_hand.urdf
root_link: palm_link
tip_link: palm_link
joints:
  - {name: joint_0.0,  lower: -0.47,  upper: 0.47,  velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_1.0,  lower: -0.196, upper: 1.61,  velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_2.0,  lower: -0.174, upper: 1.709, velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_3.0,  lower: -0.227, upper: 1.618, velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_4.0,  lower: -0.47,  upper: 0.47,  velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_5.0,  lower: -0.196, upper: 1.61,  velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_6.0,  lower: -0.174, upper: 1.709, velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_7.0,  lower: -0.227, upper: 1.618, velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_8.0,  lower: -0.47,  upper: 0.47,  velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_9.0,  lower: -0.196, upper: 1.61,  velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_10.0, lower: -0.174, upper: 1.709, velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_11.0, lower: -0.227, upper: 1.618, velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_12.0, lower: 0.263,  upper: 1.396, velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_13.0, lower: -0.105, upper: 1.163, velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_14.0, lower: -0.189, upper: 1.644, velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
  - {name: joint_15.0, lower: -0.162, upper: 1.719, velocity: 3.0, acceleration: 30.0, jerk: 300.0, effort: 0.7}
home: {joint_12.0: 0.263}  # open hand, thumb at its lower opposition limit
fingertip_links: [link_3.0_tip, link_7.0_tip, link_11.0_tip, link_15.0_tip]
thumb_tip: link_15.0_tip   # opposes the other fingers: a grasp's close waits for it
mounts:
  # palm_link has the fingers along +z; the bottom of the palm is 95 mm
  # below it, on the xArm7 flange (link7) with a 10 mm adapter plate.
  xarm7: {parent_link: link7, xyz: [0.0, 0.0, 0.105], rpy: [0.0, 0.0, 0.0]}
contact:
  points_per_link: 16
  max_angle_deg: 60.0
  # Palmar side in each link frame: where the link moves when its joint flexes.
  links:
    palm_link: [1.0, 0.0, 0.0]
    link_2.0: [1.0, 0.0, 0.0]
    link_3.0: [1.0, 0.0, 0.0]
    link_3.0_tip: [1.0, 0.0, 0.0]
    link_6.0: [1.0, 0.0, 0.0]
    link_7.0: [1.0, 0.0, 0.0]
    link_7.0_tip: [1.0, 0.0, 0.0]
    link_10.0: [1.0, 0.0, 0.0]
    link_11.0: [1.0, 0.0, 0.0]
    link_11.0_tip: [1.0, 0.0, 0.0]
    link_14.0: [1.0, 0.0, 0.0]
    link_15.0: [1.0, 0.0, 0.0]
    link_15.0_tip: [1.0, 0.0, 0.0]
driver:
  # CAN joint indices 0-15 in joint-name order.
  device_ids: {joint_0.0: 0, joint_1.0: 1, joint_2.0: 2, joint_3.0: 3, joint_4.0: 4, joint_5.0: 5, joint_6.0: 6, joint_7.0: 7, joint_8.0: 8, joint_9.0: 9, joint_10.0: 10, joint_11.0: 11, joint_12.0: 12, joint_13.0: 13, joint_14.0: 14, joint_15.0: 15}
bringup_grasp:
  # Side power grasp of the standing 6 cm cylinder: palm (+x of palm_link)
  # facing +x from the robot's side, fingers along -y, thumb up. Found by
  # closing the open hand onto the cylinder in the success harness
  # (GraspHarness.close_on_object) at palm offsets 4.5-6.5 cm; this one passed
  # every push direction with < 0.1 mm displacement and 0.5 mm penetration.
  palm_xyz: [-0.055, 0.0, 0.01]
  palm_rpy: [1.5707963267948966, 0.0, 0.0]
  joints: {joint_0.0: 0.27, joint_1.0: 0.94, joint_2.0: 1.0, joint_3.0: 1.16, joint_4.0: -0.25, joint_5.0: 1.0,
           joint_6.0: 0.53, joint_7.0: 1.25, joint_8.0: 0.25, joint_9.0: 1.02, joint_10.0: 0.51, joint_11.0: 1.27,
           joint_12.0: 1.38, joint_13.0: -0.03, joint_14.0: 0.59, joint_15.0: 0.6}
approaches:
  # LEAP's two (configs/robots/leap.yaml), carried into this palm's frame by the offset between the two
  # hands' bringup grasps of the same cylinder (the LEAP palm pose times inv(LEAP bringup) @ Allegro bringup):
  # the side approach pitched 30 deg down, the steep one and, for an object lying lower than 4.5 cm, the one
  # from straight above in place of the side one.
  - {palm_xyz: [-0.0763, 0.0, 0.0104], palm_rpy: [1.5708, 0.5236, 0.0], min_height: 0.045}
  - {palm_xyz: [-0.0641, 0.0, 0.0569], palm_rpy: [1.5708, 1.2208, 0.0]}
  - {palm_xyz: [-0.0408, 0.0, 0.0754], palm_rpy: [1.5708, 1.5708, 0.0], max_height: 0.045}
