"""Training: one fit loop for every task, its options, checkpoints, precision, DAgger rounds."""
