"""Controller design as in the paper's Section 3: structured multi-speed H-infinity tuning.

Modules, in the order the design uses them:

* :mod:`twin.design.weights`: the weighting functions of Eqs. 12-16 and 21;
* :mod:`twin.design.plant`: the weighted generalized plant ``P_W`` (Fig. 8) and the
  sensitivity plant ``P_W,S`` (Fig. 11A), as python-control ``StateSpace`` objects and
  as fast frequency responses (``P_W(j w)`` does not depend on the controller);
* :mod:`twin.design.structure`: the 22 parameters of Fig. 10A, their bounds, the
  controller's frequency response and its derivative, its state-space realisation;
* :mod:`twin.design.lft`: the closed loops (Eq. 10) in state space, stability, the exact
  H-infinity norm (slycot ``ab13dd`` through python-control);
* :mod:`twin.design.objective`: Eq. 22 on frequency grids, with gradients;
* :mod:`twin.design.minimax`: finite minimax by the epigraph form and SQP (generic);
* :mod:`twin.design.optimize`: stabilise, then minimise (several starts);
* :mod:`twin.design.gamma`: ``Gamma(Omega)`` of Eq. 23 over the speed range;
* :mod:`twin.design.procedure`: the speed-set iteration and one whole design;
* :mod:`twin.design.sweep`: the minimum-bias sweep (Fig. 12) as Dask tasks;
* :mod:`twin.design.explain`: what limits gamma (binding points, parameter sensitivities);
* :mod:`twin.design.report`: the files a design writes (parameter TOML, JSON, figures).
* :mod:`twin.design.bench`: ``twin design bench``, the design's speed on fixed reference problems.
* :mod:`twin.design.cli`: the commands ``twin design`` and ``twin gamma``, one module each
  (``cli_single``, ``cli_sweep``, ``cli_map``, ``cli_explain``, ``cli_bench``, ``cli_gamma``) on the
  options they share (:mod:`twin.design.cli_options`).
"""
