# The twin executes a hand-made grasp. The motion node takes the object's pose
# from the twin's ground truth (a scripted grasp is defined around the true
# object centre); perception runs alongside on the twin's depth frames and
# publishes its track, so the log shows both. Everything downstream (IK
# ranking, planning, execution, Ruckig, command guards, logging) is the code
# the full pipeline runs (twin_tro_grasp.yaml, `deploy run --twin`, has the model and tracked poses).
#   deploy run --graph configs/graphs/twin_scripted_grasp.yaml --duration 20
name: twin_scripted_grasp
robot: xarm7   # set once: every node with a robot or hand param gets these
hand: leap
heartbeat_timeout_s: 3.0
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
    class: planner.nodes.motion.MotionNode   # clocked by /arm/state (120 Hz from the twin)
    heartbeat_timeout_s: 10.0   # ranking solves IK for every candidate in one callback
    params: {control_hz: 120, object_frame: cylinder_truth,
             end_run: true}   # the run ends at the verdict
    subscribes:   # in lockstep a step's messages are dispatched in this order: the clock (arm state) last
      hand_state: /hand/state
      grasps: /grasp/candidates
      object_pose: /twin/object_truth
      arm_state: {topic: /arm/state, queue: fifo, depth: 10}   # every state is a control cycle
    publishes: {arm_targets: /arm/targets, hand_targets: /hand/targets}
