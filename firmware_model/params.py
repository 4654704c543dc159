"""Controller parameter sets: TOML loading, validation, discretisation, quantisation.

The 22 tunable parameters of the paper's Fig. 10A structure, for one radial
direction (the same set drives x and y):

=====================  =========================  =====================================================
figure name            TOML table                 continuous transfer function (s in rad/s)
=====================  =========================  =====================================================
C_q,uu (5 parameters)  ``[position.upper]``       [Kp + Ki/s + Kd s/(1 + s/w_d)] / (1 + s/w_lp)
C_q,ll (5)             ``[position.lower]``       same form
C_q,ul (3)             ``[coupling.upper_from_lower]``  (Kp + Kd s)/(1 + s/w_lp); lower position -> upper current
C_q,lu (3)             ``[coupling.lower_from_upper]``  same form; upper position -> lower current
C_I,uu (3)             ``[current.upper]``        (Kp + Ki/s)/(1 + s/w_lp) on I* - I_meas (LP may be bypassed)
C_I,ll (3)             ``[current.lower]``        same form
=====================  =========================  =====================================================

Position law: ``I*_u = -(C_uu y_u + C_ul y_l)``, ``I*_l = -(C_lu y_u + C_ll y_l)``,
clamped to ``|I*| <= I_c,max = bias_current_a`` (times ``command_limit_fraction``, default 1).

Bias: ``bias_current_a`` is the upper bearing's bias ``I_B`` (A, in (0, ``BIAS_MAX_A``]); the optional
``lower_bias_current_a`` (same range) is the lower bearing's, for a dissimilar design (paper Section 5);
without it the lower bias equals ``bias_current_a``. Each bearing's command limit follows its own bias:
``I_c,max,lower = lower_bias_current_a x command_limit_fraction`` (registers ``lim_reg(1, ...)``).

Sign and range rules (violations raise :class:`twin.errors.InputError` naming
the key): decentral Kp, Kd > 0; position Ki >= ``POS_KI_MIN`` (a minimum
integral action "to lift the rotor", our choice: with Kp ~ 2e4 A/m it is an
integral time of at most ~20 s); coupling Kp, Kd any sign; current Kp > 0,
Ki >= ``CUR_KI_MIN``; every low-pass cut-off in [10 Hz, 15 kHz] (Nyquist is
20 kHz); each quantised coefficient must fit its 18-bit register with a
relative error below ``QUANT_REL_TOL``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, asdict
from pathlib import Path

import numpy as np

from firmware_model import formats as fm
from firmware_model import regmap as rm
from firmware_model.regmap import register_names  # noqa: F401  (re-exported: part of this module's API)
from twin.errors import InputError
from twin.tomlread import Table, load_toml

LOWPASS_MIN_HZ = 10.0
LOWPASS_MAX_HZ = 15_000.0
POS_KI_MIN = 1.0e3        # A/(m s)
CUR_KI_MIN = 1.0          # V/(A s)
QUANT_REL_TOL = 1.0e-4    # a coefficient quantised worse than this does not fit its format
BIAS_MAX_A = 9.5          # command limit must stay inside the +/-10 A current ADC range
COMP_GAIN_MAX_PER_S = 4000.0   # notch integral gain k (1/s): k T <= 0.1, far inside the discrete limit
COMP_MODES = ("force_free", "runout")

PARAMS_DIR = Path(__file__).parent / "params"


@dataclass(frozen=True)
class PositionPid:
    """Decentral position PID C_q,uu or C_q,ll (units in the names)."""
    kp_a_per_m: float
    ki_a_per_m_s: float
    kd_a_s_per_m: float
    d_lowpass_hz: float
    lowpass_hz: float


@dataclass(frozen=True)
class CouplingPd:
    """PD coupling C_q,ul or C_q,lu; both gains zero switches it off."""
    kp_a_per_m: float
    kd_a_s_per_m: float
    lowpass_hz: float


@dataclass(frozen=True)
class CurrentPi:
    """Current PI C_I,uu or C_I,ll; ``lowpass_enabled = False`` bypasses the LP."""
    kp_v_per_a: float
    ki_v_per_a_s: float
    lowpass_enabled: bool
    lowpass_hz: float


@dataclass(frozen=True)
class NotchBearing:
    """Generalized notch filter of one bearing (both its channels): gain and phase."""
    gain_per_s: float       # k: integral gain of the rotating-frame integrators, 1/s (mu = k T per tick)
    phase_deg: float        # xi: remodulation phase (stability: |xi + arg G(j Omega)| < 90 deg)


@dataclass(frozen=True)
class Compensation:
    """Synchronous (1x) compensation, datapath version 3 (DATAPATH.md step 0b).

    ``mode`` ``force_free``: the 1x of the controller input is removed (no 1x control
    current, the rotor spins about its inertia axis); ``runout``: the 1x of the measured
    sensor signal is driven to zero.
    """
    enabled: bool
    mode: str
    upper: NotchBearing
    lower: NotchBearing


COMP_OFF = Compensation(False, "force_free", NotchBearing(0.0, 0.0), NotchBearing(0.0, 0.0))


@dataclass(frozen=True)
class ParameterSet:
    """One controller parameter set (one TOML file)."""
    name: str
    source: str
    bias_current_a: float
    command_limit_a: float
    pos_upper: PositionPid
    pos_lower: PositionPid
    cpl_upper_from_lower: CouplingPd
    cpl_lower_from_upper: CouplingPd
    cur_upper: CurrentPi
    cur_lower: CurrentPi
    compensation: Compensation = COMP_OFF   # a version-2 file (no [compensation]): off
    # the lower bearing's bias and command limit (A) of a dissimilar set; None: those of the upper bearing
    lower_bias_current_a: float | None = None
    lower_command_limit_a: float | None = None

    def to_dict(self) -> dict:
        """Plain-dict view (for JSON)."""
        return asdict(self)

    @property
    def dissimilar(self) -> bool:
        """True when the lower bearing has a bias of its own, different from the upper one."""
        return self.lower_bias_current_a is not None and self.lower_bias_current_a != self.bias_current_a

    @property
    def bias_pair(self) -> tuple[float, float]:
        """``(upper, lower)`` bias current (A)."""
        lo = self.bias_current_a if self.lower_bias_current_a is None else self.lower_bias_current_a
        return (self.bias_current_a, lo)

    @property
    def command_limits(self) -> tuple[float, float]:
        """``(upper, lower)`` command limit ``I_c,max`` (A)."""
        lo = self.command_limit_a if self.lower_command_limit_a is None else self.lower_command_limit_a
        return (self.command_limit_a, lo)

    @property
    def plant_bias(self):
        """The bias as the linear models take it (:func:`twin.analysis.linear.mechanics`): one number for
        equal bias, the ``(upper, lower)`` pair for a dissimilar set."""
        return self.bias_pair if self.dissimilar else self.bias_current_a


@dataclass(frozen=True)
class Amplifier:
    """The PWM amplifier the firmware drives: what turns volts into duty counts and sets the tick.

    The single source of these values is the rig's ``[amplifier]`` table
    (:meth:`from_rig`); the defaults are the paper's amplifier (54 V, 40 kHz,
    47.25 V mean at most, Section 2.2) for a parameter file checked on its own.
    The FPGA clock (``formats.FPGA_CLOCK_HZ``) is structural: one main cycle
    is ``counts_per_cycle`` clock counts, one duty count applies
    ``supply / counts_per_cycle`` volts on average.
    """
    supply_voltage_v: float = fm.SUPPLY_VOLTAGE_V
    main_cycle_hz: float = float(fm.MAIN_CYCLE_HZ)
    max_mean_voltage_v: float = 47.25
    source: str = "(default amplifier: paper Section 2.2)"

    @classmethod
    def from_rig(cls, amp, source: str) -> "Amplifier":
        """From a rig's ``AmplifierSpec`` (``twin.inputs.rig``); checks it against the datapath's widths.

        Raises
        ------
        InputError
            Naming ``amplifier.<key>`` of ``source`` if the cycle is not a whole
            number of FPGA clock counts or the duty limit does not fit its register.
        """
        a = cls(float(amp.supply_voltage_v), float(amp.main_cycle_hz), float(amp.max_mean_voltage_v), source)
        a.check()
        return a

    @property
    def counts_per_cycle(self) -> int:
        """FPGA clock counts per main cycle (2500 at 100 MHz / 40 kHz)."""
        return int(round(fm.FPGA_CLOCK_HZ / self.main_cycle_hz))

    @property
    def dt_s(self) -> float:
        """Main cycle (tick), s."""
        return 1.0 / self.main_cycle_hz

    @property
    def volt_per_count_v(self) -> float:
        """Mean coil voltage per duty count, V (0.0216 V at 54 V / 2500)."""
        return self.supply_voltage_v / self.counts_per_cycle

    @property
    def duty_max(self) -> int:
        """Largest duty (counts): ``max_mean_voltage_v`` rounded down to a whole count (2187 for 47.25 V)."""
        return int(math.floor(self.max_mean_voltage_v / self.volt_per_count_v + 1e-9))

    @property
    def voltage_max_v(self) -> float:
        """Largest mean voltage the firmware sets, V (``duty_max`` counts)."""
        return self.duty_max * self.volt_per_count_v

    def check(self) -> None:
        """Raise :class:`InputError` if the amplifier does not fit the datapath (see :meth:`from_rig`)."""
        n = fm.FPGA_CLOCK_HZ / self.main_cycle_hz
        if abs(n - round(n)) > 1e-6 * n:
            raise InputError(self.source, "amplifier.main_cycle_hz",
                             f"{self.main_cycle_hz!r} Hz is not a whole number of {fm.FPGA_CLOCK_HZ / 1e6:g} MHz "
                             f"FPGA clock counts ({n:.6g}); use {fm.FPGA_CLOCK_HZ:g} / N Hz")
        if not 1 <= self.duty_max <= rm.DUTY_LIMIT:
            raise InputError(self.source, "amplifier.main_cycle_hz",
                             f"{self.main_cycle_hz:g} Hz with max_mean_voltage_v = {self.max_mean_voltage_v:g} V of "
                             f"supply_voltage_v = {self.supply_voltage_v:g} V gives a duty limit of "
                             f"{self.duty_max} counts; the duty register allows 1..{rm.DUTY_LIMIT} "
                             f"(main_cycle_hz >= {fm.FPGA_CLOCK_HZ / rm.DUTY_LIMIT:.0f} Hz at full voltage)")


DEFAULT_AMPLIFIER = Amplifier()


def _read_pos(t: Table) -> PositionPid:
    p = PositionPid(
        kp_a_per_m=t.number("kp_a_per_m", lo=0.0, lo_open=True),
        ki_a_per_m_s=t.number("ki_a_per_m_s", lo=POS_KI_MIN),
        kd_a_s_per_m=t.number("kd_a_s_per_m", lo=0.0, lo_open=True),
        d_lowpass_hz=t.number("d_lowpass_hz", lo=LOWPASS_MIN_HZ, hi=LOWPASS_MAX_HZ),
        lowpass_hz=t.number("lowpass_hz", lo=LOWPASS_MIN_HZ, hi=LOWPASS_MAX_HZ))
    t.done()
    return p


def _read_cpl(t: Table) -> CouplingPd:
    p = CouplingPd(
        kp_a_per_m=t.number("kp_a_per_m"),
        kd_a_s_per_m=t.number("kd_a_s_per_m"),
        lowpass_hz=t.number("lowpass_hz", lo=LOWPASS_MIN_HZ, hi=LOWPASS_MAX_HZ))
    t.done()
    return p


def _read_cur(t: Table) -> CurrentPi:
    enabled = t.boolean("lowpass_enabled")
    if enabled or t.has("lowpass_hz"):
        lp = t.number("lowpass_hz", lo=LOWPASS_MIN_HZ, hi=LOWPASS_MAX_HZ)
    else:
        lp = LOWPASS_MAX_HZ  # unused while bypassed
    p = CurrentPi(
        kp_v_per_a=t.number("kp_v_per_a", lo=0.0, lo_open=True),
        ki_v_per_a_s=t.number("ki_v_per_a_s", lo=CUR_KI_MIN),
        lowpass_enabled=enabled, lowpass_hz=lp)
    t.done()
    return p


def _read_notch(t: Table) -> NotchBearing:
    p = NotchBearing(gain_per_s=t.number("gain_per_s", lo=0.0, hi=COMP_GAIN_MAX_PER_S),
                     phase_deg=t.number("phase_deg", lo=-180.0, hi=180.0))
    t.done()
    return p


def _read_comp(t: Table) -> Compensation:
    c = Compensation(enabled=t.boolean("enabled"), mode=t.string("mode", choices=COMP_MODES),
                     upper=_read_notch(t.table("upper")), lower=_read_notch(t.table("lower")))
    t.done()
    return c


def load_params(path: str | Path) -> ParameterSet:
    """Read and validate a parameter-set TOML file.

    Parameters
    ----------
    path : str or Path
        TOML file (see ``firmware_model/params/``).

    Returns
    -------
    ParameterSet

    Raises
    ------
    InputError
        Naming file, dotted key and allowed range. Also raised when a
        coefficient does not fit its register format (checked here by
        quantising once).
    """
    top = load_toml(path)
    name = top.string("name")
    ib = top.number("bias_current_a", lo=0.0, lo_open=True, hi=BIAS_MAX_A)
    ib_lo = (top.number("lower_bias_current_a", lo=0.0, lo_open=True, hi=BIAS_MAX_A)
             if top.has("lower_bias_current_a") else None)
    frac = top.number("command_limit_fraction", lo=0.0, lo_open=True, hi=1.0, default=1.0)
    pos = top.table("position")
    cpl = top.table("coupling")
    cur = top.table("current")
    comp = top.table("compensation", required=False)
    ps = ParameterSet(
        name=name, source=str(path), bias_current_a=ib, command_limit_a=ib * frac,
        pos_upper=_read_pos(pos.table("upper")), pos_lower=_read_pos(pos.table("lower")),
        cpl_upper_from_lower=_read_cpl(cpl.table("upper_from_lower")),
        cpl_lower_from_upper=_read_cpl(cpl.table("lower_from_upper")),
        cur_upper=_read_cur(cur.table("upper")), cur_lower=_read_cur(cur.table("lower")),
        compensation=COMP_OFF if comp is None else _read_comp(comp),
        lower_bias_current_a=ib_lo, lower_command_limit_a=None if ib_lo is None else ib_lo * frac)
    pos.done(); cpl.done(); cur.done(); top.done()
    build_registers(ps)  # raises InputError if a coefficient does not fit
    return ps


# --- discretisation -------------------------------------------------------------

def tustin_alpha(f_hz: float, dt_s: float = fm.DT_S) -> float:
    """Coefficient of the pre-warped Tustin first-order low-pass.

    ``1/(1 + s/w)`` with ``s -> (w/tan(w dt/2)) (z-1)/(z+1)`` gives
    ``alpha (1 + z^-1) / (1 + (2 alpha - 1) z^-1)``, ``alpha = 1/(1 + 1/tan(pi f dt))``.
    Implemented in delta form ``y += alpha (u + u_prev - 2 y)``.
    """
    return 1.0 / (1.0 + 1.0 / math.tan(math.pi * f_hz * dt_s))


@dataclass(frozen=True)
class Coefficient:
    """One register coefficient: float origin, target format and quantised value."""
    key: str            # dotted parameter origin, e.g. "position.upper.kp"
    physical: float     # discrete coefficient in physical units
    unit: str
    scale: float        # register value per physical unit (formats folded in)
    mantissa: int = 0
    shift: int = 0

    @property
    def real(self) -> float:
        """Exact value the register pair should represent (``physical * scale``)."""
        return self.physical * self.scale

    @property
    def quantised(self) -> float:
        """Value the register pair represents, ``mantissa * 2**-shift``."""
        return self.mantissa / 2.0 ** self.shift

    @property
    def rel_error(self) -> float:
        """Relative quantisation error (0 for an exact zero)."""
        return 0.0 if self.real == 0.0 else (self.quantised - self.real) / self.real


def quantise(value: float, *, key: str, source: str) -> tuple[int, int]:
    """Quantise one coefficient to an 18-bit mantissa and a right shift.

    The single quantisation function of the model. It picks the largest
    shift ``f`` in ``[0, COEF_SHIFT_MAX]`` with ``|round(value * 2**f)| <= 2**17 - 1``
    (round half away from zero), so the relative error is at most
    ``2**-17`` for values that use the full mantissa.

    Parameters
    ----------
    value : float
        Register value (formats already folded in).
    key, source : str
        Parameter origin and file, for the error message.

    Returns
    -------
    tuple of int
        ``(mantissa, shift)``.

    Raises
    ------
    InputError
        If ``|value|`` needs a negative shift (too large) or is resolved
        worse than ``QUANT_REL_TOL`` at the largest shift (too small).
    """
    if value == 0.0:
        return 0, 0
    mmax = (1 << (fm.W_COEF - 1)) - 1
    f = math.floor(math.log2(mmax / abs(value)))
    f = min(f, fm.COEF_SHIFT_MAX)
    while f >= 0 and abs(_round_away(value * 2.0 ** f)) > mmax:
        f -= 1
    if f < 0:
        raise InputError(source, key, f"coefficient {value:.6g} does not fit the s{fm.W_COEF} "
                         f"register with shift >= 0 (|value| must be < {mmax + 0.5:g}); "
                         "the parameter is too large for the datapath")
    m = _round_away(value * 2.0 ** f)
    err = abs(m / 2.0 ** f - value) / abs(value)
    if err > QUANT_REL_TOL:
        raise InputError(source, key, f"coefficient {value:.6g} is quantised with relative error "
                         f"{err:.2e} > {QUANT_REL_TOL:g} at the largest shift {fm.COEF_SHIFT_MAX}; "
                         "the parameter is too small for the datapath")
    return m, f


def _round_away(x: float) -> int:
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


@dataclass
class RegisterSet:
    """Registers of one parameter set with their origin (see :func:`build_registers`)."""
    params: ParameterSet
    regs: np.ndarray                       # int64 (NREG,)
    coefficients: dict[int, Coefficient] = field(default_factory=dict)  # by mantissa index
    limits: dict[int, tuple[str, float, str]] = field(default_factory=dict)


def discrete_coefficients(ps: ParameterSet, amp: Amplifier = DEFAULT_AMPLIFIER) -> dict[str, float]:
    """Discrete (Tustin, pre-warped per section) coefficients in physical units, tick ``amp.dt_s``.

    Returns
    -------
    dict
        Keys ``pos{b}.kp`` (A/m), ``pos{b}.ki_t2`` (Ki dt/2, A/m), ``pos{b}.kdw``
        (Kd w_d, A/m), ``pos{b}.alpha_d``, ``pos{b}.alpha_lp``; ``cpl{c}.kp``,
        ``cpl{c}.kdw``, ``cpl{c}.alpha``; ``cur{b}.kp`` (V/A), ``cur{b}.ki_t2`` (V/A),
        ``cur{b}.alpha``, ``cur{b}.lp_en``; ``icmd_max_a`` (the upper bearing's command limit) and
        ``icmd{b}_max_a`` per bearing. b, c = 0 upper, 1 lower.
    """
    dt = amp.dt_s
    d: dict[str, float] = {}
    for b, p in enumerate((ps.pos_upper, ps.pos_lower)):
        d[f"pos{b}.kp"] = p.kp_a_per_m
        d[f"pos{b}.ki_t2"] = p.ki_a_per_m_s * dt / 2
        d[f"pos{b}.kdw"] = p.kd_a_s_per_m * 2 * math.pi * p.d_lowpass_hz
        d[f"pos{b}.alpha_d"] = tustin_alpha(p.d_lowpass_hz, dt)
        d[f"pos{b}.alpha_lp"] = tustin_alpha(p.lowpass_hz, dt)
    for c, p in enumerate((ps.cpl_upper_from_lower, ps.cpl_lower_from_upper)):
        d[f"cpl{c}.kp"] = p.kp_a_per_m
        d[f"cpl{c}.kdw"] = p.kd_a_s_per_m * 2 * math.pi * p.lowpass_hz
        d[f"cpl{c}.alpha"] = tustin_alpha(p.lowpass_hz, dt)
    for b, p in enumerate((ps.cur_upper, ps.cur_lower)):
        d[f"cur{b}.kp"] = p.kp_v_per_a
        d[f"cur{b}.ki_t2"] = p.ki_v_per_a_s * dt / 2
        d[f"cur{b}.alpha"] = tustin_alpha(p.lowpass_hz, dt)
        d[f"cur{b}.lp_en"] = 1.0 if p.lowpass_enabled else 0.0
    d["icmd_max_a"] = ps.command_limit_a
    for b, lim in enumerate(ps.command_limits):
        d[f"icmd{b}_max_a"] = lim
    return d


# register value per physical unit, formats folded in (see DATAPATH.md)
_P2I = fm.POSITION_LSB_M / fm.CURRENT_LSB_A          # current LSB per position code per (A/m)
G, GP, FI, FU = fm.GUARD_STATE, fm.GUARD_P_MUL, fm.FRAC_I, fm.FRAC_U


def _coef_table(ps: ParameterSet, amp: Amplifier):
    """(mantissa index, shift index, parameter key, physical value, unit, scale) rows."""
    d = discrete_coefficients(ps, amp)
    _I2U = fm.CURRENT_LSB_A / amp.volt_per_count_v   # duty count per current LSB per (V/A)
    rows = []
    for b, tab in enumerate(("position.upper", "position.lower")):
        r = lambda off: rm.pos_reg(b, off)  # noqa: E731
        rows += [
            (r(rm.PKP_M), r(rm.PKP_F), f"{tab}.kp_a_per_m", d[f"pos{b}.kp"], "A/m", _P2I * 2**FI),
            (r(rm.PKI_M), r(rm.PKI_F), f"{tab}.ki_a_per_m_s", d[f"pos{b}.ki_t2"], "A/m (Ki*dt/2)",
             _P2I * 2**(FI + G)),
            (r(rm.PKDW_M), r(rm.PKDW_F), f"{tab}.kd_a_s_per_m", d[f"pos{b}.kdw"], "A/m (Kd*w_d)",
             _P2I * 2**(FI - GP)),
            (r(rm.PAD_M), r(rm.PAD_F), f"{tab}.d_lowpass_hz", d[f"pos{b}.alpha_d"], "1 (alpha)",
             2.0**(G - GP)),
            (r(rm.PAL_M), r(rm.PAL_F), f"{tab}.lowpass_hz", d[f"pos{b}.alpha_lp"], "1 (alpha)",
             2.0**G),
        ]
    for c, tab in enumerate(("coupling.upper_from_lower", "coupling.lower_from_upper")):
        r = lambda off: rm.cpl_reg(c, off)  # noqa: E731
        rows += [
            (r(rm.CKP_M), r(rm.CKP_F), f"{tab}.kp_a_per_m", d[f"cpl{c}.kp"], "A/m", _P2I * 2**(FI - GP)),
            (r(rm.CKDW_M), r(rm.CKDW_F), f"{tab}.kd_a_s_per_m", d[f"cpl{c}.kdw"], "A/m (Kd*w)",
             _P2I * 2**(FI - GP)),
            (r(rm.CA_M), r(rm.CA_F), f"{tab}.lowpass_hz", d[f"cpl{c}.alpha"], "1 (alpha)",
             2.0**(G - GP)),
        ]
    for b, tab in enumerate(("current.upper", "current.lower")):
        r = lambda off: rm.cur_reg(b, off)  # noqa: E731
        rows += [
            (r(rm.IKP_M), r(rm.IKP_F), f"{tab}.kp_v_per_a", d[f"cur{b}.kp"], "V/A", _I2U * 2**(FU - FI)),
            (r(rm.IKI_M), r(rm.IKI_F), f"{tab}.ki_v_per_a_s", d[f"cur{b}.ki_t2"], "V/A (Ki*dt/2)",
             _I2U * 2**(FU + G - FI)),
            (r(rm.IA_M), r(rm.IA_F), f"{tab}.lowpass_hz", d[f"cur{b}.alpha"], "1 (alpha)", 2.0**G),
        ]
    return rows, d


def compensation_values(ps: ParameterSet, amp: Amplifier = DEFAULT_AMPLIFIER) -> dict[str, float]:
    """The compensation's discrete values: ``enable``, ``mode`` (0/1), ``mu{b}`` (``k T``), ``phase{b}_rad``."""
    c = ps.compensation
    d = {"enable": 1.0 if c.enabled else 0.0, "mode": float(COMP_MODES.index(c.mode))}
    for b, nb in enumerate((c.upper, c.lower)):
        d[f"mu{b}"] = nb.gain_per_s * amp.dt_s
        d[f"phase{b}_rad"] = math.radians(nb.phase_deg)
    return d


def phase_word(phase_deg: float) -> int:
    """The u16 phase register of ``phase_deg``: ``round(phase / 360 * 2^16) mod 2^16`` (half away from zero)."""
    return _round_away(phase_deg / 360.0 * 2 ** fm.PHASE_BITS) % (1 << fm.PHASE_BITS)


#: register value per unit of mu: the gain multiplies the demodulated error (code * 2^-10)
#: into the integrator (code * 2^-GUARD_COMP)
COMP_GAIN_SCALE = 2.0 ** (fm.GUARD_COMP - 10)


def build_registers(ps: ParameterSet, amp: Amplifier = DEFAULT_AMPLIFIER) -> RegisterSet:
    """Quantise a parameter set into the FPGA register array for the amplifier ``amp``.

    The tick (Tustin coefficients, ``Ki dt/2``), the volts per duty count
    (current-loop gains) and the voltage and duty limits come from ``amp``
    (the rig's ``[amplifier]``); the test-signal registers are 0.

    Returns
    -------
    RegisterSet
        ``regs`` int64 ``(NREG,)`` plus per-coefficient origin and error.

    Raises
    ------
    InputError
        If a coefficient does not fit its format (names the parameter).
    """
    regs = np.zeros(rm.NREG, dtype=np.int64)
    regs[rm.R_VERSION] = rm.DATAPATH_VERSION
    rows, d = _coef_table(ps, amp)
    coefs: dict[int, Coefficient] = {}
    for im, if_, key, phys, unit, scale in rows:
        m, f = quantise(phys * scale, key=key, source=ps.source)
        regs[im], regs[if_] = m, f
        coefs[im] = Coefficient(key, phys, unit, scale, m, f)
    limits = {}
    for b in range(2):
        regs[rm.cur_reg(b, rm.ILP_EN)] = int(d[f"cur{b}.lp_en"])
        limits[rm.cur_reg(b, rm.ILP_EN)] = (f"current.{('upper', 'lower')[b]}.lowpass_enabled",
                                            d[f"cur{b}.lp_en"], "1 = low-pass in use")
        # each bearing's command limit from its own bias (the lower one's: lower_bias_current_a when given)
        lim_a = ps.command_limits[b]
        key = "lower_bias_current_a" if b == 1 and ps.lower_bias_current_a is not None else "command_limit_a"
        icmd = math.floor(lim_a / fm.CURRENT_LSB_A * 2**FI)
        regs[rm.lim_reg(b, rm.LIM_ICMD)] = icmd
        regs[rm.lim_reg(b, rm.LIM_PINT)] = icmd << G
        limits[rm.lim_reg(b, rm.LIM_ICMD)] = (key, lim_a, "A, I-format floor(I/LSB*2^8)")
        limits[rm.lim_reg(b, rm.LIM_PINT)] = (key, lim_a, "A, I-format << 16 (integrator)")
    amp.check()
    regs[rm.R_UMAX] = amp.duty_max << FU
    regs[rm.R_CINT] = amp.duty_max << (FU + G)
    regs[rm.R_DUTY] = amp.duty_max
    limits[rm.R_UMAX] = ("amplifier.max_mean_voltage_v", amp.voltage_max_v, "V, duty_max << 10")
    limits[rm.R_CINT] = ("amplifier.max_mean_voltage_v", amp.voltage_max_v, "V, duty_max << 26 (integrator)")
    limits[rm.R_DUTY] = ("amplifier.max_mean_voltage_v", float(amp.duty_max), "counts")
    q = compensation_values(ps, amp)
    regs[rm.R_COMP_EN] = int(q["enable"])
    regs[rm.R_COMP_MODE] = int(q["mode"])
    limits[rm.R_COMP_EN] = ("compensation.enabled", q["enable"], "1 = on")
    limits[rm.R_COMP_MODE] = ("compensation.mode", q["mode"], "0 force_free, 1 runout")
    for b, (bn, nb) in enumerate((("upper", ps.compensation.upper), ("lower", ps.compensation.lower))):
        im, if_ = rm.comp_reg(b, rm.QG_M), rm.comp_reg(b, rm.QG_F)
        key = f"compensation.{bn}.gain_per_s"
        m, f = quantise(q[f"mu{b}"] * COMP_GAIN_SCALE, key=key, source=ps.source)
        regs[im], regs[if_] = m, f
        if ps.compensation.enabled:  # the 22 of the controller, plus these two when in use
            coefs[im] = Coefficient(key, q[f"mu{b}"], "1 (mu = k T)", COMP_GAIN_SCALE, m, f)
        regs[rm.comp_reg(b, rm.QPH)] = phase_word(nb.phase_deg)
        limits[rm.comp_reg(b, rm.QPH)] = (f"compensation.{bn}.phase_deg", nb.phase_deg,
                                          "deg, u16 round(phase/360*2^16) mod 2^16")
    rm.check_registers(regs, ps.source)
    return RegisterSet(ps, regs, coefs, limits)


def registers_from_file(path: str | Path) -> np.ndarray:
    """Shortcut: the int64 ``(NREG,)`` register array of a parameter file."""
    return build_registers(load_params(path)).regs
