"""Robot descriptions, configs and kinematics services (imports no torch)."""
