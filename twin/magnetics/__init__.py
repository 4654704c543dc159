"""Magnetics and electrics of the drive: the radial AMBs' description (spec), reluctance network
(network), linearisation (linearise), coil electrics (coil), and the PMSM (pmsm)."""
