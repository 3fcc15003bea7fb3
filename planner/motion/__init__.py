"""Motion: whole-body IK (PlaCo), jerk-limited trajectories (Ruckig) and grasp execution."""
