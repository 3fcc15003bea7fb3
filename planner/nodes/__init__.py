"""Planner graph nodes, one module per domain, each wiring its library code to topics:

- `grasping`: `GraspModelNode` (the tracked object's points -> a grasp model, T(R,O) or DGTR -> ranked grasp
  candidates in the object frame) and `ScriptedGraspNode` (one hand-made grasp, for runs without a model).
- `motion`: `MotionNode` (grasp candidates + tracked object pose + joint states -> whole-body IK ranking ->
  lift prediction -> grasp plan -> execution state machine -> Ruckig at control rate -> arm and hand targets).
"""
