# The full pipeline on the twin: depth -> perception (tracked object, its points
# in the object frame) -> T(R,O) grasp model (closed loop: each update
# conditioned on the previous best grasp) -> motion -> twin. Needs a trained
# checkpoint (the default path, or params.checkpoint of `grasps`).
#   deploy run --graph configs/graphs/twin_tro_grasp.yaml --duration 40
#   deploy run --graph configs/graphs/twin_scripted_grasp.yaml --duration 20
name: twin_tro_grasp
robot: xarm7   # set once: every node with a robot or hand param gets these
hand: leap
heartbeat_timeout_s: 3.0
startup_timeout_s: 90.0   # a scanned mesh's convex decomposition, the first time (then cached on disk)
# simulated time, in lockstep (deploy/lockstep.py): the same episode on any machine, however loaded
clock: {mode: lockstep, step_hz: 120}
nodes:
  twin:
    class: sim_twin.nodes.TwinNode
    rate_hz: 120
    params: {tick_hz: 120, camera_hz: 5,
             objects: [{name: cylinder, x: 0.5, y: 0.0}]}
    subscribes: {arm_targets: /arm/targets, hand_targets: /hand/targets}
    publishes: {arm_state: /arm/state, hand_state: /hand/state, depth: /camera/depth,
                camera_info: /camera/camera_info, transforms: /tf, object_truth: /twin/object_truth}
  perception:
    class: perception.nodes.PerceptionNode
    env: {OMP_NUM_THREADS: "1"}   # open3d on a few hundred points: one thread 26 ms/frame, two 49 (bench/perception.py)
    rate_hz: 2   # only watches for a silent camera; frames are processed as they arrive
    heartbeat_timeout_s: 15.0   # with object_model, the first registration of the mesh takes seconds
    subscribes:
      depth: /camera/depth
      camera_info: /camera/camera_info
      tf: /tf
      arm_state: /arm/state
      hand_state: /hand/state
    publishes: {track: /object/track, object_pose: /object/pose, object_cloud: /object/cloud}
  grasps:
    class: planner.nodes.grasping.GraspModelNode
    heartbeat_timeout_s: 30.0   # a sampling run on a CPU takes seconds
    # every update is conditioned on the hand's approaches from the robot's side (configs/robots/<hand>.yaml:
    # a side one, the forearm clear of the table, and a steep one for flat objects) and on the previous best
    # grasp (the closed loop), the batch split between them
    params: {count: 16, closed_loop: true, approach: true, period_s: 1.0}
    subscribes: {track: /object/track}
    publishes: {grasps: /grasp/candidates}
  motion:
    class: planner.nodes.motion.MotionNode   # clocked by /arm/state (120 Hz from the twin)
    # ranking solves IK for every candidate, and predicting lifts simulates up to predict_limit of them in the
    # same callback: seconds each on a loaded core (30 s was overrun once with three benchmarks sharing 2 cores)
    heartbeat_timeout_s: 120.0
    # predict_lift: a candidate is executed only if its lift, simulated on the solid completed from the cloud,
    # holds (docs/motion.md)
    params: {control_hz: 120, object_frame: object, attempts: 3, predict_lift: true, predict_sets: 3,
             end_run: true}   # the run ends at the verdict
    subscribes:   # in lockstep a step's messages are dispatched in this order: the clock (arm state) last
      hand_state: /hand/state
      tf: /tf
      object_cloud: /object/cloud
      grasps: /grasp/candidates
      object_pose: /object/pose
      arm_state: {topic: /arm/state, queue: fifo, depth: 10}   # every state is a control cycle
    publishes: {arm_targets: /arm/targets, hand_targets: /hand/targets}
