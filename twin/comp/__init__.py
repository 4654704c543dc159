"""Synchronous (1x) compensation on the twin: the generalized notch filter's stability per speed.

The compensation itself is firmware (``firmware_model``, datapath version 3, DATAPATH.md step 0b);
:mod:`twin.comp.stability` evaluates Herzog et al.'s criterion on the linear closed loop at every
speed a parameter set is used over and refuses a scenario whose set would be unstable.
"""
