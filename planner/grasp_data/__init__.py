"""Grasp data: procedural objects, grasp synthesis, the dataset and its loader."""
