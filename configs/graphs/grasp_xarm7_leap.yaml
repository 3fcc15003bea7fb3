# Lab hardware: xArm7 + LEAP hand + RealSense D4xx.
#   deploy run --robot xarm7 --hand leap          (this graph; edit ip, port, serial, extrinsic first)
#   deploy drivers check --arm xarm7 --ip ...  /  --hand leap --port ...   (read the devices, move nothing)
# Bring-up grasp: the LEAP config's bringup_grasp in the tracked object's frame (ScriptedGraspNode);
# the T(R,O) node replaces `grasps` once the model is shipped.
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
    class: planner.nodes.grasping.ScriptedGraspNode
    rate_hz: 1
    publishes: {grasps: /grasp/candidates}
  motion:
    class: planner.nodes.motion.MotionNode
    heartbeat_timeout_s: 10.0
    params: {control_hz: 100, object_frame: object}
    subscribes:
      arm_state: {topic: /arm/state, queue: fifo, depth: 10}
      hand_state: /hand/state
      grasps: /grasp/candidates
      object_pose: /object/pose
    publishes: {arm_targets: /arm/targets, hand_targets: /hand/targets}
