"""What the particles are: the sheared box, neighbour lists, packings, the system and its state,
and the pair interactions (``forces/``, one module per interaction).

The model layer knows nothing of the flow protocol or the time loop: it imports only
:mod:`rheodem.config` and itself.
"""
