"""nf-host: the program that drives the north finder and computes true north."""
