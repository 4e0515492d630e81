"""What a run leaves for review: Rerun recordings (telemetry: the Recording; scene, columns, blueprint, names)."""
