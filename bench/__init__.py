"""The benchmark report (``make bench``, ``python -m bench``): the paper's experiments on the
twin's "paper" preset beside the paper's numbers and eq. 8, the headline figures and targets of
issue 6, the bitstreams' utilisation and Fmax, and the speed of the board model. See
docs/bench.md."""
