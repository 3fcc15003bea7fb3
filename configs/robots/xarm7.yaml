# uFactory xArm7. Description: example-robot-data (BSD-3-Clause, from xarm_ros).
# Position limits are the controller's; velocity/acceleration/jerk are the
# operating limits the trajectory generator uses, below the hardware maxima
# (180 deg/s, 1145 deg/s^2). Effort: the URDF's rated joint torques.
name: xarm7
kind: arm
description:
  package: example-robot-data
  path: robots/xarm_description/urdf/xarm7.urdf
root_link: link_base
tip_link: link7
joints:
  - {name: joint1, lower: -6.283185, upper: 6.283185, velocity: 1.5, acceleration: 6.0, jerk: 60.0, effort: 50.0}
  - {name: joint2, lower: -2.059,    upper: 2.0944,   velocity: 1.5, acceleration: 6.0, jerk: 60.0, effort: 50.0}
  - {name: joint3, lower: -6.283185, upper: 6.283185, velocity: 1.5, acceleration: 6.0, jerk: 60.0, effort: 30.0}
  - {name: joint4, lower: -0.19198,  upper: 3.927,    velocity: 1.5, acceleration: 6.0, jerk: 60.0, effort: 30.0}
  - {name: joint5, lower: -6.283185, upper: 6.283185, velocity: 1.5, acceleration: 6.0, jerk: 60.0, effort: 30.0}
  - {name: joint6, lower: -1.69297,  upper: 3.141592, velocity: 1.5, acceleration: 6.0, jerk: 60.0, effort: 20.0}
  - {name: joint7, lower: -6.283185, upper: 6.283185, velocity: 1.5, acceleration: 6.0, jerk: 60.0, effort: 20.0}
# Ready pose: flange 0.41 m in front of the base, 0.38 m up, pointing down.
home: {joint1: 0.0, joint2: -0.2, joint3: 0.0, joint4: 0.9, joint5: 0.0, joint6: 1.1, joint7: 0.0}
driver:
  # xArm servo ids; the SDK takes radians in URDF convention (no offsets).
  device_ids: {joint1: 1, joint2: 2, joint3: 3, joint4: 4, joint5: 5, joint6: 6, joint7: 7}
