"""Packaged YAML configs (robots, later cameras, graphs, models)."""
