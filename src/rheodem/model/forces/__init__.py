"""Forces, torques and stresslets of MODEL.md, one module per interaction.

:mod:`.stokes` (one-body drag), :mod:`.lubrication`, :mod:`.contact`,
:mod:`.repulsion`, :mod:`.attraction`; :mod:`.pairs` runs the pair loop;
:mod:`.parameters` turns a validated config into the kernels' parameter vector.
"""
