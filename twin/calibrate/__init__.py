"""Calibration of a rig and its run-up controller pair to measured facts (``twin calibrate``).

Modules, in the order a calibration uses them:

* :mod:`~twin.calibrate.targets`: the calibration file (tunables with bounds
  and priors, targets with value, tolerance, weight and source), validated;
* :mod:`~twin.calibrate.model`: the :class:`~twin.calibrate.model.Setup`
  (rig + low/high-speed controller sets) and how a named tunable changes it;
* :mod:`~twin.calibrate.evaluate`: the model value of every target quantity
  (sensitivity peaks, 1x peaks, amplitudes, ratios, prominences) and stability,
  the 1x ones from the linear closed loop's steady-state unbalance response as
  influence coefficients per unbalance plane (:mod:`twin.analysis.unbalance_response`,
  shared with the run-up check and the tests of the simulator);
* :mod:`~twin.calibrate.fit`: ``scipy.optimize.least_squares`` over the
  tunables (phases first from several starts, then everything);
* :mod:`~twin.calibrate.write`, :mod:`~twin.calibrate.report`,
  :mod:`~twin.calibrate.outputs`: the calibrated files (comments kept), the
  before/after tables, and the whole hand-off;
* :mod:`~twin.calibrate.runup`: the check on the nonlinear twin, a simulated
  run-up's 1x against the linear prediction.
"""
