"""One whole design (paper Sections 3.2-3.3): starts, the speed-set iteration of Eq. 23, checks.

1. The starts: the PID (given, or the run-up PID scaled to the bias, see :func:`pid_start`)
   and ``n`` random ones (:func:`twin.design.optimize.random_start`, one seeded generator);
   every start gets a short pass, the best two are minimised in full
   (:func:`twin.design.optimize.run_starts`). With more than two speeds in a given set
   (``exact_speeds``), all of that happens on the sets' end speeds and only the best result is then
   minimised on the whole sets (measured at 4.3 A on the dense speed sets: 1.0772 exact in 301 s,
   before polishes ran the trust method to convergence).
   ``warm``: one start, a converged design of a nearby problem, minimised by the trust method alone
   (the sweep's chains; 25-60 evaluations from a neighbour 0.1 A away).
2. Speed sets: ``G = S = {0, 31,000 rpm}`` (standstill and the paper's overshoot margin,
   always included). After each optimisation ``Gamma(Omega)`` is evaluated at 300 speeds
   (:mod:`twin.design.gamma`): while ``Gamma_max > 1`` and ``Gamma_min <= 1``, or
   ``Gamma_max <= 1`` but ``Gamma`` is not flat (``max/min > 1.01``), the worst speed joins
   the set whose norm is the larger there and the design is optimised again from its last
   result. It stops when ``Gamma`` is flat (permissible if ``Gamma_max <= 1``), when the worst
   speed is already in the set, or after ``max_rounds`` or the time budget. An infeasible bias
   (``Gamma_min > 1``: no permissible controller, a result, not an error) keeps adding the
   worst speed too, so it ships the minimax set over all speeds with ``feasible: false`` and
   ``infeasible_reason`` (:func:`next_speed`). With the diagonal S objective the curve also holds
   the full ``||W_S S|| / bound`` (:func:`criterion`): the bound must hold at every speed, not only
   at the design speeds, for a design to be permissible. ``--single-speed-rpm`` designs for ``G_zw``
   at one speed only (the paper's Fig. 10B example).
3. A current low-pass whose cut-off ends above 10 kHz is switched off at the end when that
   does not raise gamma by more than 0.1 % (the paper's "the LP was turned off").
4. The exact norms: every round ends with the checks of 4. and 5. before ``Gamma(Omega)``
   decides, so the stop rule judges the controller that is shipped. Gamma is confirmed by
   the exact H-infinity norm of every included closed loop
   (:func:`twin.design.lft.hinf_norm`); where it exceeds the grid value by more than
   0.1 %, its peak frequency joins that system's grid and the design is polished again
   (the sharp stages only; three times at most; ``exact_confirmed`` says whether the last
   check agreed within 0.1 % without adding points).
5. The firmware's own controller: the largest norm over the design systems with its Tustin
   realisation (:func:`twin.design.structure.controller_response` with ``dt_s``, below the
   20 kHz Nyquist frequency, refined around each peak) is compared with the continuous
   one (:func:`tustin_check`). Where they differ by more than 0.5 %, the Tustin loops join
   Eq. 22 beside the continuous ones and the design is polished, so gamma bounds both
   (``tustin.in_objective``). The exact algorithm needs a rational transfer function, so
   it confirms the continuous loops; the Tustin loops (``K(e^{j w T})``) are confirmed on
   the refined grid.
"""
from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from firmware_model.params import PARAMS_DIR, ParameterSet, load_params
from twin.design import optimize as O
from twin.design import structure as S
from twin.design.compensation import DesignCompensation
from twin.design.gamma import SPEEDS_RPM, GammaCurve, gamma_curve
from twin.design.lft import hinf_norm, lft
from twin.design.objective import F_MIN_HZ, RPM, S_FULL_BOUND, Problem, System, Batch, system_blocks
from twin.design.plant import N_W, N_Z, FrequencyBlocks, PlantModel, sensitivity_plant, weighted_plant
from twin.design.weights import DesignSpec

FLATNESS = 1.01
#: rounds of the speed-set iteration (an infeasible bias keeps adding speeds too, see :func:`next_speed`)
MAX_ROUNDS = 12
EXACT_TOLERANCE = 1e-3
#: largest difference of gamma between the firmware's Tustin controller and the continuous one
#: that the design accepts without taking the Tustin loops into Eq. 22 (0.5 %)
TUSTIN_TOLERANCE = 5e-3


@dataclass
class DesignResult:
    """Everything a design produced (``to_json`` gives the ``N.design.json`` keys)."""
    name: str
    bias_current_a: float
    params: ParameterSet
    theta: np.ndarray
    structure: S.Structure
    feasible: bool
    gamma: float
    gamma_exact: float
    curve: GammaCurve
    speeds_G_rpm: list
    speeds_S_rpm: list
    starts: list
    evaluations: int
    wall_time_s: float
    exact: list = field(default_factory=list)
    tustin: dict = field(default_factory=dict)
    rounds: list = field(default_factory=list)
    stop_reason: str = ""
    exact_confirmed: bool = False
    infeasible_reason: str = ""
    method: str = ""
    s_objective: str = "full"
    s_bound: float | None = None
    #: the lower bearing's bias where it differs (dissimilar bias), else None
    lower_bias_a: float | None = None
    #: the notch in the design model (:class:`twin.design.compensation.DesignCompensation`), else None
    compensation: DesignCompensation | None = None
    #: the position-noise level of Eq. 14 (m)
    position_noise_m: float = 1.0e-6

    def to_json(self) -> dict:
        def fin(a):
            return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float)]
        c = self.curve
        return {
            "name": self.name, "bias_current_a": self.bias_current_a, "feasible": self.feasible,
            "gamma": fin([self.gamma])[0], "gamma_exact": fin([self.gamma_exact])[0],
            "Gamma_max": None if not np.isfinite(c.Gamma_max) else c.Gamma_max,
            "Gamma_min": None if not np.isfinite(c.Gamma_min) else c.Gamma_min,
            "speeds_rpm": fin(c.speeds_rpm), "Gamma": fin(c.Gamma), "G_norm": fin(c.G_norm),
            "S_weighted": fin(c.S_weighted), "S_weighted_upper": fin(c.S_weighted_channels[:, :2].max(axis=1)),
            "S_weighted_lower": fin(c.S_weighted_channels[:, 2:].max(axis=1)),
            "design_speeds_G_rpm": self.speeds_G_rpm, "design_speeds_S_rpm": self.speeds_S_rpm,
            "starts": self.starts, "objective_evaluations": self.evaluations, "wall_time_s": self.wall_time_s,
            "exact_norms": self.exact, "exact_confirmed": self.exact_confirmed, "tustin": self.tustin, "rounds": self.rounds,
            "stop_reason": self.stop_reason, "infeasible_reason": self.infeasible_reason, "method": self.method,
            "s_objective": self.s_objective, "s_full_bound": self.s_bound,
            "S_full_weighted": None if c.S_full is None else fin(c.S_full),
            "S_full_weighted_max": None if c.S_full is None else float(np.max(c.S_full)),
            "parameters": {n: float(v) for n, v in zip(S.NAMES, self.theta)},
            "current_lowpass_enabled": list(self.structure.current_lowpass),
            "lower_bias_current_a": self.lower_bias_a,
            "compensation": None if self.compensation is None else self.compensation.record(),
            "position_noise_m": self.position_noise_m,
        }


def pid_start(bias_a: float) -> ParameterSet:
    """The run-up's 4.3 A PID with the position gains scaled by ``I_B / 4.3 A``.

    ``k_x`` grows with ``I_B^2`` and ``k_i`` with ``I_B``, so the gain that holds the
    negative stiffness, ``|k_x|/k_i``, grows with ``I_B``; the current loop is kept.
    """
    ps = load_params(PARAMS_DIR / "pid_runup_high_speed.toml")
    r = bias_a / ps.bias_current_a

    def scale(p):
        return dataclasses.replace(p, kp_a_per_m=p.kp_a_per_m * r, ki_a_per_m_s=max(p.ki_a_per_m_s * r, 1e3),
                                   kd_a_s_per_m=p.kd_a_s_per_m * r)
    return dataclasses.replace(ps, name="pid_start", bias_current_a=bias_a, command_limit_a=bias_a,
                               pos_upper=scale(ps.pos_upper), pos_lower=scale(ps.pos_lower))


def exact_norms(pm: PlantModel, problem: Problem, theta, st) -> list[dict]:
    """Exact H-infinity norm of every included continuous closed loop, with the grid value beside it."""
    K = S.controller_ss(theta, st)
    out = []
    for sys, (g, fg) in zip(problem.systems, problem.peaks(theta, st)):
        if sys.dt_s is not None:
            continue
        om = sys.speed_rpm * RPM
        if sys.kind == "G":
            e, fe = hinf_norm(lft(weighted_plant(pm, om), K, N_W, N_Z))
        elif sys.mode == "diagonal":        # the largest diagonal element (x and y alike: upper and lower)
            WS = lft(sensitivity_plant(pm, om), K, 4, 4)
            e, fe = max(hinf_norm(WS[i, i]) for i in (0, 2))
        else:
            e, fe = hinf_norm(lft(sensitivity_plant(pm, om), K, 4, 4))
            e /= sys.bound
        out.append({"kind": sys.kind, "mode": sys.mode, "speed_rpm": sys.speed_rpm, "grid": g, "grid_peak_hz": fg,
                    "exact": e, "exact_peak_hz": fe})
    return out


def firmware_tick_s(pm: PlantModel) -> float:
    """The firmware controller's sample time (s): the rig's main PWM cycle."""
    return 1.0 / pm.rig.amplifier.main_cycle_hz


def tustin_check(pm: PlantModel, problem: Problem, theta, st) -> dict:
    """Largest norm over the design systems with the firmware's Tustin controller vs the continuous one.

    The Tustin loops are evaluated on the design grids below the 20 kHz Nyquist frequency,
    each refined around its largest point (as :mod:`twin.design.gamma` does); the
    continuous value is the grid value of Eq. 22 (the exact norms are beside it).
    """
    tick = firmware_tick_s(pm)
    pr = copy.copy(problem)
    pr.include_firmware_controller(tick)
    vals = {"continuous": 0.0, "tustin": 0.0}
    for sys, (g, f) in zip(pr.systems, pr.peaks(theta, st)):
        if sys.dt_s is not None:
            j = int(np.searchsorted(sys.freqs_hz, f))
            lo, hi = sys.freqs_hz[max(j - 1, 0)], sys.freqs_hz[min(j + 1, len(sys.freqs_hz) - 1)]
            fine = np.geomspace(max(lo, F_MIN_HZ), hi, 33)
            fb = system_blocks(pm, sys.kind, sys.speed_rpm, fine)
            if sys.mode == "bound":
                fb = FrequencyBlocks(fb.s, fb.P_zw / sys.bound, fb.P_zu / sys.bound, fb.P_yw, fb.P_yu)
            b = Batch([System(sys.kind, sys.speed_rpm, fine, fb, tick, sys.mode, sys.bound)])
            g = max(g, float(b.values(theta, st)[0].max()))
        key = "continuous" if sys.dt_s is None else "tustin"
        vals[key] = max(vals[key], g)
    vals["relative_difference"] = vals["tustin"] / vals["continuous"] - 1.0
    vals["in_objective"] = problem.firmware_dt_s is not None
    return vals


def _lowpass_choice(problem: Problem, x, st):
    """Switch off a current low-pass whose cut-off ended >= 10 kHz if gamma rises < 0.1 %."""
    theta = S.to_theta(x)
    base = problem.value(theta, st)
    for which, k in enumerate(S.CURRENT_LP):
        if st.current_lowpass[which] and theta[k] >= 10_000.0:
            trial = S.with_lowpass(st, which, False)
            if problem.value(theta, trial) <= base * 1.001:
                st = trial
                base = problem.value(theta, st)
    return st


def design(rig, bias_a: float, *, name: str, starts: int = 4, seed: int = 1,
           start_params: ParameterSet | None = None, single_speed_rpm: float | None = None,
           max_rounds: int = MAX_ROUNDS, max_iter: int = 40, max_polish: int = 3, gamma_speeds_rpm=None,
           time_budget_s: float | None = None, design_speeds: dict | None = None,
           method: str | None = None, exact_speeds: bool = False, s_objective: str = "full",
           s_bound: float = S_FULL_BOUND, spec=None, warm: bool = False, firmware_loops: bool = False,
           trust_ftol: float | None = None, max_evaluations: int | None = None, lower_bias_a: float | None = None,
           compensation: dict | None = None, position_noise_m: float | None = None, log=print) -> DesignResult:
    """A structured multi-speed H-infinity design at one bias current (see the module docstring).

    ``gamma_speeds_rpm`` replaces the 300 speeds of ``Gamma(Omega)`` (for quick looks and tests).
    ``design_speeds``: ``{"G": [...], "S": [...]}`` (rpm) to begin the speed-set iteration with,
    e.g. those of an earlier design continued from its result (``twin design --resume``); 0 and the
    overshoot speed are added unless ``exact_speeds`` (``--g-speeds-rpm``/``--s-speeds-rpm``: as given;
    a set not given is ``{0, overshoot}``). ``method``: the optimiser (:data:`twin.design.optimize.METHODS`).
    ``spec``: the weights' numbers (:class:`twin.design.weights.DesignSpec`, default the paper's).
    ``time_budget_s``: no new start, round or repeated optimisation begins after this wall time; the
    design then finishes with the exact-norm check (``stop_reason`` says so).
    ``max_evaluations``: the same after this many objective evaluations (of every round's problem and
    the start screen). Unlike the wall time it does not depend on the machine or its load, so a
    budgeted design (and a sweep of them) is the same on every run.
    ``warm``: the start is a converged design of a nearby problem (a neighbouring bias in a sweep, a
    resumed design): no random starts and no repeated optimisation, every round minimised by the trust
    method alone from where the last ended (:func:`twin.design.optimize.polish`).
    ``trust_ftol``: the trust method's relative tolerance in the polishes (default
    :data:`twin.design.optimize.TRUST_FTOL`, 1e-6; the sweep's chains use 1e-5, see ``twin design sweep``).
    ``firmware_loops``: the firmware's Tustin loops are in Eq. 22 from the start (the start's design
    had them there), instead of joining after the first check and costing a second minimisation.
    ``lower_bias_a``: the lower bearing's bias current where it differs from ``bias_a`` (the upper one's).
    ``compensation``: the synchronous notch in the loop, as :meth:`DesignCompensation.record` gives it
    (``mode``, ``gain_per_s`` and ``phase_deg`` per bearing, ``from_rpm``).
    ``position_noise_m``: the position noise of Eq. 14 instead of the paper's 1 um (its 0.4 um is the
    sensor noise without the target's scratches, which a runout compensation would remove).
    With ``starts`` and more than two speeds in a set (``exact_speeds``), the starts are screened on the
    sets' end speeds only (:func:`twin.design.optimize.run_starts`, ``screen_problem``), and the best
    is minimised on the whole sets by :func:`twin.design.optimize.minimise_warm`; with the trust method
    that ends with both methods, so the minimisation is not repeated (``_continue``).
    """
    def spent():
        """Objective evaluations so far: every round's problem and the start screen."""
        return used + problem.evaluations + (0 if screen is None else screen.evaluations)

    def over_budget():
        return ((time_budget_s is not None and time.perf_counter() - t0 > time_budget_s)
                or (max_evaluations is not None and spent() >= max_evaluations))

    budget = " and ".join(([f"{time_budget_s:.0f} s"] if time_budget_s is not None else [])
                          + ([f"{max_evaluations} evaluations"] if max_evaluations is not None else []))
    used, screen = 0, None

    speeds_gamma = SPEEDS_RPM if gamma_speeds_rpm is None else np.asarray(gamma_speeds_rpm, float)
    bound = s_bound if s_objective == "diagonal" else None      # the full ||W_S S|| bounded over all speeds
    t0 = time.perf_counter()
    comp = DesignCompensation.from_record(compensation)
    if position_noise_m is not None:
        spec = dataclasses.replace(spec or DesignSpec(), n_q_max_m=float(position_noise_m))
    pm = PlantModel(rig, bias_a, spec, lower_bias_a=lower_bias_a, compensation=comp)
    ps0 = start_params or pid_start(bias_a)
    ps0 = dataclasses.replace(ps0, bias_current_a=bias_a, command_limit_a=bias_a)
    theta0, st = S.from_params(ps0)
    st = S.Structure(bias_a, (True, True))          # the optimiser may use both current low-passes
    if not ps0.cur_upper.lowpass_enabled:
        theta0[S.CURRENT_LP[0]] = S.UPPER[S.CURRENT_LP[0]]
    if not ps0.cur_lower.lowpass_enabled:
        theta0[S.CURRENT_LP[1]] = S.UPPER[S.CURRENT_LP[1]]
    rng = np.random.default_rng(seed)
    x_pid = S.to_x(theta0)
    first = "pid" if start_params is None else "given"      # the scaled run-up PID, or --start / --resume
    start_list = [(first, x_pid)] + [(f"random{k + 1}", O.random_start(x_pid, rng)) for k in range(starts)]
    ov = pm.spec.overshoot_speed_rpm
    if single_speed_rpm is not None:
        sets = {"G": [float(single_speed_rpm)], "S": []}
    elif design_speeds is not None and exact_speeds:
        sets = {k: sorted(set(float(v) for v in design_speeds.get(k, [0.0, ov]))) for k in ("G", "S")}
    elif design_speeds is not None:
        sets = {k: sorted(set(float(v) for v in design_speeds[k]) | {0.0, ov}) for k in ("G", "S")}
    else:
        sets = {"G": [0.0, ov], "S": [0.0, ov]}
    problem = Problem(pm, sets["G"], sets["S"], st, theta=theta0, s_objective=s_objective, s_bound=s_bound,
                      firmware_dt_s=firmware_tick_s(pm) if firmware_loops else None)

    def on_start(k, n, r):
        log(f"  pass {k}/{n} ({r.label}{', minimised' if r.refined else ', short pass'}): "
            + (f"gamma {r.gamma_grid:.4f}" if r.stabilised else "could not be stabilised")
            + f", {r.evaluations} evaluations")

    rounds, start_summary = [], []
    x_best = None
    stop = ""
    exact, confirmed, tust = [], False, {}
    curve = None
    kind, worst, prev = None, None, None   # the speed that joined last and the round before (set from round 2)
    for rnd in range(1, max_rounds + 1):
        log(f"round {rnd}: G at {_fmt(sets['G'])} rpm, S at {_fmt(sets['S'])} rpm")
        repeat = not warm               # optimise again from the result (_continue)
        if x_best is not None and not problem.stable(S.to_theta(x_best)):
            # the speed that joined was the worst because the loop is unstable there: stabilise it first
            xs = O.stabilise(problem, x_best, deadline=over_budget)
            if xs is None:
                stop = f"the set could not be made to stabilise {worst:,.0f} rpm as well"
                log(f"  {stop}")
                sets[kind].remove(worst)
                used += problem.evaluations - prev.evaluations     # spent() counts prev's own again
                problem = prev
                break
            x_best = xs
        if x_best is None and warm:
            xs = O.stabilise(problem, x_pid, deadline=over_budget)
            if xs is None:
                stop = "the given start could not be stabilised"
                log(f"  {stop}")
                x_best = x_pid
                break
            x_best = O.polish(problem, xs, max_iter, method, deadline=over_budget, ftol=trust_ftol)
            start_summary = [{"label": first, "stabilised": True, "gamma": problem.value(S.to_theta(x_best)),
                              "minimised": True, "warm": True, "evaluations": problem.evaluations}]
            log(f"  warm from the {first} set: gamma {start_summary[0]['gamma']:.4f}, "
                f"{problem.evaluations} evaluations")
        elif x_best is None:
            ends = {k: sorted({v[0], v[-1]}) if v else [] for k, v in sets.items()}
            if starts and single_speed_rpm is None and any(len(ends[k]) < len(sets[k]) for k in sets):
                screen = Problem(pm, ends["G"], ends["S"], st, theta=theta0, s_objective=s_objective,
                                 s_bound=s_bound)
                log(f"  starts screened at G {_fmt(ends['G'])}, S {_fmt(ends['S'])} rpm")
            res = O.run_starts(problem, start_list, progress=on_start, max_iter=max_iter, over_budget=over_budget,
                               method=method, screen_problem=screen)
            start_summary = [{"label": r.label, "stabilised": r.stabilised,
                              "gamma": r.gamma_grid if np.isfinite(r.gamma_grid) else None,
                              "gamma_short_pass": r.gamma_screen if np.isfinite(r.gamma_screen) else None,
                              "gamma_end_speeds": (r.gamma_screen_problem if screen is not None
                                                   and np.isfinite(r.gamma_screen_problem) else None),
                              "minimised": r.refined, "skipped_time_budget": r.skipped,
                              "evaluations": r.evaluations} for r in res]
            ok = [r for r in res if r.stabilised]
            if any(r.skipped for r in res):
                log(f"  budget of {budget} used: {sum(r.skipped for r in res)} starts skipped")
            if not ok:
                stop = "no start could be stabilised"
                log(f"  {stop}")
                x_best = x_pid
                break
            x_best = min(ok, key=lambda r: r.gamma_grid).x
            # a screened start already ended with both methods on these sets (O.minimise_warm)
            repeat = not (screen is not None and (method or O.DEFAULT_METHOD) in O.WARM_IS_FINAL)
        elif warm:
            x_best = O.polish(problem, x_best, max_iter, method, deadline=over_budget, ftol=trust_ftol)
        else:
            x_best = O.minimise(problem, x_best, max_iter=max_iter, method=method, deadline=over_budget)
        if repeat and not over_budget():
            x_best = _continue(problem, x_best, max_iter, log, method=method, deadline=over_budget)
        if problem.stable(S.to_theta(x_best)):
            x_best, exact, confirmed, tust = _finish(pm, problem, x_best, st, max_polish, max_iter, over_budget, log,
                                                     method=method, ftol=trust_ftol)
        gamma = problem.value(S.to_theta(x_best))
        curve = gamma_curve(pm, S.to_theta(x_best), st, speeds_gamma)
        rounds.append({"round": rnd, "G_rpm": list(sets["G"]), "S_rpm": list(sets["S"]), "gamma": gamma,
                       "Gamma_max": curve.Gamma_max, "Gamma_min": curve.Gamma_min})
        log(f"  gamma {gamma:.4f}; Gamma over 0-30,000 rpm {curve.Gamma_min:.4f} .. {curve.Gamma_max:.4f}")
        if single_speed_rpm is not None:
            stop = "single-speed design"
            break
        stop, kind, worst = next_speed(curve, sets, last_round=rnd == max_rounds, over_budget=over_budget(),
                                       budget=budget, s_bound=bound)
        if stop:
            break
        sets[kind] = sorted(sets[kind] + [worst])
        used += problem.evaluations
        prev = problem
        problem = Problem(pm, sets["G"], sets["S"], st, extra_hz=problem.extra, theta=S.to_theta(x_best),
                          firmware_dt_s=problem.firmware_dt_s, s_objective=s_objective, s_bound=s_bound)
    log(f"stop: {stop}")
    stabilised = problem.stable(S.to_theta(x_best))
    if stabilised:
        lp = _lowpass_choice(problem, x_best, st)
        if lp != st:
            st = problem.st = lp
            log(f"  current low-pass switched off (upper, lower: {not lp.current_lowpass[0]}, {not lp.current_lowpass[1]})")
            if not over_budget():
                # one variable fewer is another problem: its optimum may lie lower (measured at 2.4 A on the
                # dense sets: the upper low-pass at its bound was a KKT point at 1.1120; switched off, 1.1093)
                x_best = O.polish(problem, x_best, max_iter, method, deadline=over_budget, ftol=trust_ftol)
            x_best, exact, confirmed, tust = _finish(pm, problem, x_best, st, max_polish, max_iter, over_budget, log,
                                                     method=method, ftol=trust_ftol)
            curve = gamma_curve(pm, S.to_theta(x_best), st, speeds_gamma)
    theta = S.to_theta(x_best)
    if curve is None:                                # no start could be stabilised
        curve = gamma_curve(pm, theta, st, speeds_gamma)
    gamma = problem.value(theta, st)
    gamma_exact = max(e["exact"] for e in exact) if exact else np.inf
    # permissible means Eq. 23 over the whole speed range, for a single-speed design too (Fig. 10B meets
    # its weights at 22,500 rpm and is far from permissible elsewhere)
    feasible = bool(criterion(curve, bound).max() <= 1.0)
    ps = S.to_params(theta, st, name=name)
    if comp is not None:
        ps = dataclasses.replace(ps, compensation=comp.firmware())
    log(f"gamma {gamma:.4f} (grid), {gamma_exact:.4f} (exact); Gamma {curve.Gamma_min:.4f} .. "
        f"{curve.Gamma_max:.4f}; Tustin controller {100 * tust.get('relative_difference', np.nan):+.2f} %; "
        f"{'feasible' if feasible else 'not feasible'}")
    if feasible or single_speed_rpm is None:
        why = "" if feasible else infeasibility_reason(curve, gamma, stop, bound)
    else:
        k = int(np.argmax(curve.Gamma))
        why = (f"designed for G_zw at {single_speed_rpm:,.0f} rpm alone (gamma {gamma:.4f} there, W_S S not in "
               f"the design): over 0-30,000 rpm Gamma is {curve.Gamma_min:.4f} .. {curve.Gamma_max:.4f} "
               f"(largest at {curve.speeds_rpm[k]:,.0f} rpm), ||G_zw|| {np.min(curve.G_norm):.4f} .. "
               f"{np.max(curve.G_norm):.4f}")
    return DesignResult(name, bias_a, ps, theta, st, feasible, float(gamma), float(gamma_exact), curve,
                        list(problem.speeds["G"]), list(problem.speeds["S"]), start_summary,
                        spent(), time.perf_counter() - t0, exact, tust, rounds, stop, confirmed,
                        why, method or O.DEFAULT_METHOD, s_objective, s_bound if s_objective == "diagonal" else None,
                        lower_bias_a, comp, pm.spec.n_q_max_m)


def criterion(curve: GammaCurve, s_bound: float | None = None) -> np.ndarray:
    """Per speed, what must stay below 1: ``Gamma`` (Eq. 23), and with the diagonal S objective also
    ``||W_S S|| / s_bound`` (the full matrix within its bound over the whole range, not only at the
    design speeds)."""
    if s_bound is None or curve.S_full is None:
        return curve.Gamma
    return np.maximum(curve.Gamma, curve.S_full / s_bound)


def next_speed(curve: GammaCurve, sets: dict, *, last_round: bool = False, over_budget: bool = False,
               budget: str = "", s_bound: float | None = None):
    """The speed-set iteration's decision after a round: ``(stop_reason, "", None)`` or ``("", kind, speed)``.

    Stops when ``Gamma`` is flat (``Gamma_max <= FLATNESS Gamma_min``: permissible if also
    ``Gamma_max <= 1``, else the minimax set of an infeasible bias), when the budget or the
    rounds are used, or when the worst speed is already a design speed. Otherwise the worst
    speed (the maximum over the continuous range, :func:`twin.design.gamma.gamma_curve`) joins
    the set whose norm is the larger there. An infeasible bias (``Gamma_min > 1``) is not
    stopped early: it keeps adding the worst speed, so it ships the best controller over all
    speeds, not a two-speed design. ``s_bound`` (the diagonal S objective): the curve is
    :func:`criterion`, so a speed where the full ``||W_S S||`` exceeds its bound joins the S set.
    """
    c = criterion(curve, s_bound)
    flat = c.max() <= FLATNESS * c.min()
    if flat and c.max() > 1.0 and over_budget:     # not a verdict on the bias: the minimisation was cut short
        return f"budget of {budget} used before the minimisation converged (Gamma flat, above 1)", "", None
    if flat:
        return ("Gamma_max <= 1 and flat" if c.max() <= 1.0
                else "Gamma flat and above 1: no permissible controller found"), "", None
    if over_budget:
        return f"budget of {budget} used (Gamma not yet flat)", "", None
    k = int(np.argmax(c))
    kind = "G" if curve.G_norm[k] >= c[k] else "S"
    worst = float(round(curve.speeds_rpm[k], 1))
    if worst in sets[kind]:
        return "the worst speed is already a design speed", "", None
    if last_round:
        return "the last round (--max-rounds) is done (Gamma not yet flat)", "", None
    return "", kind, worst


def infeasibility_reason(curve: GammaCurve, gamma: float, stop: str, s_bound: float | None = None) -> str:
    """Why a design is not permissible (empty when it is): the paper's Eq. 23 criteria in words."""
    c = criterion(curve, s_bound)
    if c.max() <= 1.0:
        return ""
    if not np.isfinite(c.max()):
        return "the closed loop is unstable at some speed of 0-30,000 rpm"
    if curve.Gamma_max <= 1.0:
        k = int(np.argmax(curve.S_full))
        return (f"Gamma_max {curve.Gamma_max:.4f} <= 1, but the full ||W_S S|| {curve.S_full[k]:.3f} exceeds its "
                f"bound {s_bound:g} at {curve.speeds_rpm[k]:,.0f} rpm ({stop})")
    if curve.Gamma_min > 1.0:
        return (f"Gamma_min {curve.Gamma_min:.4f} > 1: no speed meets the weights (gamma {gamma:.4f}); "
                f"the set is the best found over all speeds ({stop})")
    return (f"Gamma_max {curve.Gamma_max:.4f} > 1 at {curve.speeds_rpm[int(np.argmax(curve.Gamma))]:,.0f} rpm "
            f"while Gamma_min {curve.Gamma_min:.4f} <= 1 ({stop})")


def _finish(pm, problem: Problem, x, st, max_polish: int, max_iter: int, over_budget, log, method=None,
            ftol=None):
    """Exact norms and the firmware's controller: polish until both agree with the grid.

    Each pass: the exact norm of every continuous loop (a peak the grid missed by more than
    0.1 % joins that system's grid) and the Tustin check (above :data:`TUSTIN_TOLERANCE`,
    the Tustin loops join Eq. 22); if either changed the problem, minimise again (at most
    ``max_polish`` times). Returns ``x, exact, exact_confirmed, tustin``.
    """
    for polish in range(max_polish + 1):
        theta = S.to_theta(x)
        exact = exact_norms(pm, problem, theta, st)
        missed = [e for e in exact if e["exact"] > e["grid"] * (1 + EXACT_TOLERANCE)]
        tust = tustin_check(pm, problem, theta, st)
        confirmed = not missed
        firmware = tust["relative_difference"] > TUSTIN_TOLERANCE and problem.firmware_dt_s is None
        if confirmed and not firmware:
            break
        if missed:
            log("  exact norm above the grid at " + ", ".join(f"{e['exact_peak_hz']:.1f}" for e in missed)
                + " Hz: adding grid points")
        for e in missed:
            f = e["exact_peak_hz"]
            pts = f * (1 + np.linspace(-0.01, 0.01, 21)) if f > 0.01 else np.geomspace(1e-5, 0.02, 12)
            problem.add_frequencies(e["kind"], e["speed_rpm"], pts)
        if firmware:
            log(f"  the firmware's Tustin controller is {100 * tust['relative_difference']:+.2f} %: "
                "its loops join the objective")
            problem.include_firmware_controller(firmware_tick_s(pm))
        if polish == max_polish or over_budget():
            break
        log("  polishing")
        x = O.polish(problem, x, max_iter, method, deadline=over_budget, ftol=ftol)
    return x, exact, confirmed, tust


def _continue(problem: Problem, x, max_iter: int, log, *, max_runs: int = 2, method=None,
              deadline=lambda: False):
    """Optimise again from the result while a run still lowers gamma by more than 1 %.

    The paper's answer to ``Gamma_min > 1`` is to "repeat the optimization"; a nonsmooth
    problem stalls at kinks that a fresh start of the smoothing schedule leaves (measured:
    1.27 -> 0.36 -> 0.349 on three runs of the 22,500 rpm design).
    """
    g = problem.value(S.to_theta(x))
    for _ in range(max_runs):
        if deadline():
            break
        xn = O.minimise(problem, x, max_iter=max_iter, method=method, deadline=deadline)
        gn = problem.value(S.to_theta(xn))
        if gn > 0.99 * g:
            return xn if gn < g else x
        log(f"  optimised again: gamma {g:.4f} -> {gn:.4f}")
        x, g = xn, gn
    return x


def _fmt(v):
    return "{" + ", ".join(f"{x:,.0f}" for x in v) + "}"
