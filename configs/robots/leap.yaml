# LEAP Hand, right. Description authored by this project
# (core/robots/descriptions/build_leap_urdf.py): real kinematics, limits and
# masses, upstream link/joint names, box + sphere collision.
# Joints 1/5/9 MCP flexion, 0/4/8 MCP side-to-side, 2/6/10 PIP, 3/7/11 DIP;
# 12-15 thumb. Effort 0.95 N m is the URDF's (it decides grasp verdicts in
# simulation); the driver's current limit bounds it on hardware.
name: leap
kind: hand
description:
  package: tro-deploy
  path: leap_hand_right.urdf
root_link: base
tip_link: palm_lower
joints:
  - {name: "0",  lower: -1.047, upper: 1.047, velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "1",  lower: -0.314, upper: 2.23,  velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "2",  lower: -0.506, upper: 1.885, velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "3",  lower: -0.366, upper: 2.042, velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "4",  lower: -1.047, upper: 1.047, velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "5",  lower: -0.314, upper: 2.23,  velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "6",  lower: -0.506, upper: 1.885, velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "7",  lower: -0.366, upper: 2.042, velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "8",  lower: -1.047, upper: 1.047, velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "9",  lower: -0.314, upper: 2.23,  velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "10", lower: -0.506, upper: 1.885, velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "11", lower: -0.366, upper: 2.042, velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "12", lower: -0.349, upper: 2.094, velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "13", lower: -0.47,  upper: 2.443, velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "14", lower: -1.20,  upper: 1.90,  velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
  - {name: "15", lower: -1.34,  upper: 1.88,  velocity: 6.0, acceleration: 60.0, jerk: 600.0, effort: 0.95}
home: {}  # all zeros: the flat, open hand
fingertip_links: [index_tip_head, middle_tip_head, ring_tip_head, thumb_tip_head]
thumb_tip: thumb_tip_head   # opposes the other fingers: a grasp's close waits for it
mounts:
  # `base` is the wrist end of the palm, fingers along +z: it sits on the
  # xArm7 flange (link7) with a 10 mm adapter plate. Measure yours.
  xarm7: {parent_link: link7, xyz: [0.0, 0.0, 0.010], rpy: [0.0, 0.0, 0.0]}
contact:
  points_per_link: 16
  max_angle_deg: 60.0
  # Palmar (grasping) side of each link in the link frame: the direction the
  # link moves when its own joint flexes (fingers towards the palm, thumb
  # towards the fingers).
  links:
    palm_lower: [0.0, 0.0, -1.0]
    dip: [-1.0, 0.0, 0.0]
    fingertip: [-1.0, 0.0, 0.0]
    dip_2: [-1.0, 0.0, 0.0]
    fingertip_2: [-1.0, 0.0, 0.0]
    dip_3: [-1.0, 0.0, 0.0]
    fingertip_3: [-1.0, 0.0, 0.0]
    thumb_dip: [1.0, 0.0, 0.0]
    thumb_fingertip: [-1.0, 0.0, 0.0]
driver:
  # Dynamixel ids 0-15 in joint-name order; the motors read pi at the flat hand.
  device_ids: {"0": 0, "1": 1, "2": 2, "3": 3, "4": 4, "5": 5, "6": 6, "7": 7, "8": 8, "9": 9, "10": 10, "11": 11, "12": 12, "13": 13, "14": 14, "15": 15}
  offsets: {"0": 3.141593, "1": 3.141593, "2": 3.141593, "3": 3.141593, "4": 3.141593, "5": 3.141593, "6": 3.141593, "7": 3.141593, "8": 3.141593, "9": 3.141593, "10": 3.141593, "11": 3.141593, "12": 3.141593, "13": 3.141593, "14": 3.141593, "15": 3.141593}
bringup_grasp:
  # Side power grasp of the standing 6 cm cylinder: palm facing +x from the
  # robot's side, fingers along -y, thumb up.
  palm_xyz: [-0.065, 0.0, 0.05]
  palm_rpy: [1.5707963267948966, 0.0, -1.5707963267948966]
  joints: {"1": 0.6, "2": 0.9, "3": 0.6, "5": 0.6, "6": 0.9, "7": 0.6, "9": 0.6, "10": 0.9, "11": 0.6, "12": 0.8, "14": 0.4, "15": 0.4}
approaches:
  # What the grasp model's first update is conditioned on, the batch split between them: the bringup grasp's
  # side approach pitched 30 deg down, so the forearm stays clear of the table, and a steep one that gives
  # flat objects (the composites) executable grasps. With the motion node's lift prediction filtering the
  # steep approach's bad grasps, the two lift more than one (docs/benchmarks.md). An object lying lower than
  # 4.5 cm (a hammer on its side) is approached steeply and from straight above (the steep one turned 20 deg
  # further about the object's centre) instead: the side grasps' lower fingers go into the table beside it.
  - {palm_xyz: [-0.065, 0.0, 0.05], palm_rpy: [1.0472, 0.0, -1.5708], min_height: 0.045}
  - {palm_xyz: [-0.03, 0.0, 0.08], palm_rpy: [0.35, 0.0, -1.5708]}
  - {palm_xyz: [-0.0008, 0.0, 0.0854], palm_rpy: [0.0, 0.0, -1.5708], max_height: 0.045}
