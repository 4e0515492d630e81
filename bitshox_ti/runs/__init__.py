"""A run of a fleet on a stage: run (the main loop), drivers, outcomes, shard (one process's block of a larger field)."""
