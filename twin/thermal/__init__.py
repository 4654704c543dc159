"""Rotor losses, temperatures over fatigue cycles and the test planner (paper Section 4, Figs. 15-16).

Modules, each one idea, imports pointing down:

* :mod:`twin.thermal.params` — the rig's ``[losses]`` and ``[thermal]`` tables, read strictly;
* :mod:`twin.thermal.losses` — the loss models (Steinmetz/Bertotti remagnetisation, copper, PMSM);
* :mod:`twin.thermal.network` — the lumped thermal network (capacities, conduction, radiation, water)
  and its numba integrator;
* :mod:`twin.thermal.cycle` — a fatigue cycle, its cycle-averaged losses, integration over cycles
  and the periodic steady state; :mod:`twin.thermal.run` — a fatigue scenario's thermal run;
* :mod:`twin.thermal.calibration` — least squares of ``[losses]``/``[thermal]`` values to the
  paper's Section 4 facts;
* :mod:`twin.thermal.planner` — the shortest ``t_15k`` per bias and the test days;
* :mod:`twin.thermal.rotorloss` — the running twin's AMB rotor losses from its own pole fluxes;
* :mod:`twin.thermal.figures` — Fig. 15-like figures; :mod:`twin.thermal.view` — a thermal run in Rerun;
  :mod:`twin.thermal.bench` — the planner benchmark; :mod:`twin.thermal.cli` — ``twin thermal``,
  ``twin plan fatigue``, ``twin calibrate-thermal``.
"""
