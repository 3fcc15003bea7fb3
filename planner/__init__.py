"""Robot models, grasp data and models, metrics, IK, trajectories, grasp execution."""
