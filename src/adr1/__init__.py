"""adr1: the reference implementation of AD-R1.

Closed-loop reinforcement learning for end-to-end driving, where the critic is an
Impartial World Model that imagines the 4D occupancy future of a candidate trajectory.
The conventions every stage shares (grid, classes, ego channel, anchor frame, time
steps) live in :mod:`adr1.occupancy`; the data model in :mod:`adr1.data`.
"""

__version__ = "0.1.0"
