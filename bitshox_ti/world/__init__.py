"""Stages: the TOML schema, the route over the terrain, the spawn layout and the terrain building."""
