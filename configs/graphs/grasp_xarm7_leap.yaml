# Lab hardware: xArm7 + LEAP hand + RealSense D4xx.
#   deploy run --robot xarm7 --hand leap          (this graph; edit ip, port, serial, extrinsic first)
#   deploy drivers check --arm xarm7 --ip ...  /  --hand leap --port ...   (read the devices, move nothing)
# The pipeline the twin measures (twin_tro_grasp.yaml): depth -> perception -> T(R,O) + AB-TTA -> whole-body IK
# ranking -> lift prediction -> execution. `--bringup`: the LEAP config's bringup_grasp in the tracked object's
# frame replaces the model (the first supervised grasp, docs/bringup.md).
name: grasp_xarm7_leap
robot: xarm7   # set once: every node with a robot or hand param gets these
hand: leap
heartbeat_timeout_s: 2.0
hosts:
  local: {listen: [private:fixed]}   # a private socket named by the graph: `deploy estop` finds it
nodes:
  arm:
    class: drivers.nodes.XArmNode
    rate_hz: 100
    params: {driver: {ip: 192.168.1.208, collision_sensitivity: 3}}
    subscribes: {targets: /arm/targets}
    publishes: {state: /arm/state}
  hand:
    class: drivers.nodes.LeapHandNode
    rate_hz: 100
    params: {driver: {port: /dev/ttyUSB0, goal_current_ma: 350}}
    subscribes: {targets: /hand/targets}
    publishes: {state: /hand/state}
  camera:
    class: perception.nodes.RealSenseNode
    rate_hz: 30
    params: {serial: "", width: 640, height: 480, fps: 30, base_frame: link_base,
             extrinsic_xyz: [0.95, 0.0, 0.65], extrinsic_rpy: [-2.27, 0.0, 1.5708]}
    publishes: {depth: /camera/depth, color: /camera/color, camera_info: /camera/camera_info, tf: /tf}
  perception:
    class: perception.nodes.PerceptionNode
    env: {OMP_NUM_THREADS: "1"}   # open3d on a few hundred points: one thread 26 ms/frame, two 49 (bench/perception.py)
    rate_hz: 2
    subscribes:
      depth: /camera/depth
      camera_info: /camera/camera_info
      tf: /tf
      arm_state: /arm/state
      hand_state: /hand/state
    publishes: {track: /object/track, object_pose: /object/pose, object_cloud: /object/cloud}
  grasps:
    class: planner.nodes.grasping.GraspModelNode   # the shipped T(R,O) weights for the graph's hand
    heartbeat_timeout_s: 30.0   # a sampling run on a CPU takes seconds
    # as on the twin (twin_tro_grasp.yaml, what bench/pipeline.py measures): the first update conditioned on the
    # hand config's approaches from the robot's side, then each on the previous best grasp (the closed loop)
    params: {count: 16, closed_loop: true, approach: true, period_s: 1.0}
    subscribes: {track: /object/track}
    publishes: {grasps: /grasp/candidates}
  motion:
    class: planner.nodes.motion.MotionNode
    # ranking solves IK for every candidate, and predicting lifts simulates up to predict_limit of them in the
    # same callback (about a second each on one core); the drivers hold meanwhile (nothing is moving)
    heartbeat_timeout_s: 120.0
    # predict_lift: a candidate is executed only if its lift, simulated on the solid completed from the camera's
    # view, holds; a hand that starts just above the object rises first (docs/motion.md)
    params: {control_hz: 100, object_frame: object, attempts: 3, predict_lift: true, predict_sets: 3,
             camera_frame: camera_color_optical_frame}   # the RealSense node's frame (the twin's: depth)
    # no end_run: the hand holds what it lifted until the operator stops the run (Ctrl-C, deploy estop), since
    # stopping disables the drivers and a hand without torque drops the object
    subscribes:
      hand_state: /hand/state
      tf: /tf
      object_cloud: /object/cloud
      grasps: /grasp/candidates
      object_pose: /object/pose
      arm_state: {topic: /arm/state, queue: fifo, depth: 10}   # every state is a control cycle
    publishes: {arm_targets: /arm/targets, hand_targets: /hand/targets}
