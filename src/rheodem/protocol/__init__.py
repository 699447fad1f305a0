"""What the flow does in time: the imposed flow laws (:mod:`~rheodem.protocol.flow`), the run's
clock of samples, frames and segments (:mod:`~rheodem.protocol.schedule`) and the derived
dimensionless groups (:mod:`~rheodem.protocol.groups`).

Imports go one way: ``flow`` <- ``schedule``, ``flow`` <- ``groups``; the protocol may use the
model (the schedule names :class:`~rheodem.model.state.State`), the model never the protocol.
"""
