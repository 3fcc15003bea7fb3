"""SAPIEN digital twin: scenes, simulated drivers and camera, success harness."""
