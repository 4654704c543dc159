"""Measurements on the running twin, made the way the rig is measured (paper Section 3).

``sensitivity``: ``S_ii`` from noise and stepped-sine excitation through the
firmware's test-signal registers (Eq. 7, Fig. 6). ``campbell``: the measured
Campbell diagram of a sensor from a run-up log (Fig. 7B).
"""
