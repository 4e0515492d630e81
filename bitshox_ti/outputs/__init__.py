"""What a run leaves for review: telemetry (Rerun recordings)."""
