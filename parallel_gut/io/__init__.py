"""Input and output: the output directory (the one writer of a run's files), checkpoints, point probes,
stop signals and provenance."""
