"""Analysis of run outputs: rheology, microstructure, clusters (small compute objects)."""
