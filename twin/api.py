"""The twin's Python interface for scripts and notebooks: thin, documented wrappers.

Every function here calls the same code as the ``twin`` command line; the wrappers only choose
sensible defaults and return arrays in SI units (speeds in rpm where the name says ``_rpm``).
``import twin`` stays light: these names are loaded on first use (``twin.load_rig`` imports
this module).

Example
-------
>>> import twin
>>> rig = twin.load_rig("scenarios/rigs/reference.toml")
>>> run = twin.simulate("scenarios/smoke.toml")          # 0.3 s at 40 kHz
>>> run.summary["within_limits"]
True

Functions
---------
load_rig, load_scenario, load_params
    Read a rig, a scenario or a controller parameter set (strict TOML; a bad file raises
    :class:`twin.errors.InputError` naming file, key and allowed range).
simulate
    Run a scenario on the nonlinear 40 kHz twin, optionally writing the full-rate MCAP log.
log_channels, read_log
    The channels of a run log, and one channel as time and value arrays.
campbell
    Campbell diagram of a rig (AMBs as springs) or of the controlled rig.
sensitivity
    Sensitivity functions ``S_ii`` of the linear closed loop (paper Eq. 7) with ISO 14839-3 zones.
measure_sensitivity
    ``S_ii`` measured on the running nonlinear twin by noise excitation (paper Fig. 6).
gamma
    ``Gamma(Omega)`` of a parameter set (paper Eq. 23).
design_controller
    A structured multi-speed H-infinity design at one bias current (paper Section 3).
record_adc, run_firmware
    The ADC codes of a closed-loop run, and the bit-exact fixed-point controller run over codes.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["load_rig", "load_scenario", "load_params", "simulate", "log_channels", "read_log", "LogChannel",
           "campbell", "sensitivity", "Sensitivity", "measure_sensitivity", "gamma", "design_controller", "record_adc",
           "run_firmware", "FirmwareRun"]


def load_rig(path):
    """Read and validate a rig file.

    Parameters
    ----------
    path : str or Path
        Rig TOML file (e.g. ``scenarios/rigs/reference.toml``); keys in ``docs/rig-and-scenarios.md``.

    Returns
    -------
    twin.inputs.rig.RigSpec
        The rig in SI units (``rig.name``, ``rig.rotor``, ``rig.amb``, ``rig.max_speed_rad_s``, ...).
    """
    from twin.inputs.rig import load_rig as _load
    return _load(path)


def load_scenario(path):
    """Read and validate a scenario file (and check that its rig and controller files exist).

    Parameters
    ----------
    path : str or Path
        Scenario TOML file; paths inside it are relative to the file.

    Returns
    -------
    twin.inputs.scenario.Scenario
        ``name``, ``rig_path``, ``controller``, ``seed``, ``duration_s`` (s), the speed segments,
        switches and faults.
    """
    from twin.inputs.scenario import load_scenario as _load
    return _load(path)


def load_params(path):
    """Read a controller parameter set (``firmware_model/params/*.toml``).

    Returns
    -------
    firmware_model.params.ParameterSet
        Gains in SI units (A/m, A s/m, V/A, ...) and ``bias_current_a`` (A).
    """
    from firmware_model.params import load_params as _load
    return _load(path)


def _scenario(scenario):
    return load_scenario(scenario) if isinstance(scenario, (str, Path)) else scenario


def _rig(rig):
    return load_rig(rig) if isinstance(rig, (str, Path)) else rig


def _params(params):
    return load_params(params) if isinstance(params, (str, Path)) else params


def simulate(scenario, *, log=None, seed=None, seconds=None, float_controller=False, rotor_losses=True,
             progress=False, overwrite=False):
    """Run a scenario on the nonlinear twin (one 25 us FPGA main cycle per tick).

    Parameters
    ----------
    scenario : str, Path or Scenario
        The scenario (its rig and controller files are read from it).
    log : str or Path, optional
        Write the exact full-rate log to this ``.mcap`` file (about 6 MB per simulated second);
        default: no log.
    seed : int, optional
        Override the scenario's noise seed.
    seconds : float, optional
        Stop after this much simulated time (s), e.g. to look at the start of a long run-up.
    float_controller : bool
        Run the float64 reference controller instead of the bit-exact fixed-point firmware.
    rotor_losses : bool
        Meter the AMB rotor losses from the run's own pole fluxes (rigs with ``[losses]``).
    progress : bool
        Print a progress line to stderr.
    overwrite : bool
        Replace an existing ``log`` file.

    Returns
    -------
    twin.sim.runner.RunResult
        ``summary`` (the ``<name>.summary.json`` dict: SI values, speeds in rpm), ``envelope``
        (per 10 ms window, see ``twin.sim.state``), ``sync_rpm`` (speed bins, rpm) and
        ``sync_amp_m`` ((3, nbin) forward 1x amplitude in m at the upper sensor, lower sensor and
        specimen), ``events``.
    """
    from twin.sim.runner import simulate as _simulate
    scn = _scenario(scenario)
    if seed is not None:
        scn = dataclasses.replace(scn, seed=int(seed))
    rig = load_rig(scn.rig_path)
    max_ticks = None
    if seconds is not None:
        if not seconds > 0:
            raise ValueError(f"seconds must be > 0, got {seconds!r}")
        max_ticks = int(round(seconds * rig.amplifier.main_cycle_hz)) if rig.amplifier else None
    if log is None:
        return _simulate(scn, rig=rig, progress=progress, max_ticks=max_ticks,
                         float_controller=float_controller, rotor_losses=rotor_losses)
    from twin.sim.logio import BlockLogger, open_log
    scn = dataclasses.replace(scn, log="full")
    writer = open_log(Path(log), scn, rig, overwrite=overwrite)
    try:
        res = _simulate(scn, rig=rig, log_writer=BlockLogger(writer), progress=progress, max_ticks=max_ticks,
                        float_controller=float_controller, rotor_losses=rotor_losses)
    except BaseException as exc:
        writer.close(complete=False, reason=f"{type(exc).__name__}: {exc}")
        raise
    writer.close(complete=max_ticks is None, reason="" if max_ticks is None else f"stopped after {seconds} s")
    return res


@dataclass
class LogChannel:
    """One full-rate channel of a run log.

    Attributes
    ----------
    time_s : ndarray (n,)
        Time of every row from the start of the run (s).
    values : ndarray (n, nfields)
        The values in the channel's SI unit.
    fields : list of str
        The column names (e.g. ``node3_amb_upper_x``).
    unit : str
        The SI unit of the values.
    """
    time_s: np.ndarray
    values: np.ndarray
    fields: list
    unit: str

    def __getitem__(self, field: str) -> np.ndarray:
        """The column ``field`` as an array (n,)."""
        return self.values[:, self.fields.index(field)]


def log_channels(path) -> dict:
    """The full-rate channels of a run log: ``{name: {"fields": [...], "unit": ..., ...}}``."""
    from twin.runlog.reader import log_info
    return log_info(path).channels


def read_log(path, channel, *, t_from=None, t_to=None) -> LogChannel:
    """Read one full-rate channel of a ``.mcap`` run log into arrays.

    Parameters
    ----------
    path : str or Path
        The log (``twin run``'s ``<name>.mcap`` or :func:`simulate`'s ``log``).
    channel : str
        A channel name from :func:`log_channels` (e.g. ``"deflection"``, ``"control_current"``).
    t_from, t_to : float, optional
        Time window ``[t_from, t_to)`` in s from the start of the run.

    Returns
    -------
    LogChannel
    """
    from twin.runlog.reader import log_info
    from twin.runlog.reader import read_log as _read
    info = log_info(path)
    ticks, values = _read(path, channel, t_from, t_to)
    meta = info.channels[channel]
    return LogChannel(ticks * (info.tick_ns * 1e-9), values, list(meta["fields"]), str(meta.get("unit", "")))


def campbell(rig, speeds_rpm, *, controller=None, amb_spring_n_per_m=None, with_stator=False,
             include_pmsm=False, fmax_hz=2000.0):
    """Campbell diagram: damped natural frequencies over speed, whirl, critical speeds.

    Parameters
    ----------
    rig : str, Path or RigSpec
    speeds_rpm : array_like
        Spin speeds (rpm).
    controller : str, Path or ParameterSet, optional
        Close the loop with this parameter set (the paper's Fig. 5 plant with stator and PMSM;
        rotor modes only). Default: the AMBs as isotropic springs.
    amb_spring_n_per_m : float, optional
        Spring rate of the AMBs (N/m); default the rig's ``reduction.reference_support_stiffness_n_per_m``.
    with_stator, include_pmsm : bool
        Springs only: add the stator bodies / the PMSM's negative stiffness.
    fmax_hz : float
        Highest frequency reported (Hz).

    Returns
    -------
    twin.analysis.campbell.CampbellResult
        ``speeds_rpm``, ``branches_hz`` (nbranch, nspeed), ``branch_whirl`` (+1 forward, -1
        backward), ``critical_speeds_rpm``; ``to_json()``.
    """
    rig = _rig(rig)
    speeds = np.asarray(speeds_rpm, float)
    if controller is not None:
        from twin.analysis.closedloop import closed_loop_campbell
        from twin.inputs.rig import require_controlled_rig
        require_controlled_rig(rig, "a closed-loop Campbell diagram")
        ps = _params(controller)
        return closed_loop_campbell(rig, lambda rpm: ps, speeds, fmax_hz=fmax_hz)
    from twin.analysis.campbell import run_campbell
    return run_campbell(rig, speeds, amb_spring_n_per_m=amb_spring_n_per_m, with_stator=with_stator,
                        include_pmsm=include_pmsm, fmax_hz=fmax_hz)


@dataclass
class Sensitivity:
    """``|S_ii(j w)|`` of the linear closed loop at several speeds.

    Attributes
    ----------
    frequency_hz : ndarray (nfreq,)
    speeds_rpm : ndarray (nspeed,)
    db : ndarray (nspeed, 4, nfreq)
        ``20 log10 |S_ii|`` (dB), channels ``upper_x, upper_y, lower_x, lower_y``.
    """
    frequency_hz: np.ndarray
    speeds_rpm: np.ndarray
    db: np.ndarray
    channels: tuple = ("upper_x", "upper_y", "lower_x", "lower_y")

    @property
    def peak_db(self) -> np.ndarray:
        """(nspeed, 4) the peak of each ``|S_ii|`` (dB)."""
        return self.db.max(axis=2)

    @property
    def zones(self) -> list:
        """Per speed and channel the ISO 14839-3 zone of the peak (A < 9.5, B < 12, C < 14 dB, else D)."""
        from twin.analysis.closedloop import iso_zone
        return [[iso_zone(float(p)) for p in row] for row in self.peak_db]


def sensitivity(rig, params, speeds_rpm=(0.0, 15_000.0, 30_000.0), freqs_hz=None) -> Sensitivity:
    """The diagonal sensitivity functions ``S_ii`` of the linearised closed loop (paper Eq. 7).

    Parameters
    ----------
    rig : str, Path or RigSpec
        A rig with AMBs (``scenarios/rigs/reference.toml``).
    params : str, Path or ParameterSet
        The controller; its ``bias_current_a`` sets the linearisation.
    speeds_rpm : array_like
        Spin speeds (rpm).
    freqs_hz : array_like, optional
        Frequencies (Hz); default 600 points log-spaced over 1 Hz-5 kHz (as ``twin sensitivity``).

    Returns
    -------
    Sensitivity
    """
    from twin.analysis.closedloop import sensitivity_curves
    from twin.inputs.rig import require_controlled_rig
    rig = _rig(rig)
    require_controlled_rig(rig, "a sensitivity function")
    f = np.logspace(0.0, np.log10(5000.0), 600) if freqs_hz is None else np.asarray(freqs_hz, float)
    speeds = np.asarray(speeds_rpm, float)
    return Sensitivity(f, speeds, sensitivity_curves(rig, _params(params), speeds, f))


def measure_sensitivity(scenario, *, speed_rpm, channels=("upper_x",), seconds=16.0, excitation="noise",
                        params=None, seed=None, progress=False):
    """Measure ``|S_ii|`` on the running nonlinear twin, as on the rig (paper Fig. 6).

    Band-limited noise (1 um RMS) is added to one channel's position code through the firmware's
    test-signal register with the rotor held at ``speed_rpm``; ``S_ii = P_ny / P_nn`` with its coherence.

    Parameters
    ----------
    scenario : str, Path or Scenario
        Supplies the rig, its options and (unless ``params``) the controller in force at that speed.
    speed_rpm : float
        The held speed (rpm).
    channels : sequence of str
        Subset of ``upper_x, upper_y, lower_x, lower_y``.
    seconds : float
        Simulated time per channel (s); 16 s resolve the low frequencies, 1-2 s give a quick look.
    excitation : "noise" or "sine"
    params : str or Path, optional
        The controller to measure instead of the scenario's.

    Returns
    -------
    twin.measure.sensitivity.SensitivityMeasurement
        ``frequency_hz`` and per channel ``measured_db``, ``coherence``, ``analytic_db``; ``to_json()``.
    """
    from twin.measure.sensitivity import measure
    scn = _scenario(scenario)
    return measure(load_rig(scn.rig_path), scn, speed_rpm=float(speed_rpm), channels=tuple(channels),
                   excitation=excitation, seconds=float(seconds),
                   controller=None if params is None else Path(params), seed=seed, progress=progress)


def gamma(rig, params, speeds_rpm=None, *, refine=True, comp_from_rpm=13_000.0):
    """``Gamma(Omega) = max(||G_zw||, max_i |W_S S_ii|)`` of one parameter set (paper Eq. 23).

    Parameters
    ----------
    rig : str, Path or RigSpec
    params : str, Path or ParameterSet
        The controller; its ``bias_current_a`` (A) sets the plant.
    speeds_rpm : array_like, optional
        Speeds (rpm); default 300 over 0-30,000 rpm (about half a minute), as ``twin gamma``.
    refine : bool
        Refine every local maximum in speed (golden section), so ``Gamma_max`` is the maximum over
        the continuous range.
    comp_from_rpm : float
        For a set with its force-free compensation on: the speed (rpm) from which the notch runs.

    Returns
    -------
    twin.design.gamma.GammaCurve
        ``speeds_rpm``, ``Gamma``, ``G_norm``, ``S_weighted`` (inf where the loop is unstable),
        ``Gamma_max``, ``Gamma_min``. The set is permissible if ``Gamma_max <= 1``.
    """
    from twin.design import structure as S
    from twin.design.gamma import SPEEDS_RPM, gamma_curve
    from twin.design.plant import PlantModel
    from twin.inputs.rig import require_controlled_rig
    rig = _rig(rig)
    require_controlled_rig(rig, "Gamma(Omega)")
    ps = _params(params)
    theta, st = S.from_params(ps)
    from twin.design.compensation import DesignCompensation
    pm = PlantModel(rig, ps.bias_current_a, lower_bias_a=ps.bias_pair[1] if ps.dissimilar else None,
                    compensation=DesignCompensation.of_params(ps, comp_from_rpm))
    return gamma_curve(pm, theta, st, SPEEDS_RPM if speeds_rpm is None else np.asarray(speeds_rpm, float),
                       refine=refine)


def design_controller(rig, bias_a, *, out=None, name=None, starts=4, seed=1, max_evaluations=None, max_minutes=None,
           g_speeds_rpm=None, s_speeds_rpm=None, max_rounds=None, s_objective="full", gamma_speeds_rpm=None,
           log=None, **options):
    """A structured multi-speed H-infinity design at one bias current (paper Section 3).

    Parameters
    ----------
    rig : str, Path or RigSpec
    bias_a : float
        Bias current I_B (A).
    out : str or Path, optional
        Write ``N.toml``, ``N.design.json`` and ``N.gamma.png`` into this folder.
    name : str, optional
        Default ``opt_ib_4p3`` for 4.3 A.
    starts, seed : int
        Random starts besides the scaled run-up PID, and their seed.
    max_evaluations : int, optional
        Budget in objective evaluations (reproducible on any machine); ``max_minutes`` in wall time.
    g_speeds_rpm, s_speeds_rpm : sequence of float, optional
        Start the speed-set iteration from exactly these design speeds (rpm).
    max_rounds : int, optional
        Rounds of the speed-set iteration.
    s_objective : "full" or "diagonal"
        ``W_S S`` as the full matrix (the paper's Eq. 22) or its diagonal.
    gamma_speeds_rpm : sequence of float, optional
        Evaluate ``Gamma(Omega)`` at these speeds instead of 300 (quick looks).
    log : callable, optional
        Progress messages (default: none).
    **options
        Passed to :func:`twin.design.procedure.design` (``method``, ``s_bound``, ``start_params``, ...), and
        the levers below the paper's bias: ``lower_bias_a`` (the lower bearing's bias, A),
        ``compensation`` (the force-free notch, e.g. ``{"mode": "force_free", "gain_per_s": [60, 60],
        "phase_deg": [-30, -60], "from_rpm": 13000}``), ``position_noise_m`` (Eq. 14's level, m).

    Returns
    -------
    twin.design.procedure.DesignResult
        ``params`` (a ParameterSet), ``gamma``, ``gamma_exact``, ``feasible``, ``curve`` (GammaCurve),
        ``speeds_G_rpm``, ``speeds_S_rpm``, ``evaluations``; ``to_json()``.
    """
    from twin.design.procedure import MAX_ROUNDS
    from twin.design.procedure import design as _design
    from twin.design.sweep import bias_tag
    from twin.inputs.rig import require_controlled_rig
    rig = _rig(rig)
    require_controlled_rig(rig, "a controller design")
    speeds = None
    if g_speeds_rpm is not None or s_speeds_rpm is not None:
        speeds = {"G": list(g_speeds_rpm or [0.0, 31_000.0]), "S": list(s_speeds_rpm or [0.0, 31_000.0])}
    name = name or bias_tag(float(bias_a))
    r = _design(rig, float(bias_a), name=name, starts=starts, seed=seed, design_speeds=speeds,
                exact_speeds=speeds is not None, max_rounds=MAX_ROUNDS if max_rounds is None else max_rounds,
                s_objective=s_objective, gamma_speeds_rpm=gamma_speeds_rpm, max_evaluations=max_evaluations,
                time_budget_s=None if max_minutes is None else 60.0 * max_minutes,
                log=log or (lambda *msg: None), **options)
    if out is not None:
        from twin.design.report import write_design
        Path(out).mkdir(parents=True, exist_ok=True)
        write_design(r, Path(out), rig_source=str(rig.source))
    return r


def record_adc(scenario, *, ticks=4000):
    """The ADC codes the firmware sees in a closed-loop run of a scenario (the start of it).

    Parameters
    ----------
    scenario : str or Path
    ticks : int
        At most this many ticks (25 us each); the recording also stops before the first
        controller switch.

    Returns
    -------
    adc : ndarray of int64 (n, 8)
        Position codes (upper x, y, lower x, y) then current codes, per tick.
    params : Path
        The parameter set in force during those ticks.
    """
    from twin.sim.runner import record_adc as _record
    adc, params, _ = _record(scenario, ticks=int(ticks))
    return adc, params


@dataclass
class FirmwareRun:
    """The fixed-point controller's outputs over a block of ticks.

    Attributes
    ----------
    duty : ndarray of int64 (n, 4)
        PWM duty codes per tick (channels upper x, y, lower x, y); volts = code x the amplifier's
        volts per count.
    state : ndarray of int64 (nstate,)
        The datapath state after the last tick (``firmware_model/DATAPATH.md``).
    counters : ndarray of int64 (ncounter,)
        Saturation and clamp counters.
    trace : ndarray of int64 (n, nstate) or None
        The state after every tick (``trace=True``).
    """
    duty: np.ndarray
    state: np.ndarray
    counters: np.ndarray
    trace: np.ndarray | None = None


def run_firmware(params, adc_codes, *, rig=None, trace=False) -> FirmwareRun:
    """Run the bit-exact fixed-point controller (the FPGA datapath) over ADC codes.

    Parameters
    ----------
    params : str, Path or ParameterSet
        The controller parameter set, quantised into the register file.
    adc_codes : array_like of int (n, 8)
        ADC codes per tick (e.g. from :func:`record_adc`).
    rig : str, Path or RigSpec, optional
        The rig whose ``[amplifier]`` (supply, tick) the registers are compiled for; default the
        reference amplifier (54 V, 40 kHz).
    trace : bool
        Also return the state after every tick.

    Returns
    -------
    FirmwareRun
    """
    from firmware_model.kernel import fw_run, make_counters, make_state
    from firmware_model.params import DEFAULT_AMPLIFIER, Amplifier, build_registers
    amp = DEFAULT_AMPLIFIER
    if rig is not None:
        rig = _rig(rig)
        amp = Amplifier.from_rig(rig.amplifier, rig.source)
    regs = build_registers(_params(params), amp).regs
    adc = np.ascontiguousarray(adc_codes, dtype=np.int64)
    if adc.ndim != 2 or adc.shape[1] != 8:
        raise ValueError(f"adc_codes must be (n, 8), got {adc.shape}")
    state, counters = make_state(), make_counters()
    duty = np.zeros((len(adc), 4), np.int64)
    tr = np.zeros((len(adc) if trace else 0, len(state)), np.int64)
    fw_run(regs, state, counters, adc, duty, tr)
    return FirmwareRun(duty, state, counters, tr if trace else None)
