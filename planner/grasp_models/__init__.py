"""Grasp generators: T(R,O) graph diffusion (and later DGTR), with their schedulers and IK."""
