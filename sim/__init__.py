"""Digital twin of the north finder: physics, stimulus and a bit-exact model of the board."""
