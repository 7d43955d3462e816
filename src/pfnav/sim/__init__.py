"""Simulators: the paper's along-track drive (``drive1d``), the 3-D drive and walk
(``drive3d``)."""
