"""Register, state and counter maps of the controller (index constants).

``regs`` (int64, ``(NREG,)``) is what would be loaded into the FPGA: one
coefficient = a mantissa register ``*_M`` (signed 18 bit) and a shift
register ``*_F`` (right shift, 0..COEF_SHIFT_MAX), plus enables and
limits. ``state`` (int64, ``(NSTATE,)``) holds every internal register
that survives a tick, ``NSTATE_CH`` per channel, channel-major.
``counters`` (int64, ``(NCOUNTER,)``) counts saturation / clamp /
anti-windup events per site, summed over channels.

The test-signal registers (``R_TST_POS``, ``R_TST_CUR``) are the excitation
input of a rig's FPGA: a host or signal generator writes them between ticks
and the datapath adds them to the measured position and current codes
(DATAPATH.md, step 0). :func:`register_ranges` gives every register's
allowed contents (the width budget) and :func:`check_registers` enforces it
wherever a register set enters the model.

Bearing index b: 0 upper, 1 lower. Channel ch: 0 upper_x, 1 upper_y,
2 lower_x, 3 lower_y; bearing of ch is ``ch // 2``; the same-axis
channel of the other bearing is ``ch ^ 2``.
"""
from __future__ import annotations

# --- registers ----------------------------------------------------------------
R_VERSION = 0                 # datapath format version, must equal DATAPATH_VERSION
DATAPATH_VERSION = 3
#: the previous version, whose register sets and vector files load as compensation off
DATAPATH_VERSION_V2 = 2
NREG_V2, NSTATE_V2, NCOUNTER_V2 = 62, 60, 17

# position PID blocks C_q,uu (b=0) and C_q,ll (b=1)
R_POS = 1
POS_STRIDE = 10
PKP_M, PKP_F = 0, 1           # Kp
PKI_M, PKI_F = 2, 3           # Ki*T/2 (Tustin integrator)
PKDW_M, PKDW_F = 4, 5         # Kd*w_d (D = Kd*w_d*(y - LP_wd(y)))
PAD_M, PAD_F = 6, 7           # alpha of the derivative low-pass
PAL_M, PAL_F = 8, 9           # alpha of the output low-pass

# PD coupling blocks C_q,ul (c=0: lower position -> upper current)
# and C_q,lu (c=1: upper position -> lower current)
R_CPL = 21
CPL_STRIDE = 6
CKP_M, CKP_F = 0, 1           # Kp
CKDW_M, CKDW_F = 2, 3         # Kd*w (C = Kp*LP(y) + Kd*w*(y - LP(y)))
CA_M, CA_F = 4, 5             # alpha of the low-pass

# current PI blocks C_I,uu (b=0) and C_I,ll (b=1)
R_CUR = 33
CUR_STRIDE = 7
IKP_M, IKP_F = 0, 1           # Kp
IKI_M, IKI_F = 2, 3           # Ki*T/2
IA_M, IA_F = 4, 5             # alpha of the low-pass
ILP_EN = 6                    # 1: low-pass in use, 0: bypassed

# limits, per bearing b
R_LIM = 47
LIM_STRIDE = 2
LIM_ICMD = 0                  # |I*| limit, I-format (I_c,max from the bias current)
LIM_PINT = 1                  # |position integrator| limit, I-format << GUARD_STATE
R_UMAX = 51                   # |U| limit, U-format (DUTY_MAX << FRAC_U)
R_CINT = 52                   # |current integrator| limit, U-format << GUARD_STATE
R_DUTY = 53                   # |duty| limit, counts

# test signals (excitation), s16 codes added to the ADC codes, per channel ch
R_TST_POS = 54                # 4: added to the position codes [ux, uy, lx, ly]
R_TST_CUR = 58                # 4: added to the current codes

# synchronous compensation (datapath version 3; DATAPATH.md step 0b): a generalized notch
# filter per channel, demodulated and remodulated with the encoder angle
R_COMP_EN = 62                # 1: compensation on; 0: off (its states held at 0, y passes unchanged)
R_COMP_MODE = 63              # 0: force-free (error = compensated y), 1: runout (error = measured y)
R_COMP = 64                   # per bearing b: gain (mantissa, shift), phase
COMP_STRIDE = 3
QG_M, QG_F = 0, 1             # gain mu = k T (k the notch's integral gain, 1/s), scale 2^(GUARD_COMP - 10)
QPH = 2                       # remodulation phase, u16 (2^16 = 360 deg)
R_ANGLE = 70                  # encoder angle word, u32 (2^32 = one revolution), written by the host every tick
NREG = 71

# --- state (per channel) --------------------------------------------------------
S_Y_PREV = 0      # position code of the previous tick (P, Q16.0)
S_PINT = 1        # position integrator (I-format + guard)
S_PDLP = 2        # derivative low-pass state (P + guard)
S_PV_PREV = 3     # previous pre-low-pass PID sum (I-format)
S_PLP = 4         # PID output low-pass state (I-format + guard)
S_CLP = 5         # coupling low-pass state on this channel's position (P + guard)
S_PFLAG = 6       # I* clamp direction of the previous tick (-1, 0, +1)
S_E_PREV = 7      # previous current error (I-format)
S_IINT = 8        # current integrator (U-format + guard)
S_IV_PREV = 9     # previous pre-low-pass PI sum (U-format)
S_ILP = 10        # PI output low-pass state (U-format + guard)
S_UFLAG = 11      # U clamp direction of the previous tick (-1, 0, +1)
S_ICMD = 12       # current command I* of this tick (I-format)
S_U = 13          # set voltage U of this tick (U-format)
S_DUTY = 14       # duty of this tick (counts)
NSTATE_CH = 15
# compensation states (version 3), after the 60 of version 2: per channel ch at S_COMP + 3 ch + k
S_COMP = 4 * NSTATE_CH
SQ_A = 0          # cosine integrator (position code * 2^-GUARD_COMP)
SQ_B = 1          # sine integrator
SQ_YHAT = 2       # this tick's estimate subtracted from y (position code, s18)
NSTATE_COMP_CH = 3
NSTATE = 4 * NSTATE_CH + 4 * NSTATE_COMP_CH

STATE_NAMES_CH = ("y_prev", "pos_int", "d_lp", "pos_sum_prev", "pos_lp", "cpl_lp",
                  "pos_clamp_flag", "err_prev", "cur_int", "cur_sum_prev", "cur_lp",
                  "volt_clamp_flag", "i_cmd", "u_set", "duty")
STATE_NAMES_COMP_CH = ("comp_a", "comp_b", "comp_yhat")

# --- counters ----------------------------------------------------------------------
C_PDIFF_SAT = 0    # P-domain low-pass difference saturated (27 bit)
C_DOP_SAT = 1      # derivative / coupling high-pass operand saturated (27 bit)
C_PSUM_SAT = 2     # PID pre-low-pass sum saturated (26 bit)
C_PINT_CLAMP = 3   # position integrator at its limit
C_PAW_FREEZE = 4   # position integrator frozen by anti-windup
C_PLP_SAT = 5      # I-domain low-pass difference saturated
C_CMD_SUM_SAT = 6  # PID + coupling sum saturated (27 bit)
C_ICMD_CLAMP = 7   # current command clamped at I_c,max
C_ERR_SAT = 8      # current error saturated (27 bit)
C_IINT_CLAMP = 9   # current integrator at its limit
C_IAW_FREEZE = 10  # current integrator frozen by anti-windup
C_ISUM_SAT = 11    # PI pre-low-pass sum saturated (26 bit)
C_ILP_SAT = 12     # U-domain low-pass difference saturated
C_U_CLAMP = 13     # set voltage clamped at +/-DUTY_MAX counts
C_DUTY_CLAMP = 14  # duty clamp (never active when R_UMAX = R_DUTY << FRAC_U)
C_STATE_SAT = 15   # a state register saturated at 48 bit (only with unstable registers)
C_TST_SAT = 16     # ADC code + test signal saturated to s16
C_COMP_INT_CLAMP = 17  # a compensation integrator at +/-COMP_INT_MAX
C_COMP_SAT = 18    # y - y_hat saturated to s16
NCOUNTER = 19
COUNTER_NAMES = ("pdiff_sat", "dop_sat", "pos_sum_sat", "pos_int_clamp", "pos_aw_freeze",
                 "pos_lp_diff_sat", "cmd_sum_sat", "i_cmd_clamp", "err_sat", "cur_int_clamp",
                 "cur_aw_freeze", "cur_sum_sat", "cur_lp_diff_sat", "u_clamp", "duty_clamp",
                 "state_sat", "test_signal_sat", "comp_int_clamp", "comp_sat")


def pos_reg(b: int, off: int) -> int:
    """Index of register ``off`` of position block ``b`` (0 upper, 1 lower)."""
    return R_POS + b * POS_STRIDE + off


def cpl_reg(c: int, off: int) -> int:
    """Index of register ``off`` of coupling block ``c`` (0 C_q,ul, 1 C_q,lu)."""
    return R_CPL + c * CPL_STRIDE + off


def comp_reg(b: int, off: int) -> int:
    """Index of compensation register ``off`` of bearing ``b`` (``QG_M``, ``QG_F``, ``QPH``)."""
    return R_COMP + b * COMP_STRIDE + off


def comp_state(ch: int, k: int) -> int:
    """Index of compensation state ``k`` (``SQ_A``, ``SQ_B``, ``SQ_YHAT``) of channel ``ch``."""
    return S_COMP + ch * NSTATE_COMP_CH + k


def cur_reg(b: int, off: int) -> int:
    """Index of register ``off`` of current block ``b``."""
    return R_CUR + b * CUR_STRIDE + off


def lim_reg(b: int, off: int) -> int:
    """Index of limit register ``off`` of bearing ``b``."""
    return R_LIM + b * LIM_STRIDE + off


def register_names() -> list[str]:
    """Name of every register index (``NREG`` entries)."""
    from firmware_model.formats import CHANNEL_NAMES
    names = [""] * NREG
    names[R_VERSION] = "version"
    pos = ["kp_m", "kp_f", "ki_m", "ki_f", "kdw_m", "kdw_f", "alpha_d_m", "alpha_d_f",
           "alpha_lp_m", "alpha_lp_f"]
    for b, bn in enumerate(("uu", "ll")):
        for off, n in enumerate(pos):
            names[pos_reg(b, off)] = f"Cq_{bn}.{n}"
    cpl = ["kp_m", "kp_f", "kdw_m", "kdw_f", "alpha_m", "alpha_f"]
    for c, cn in enumerate(("ul", "lu")):
        for off, n in enumerate(cpl):
            names[cpl_reg(c, off)] = f"Cq_{cn}.{n}"
    cur = ["kp_m", "kp_f", "ki_m", "ki_f", "alpha_m", "alpha_f", "lp_enable"]
    for b, bn in enumerate(("uu", "ll")):
        for off, n in enumerate(cur):
            names[cur_reg(b, off)] = f"CI_{bn}.{n}"
    for b, bn in enumerate(("upper", "lower")):
        names[lim_reg(b, LIM_ICMD)] = f"{bn}.icmd_max"
        names[lim_reg(b, LIM_PINT)] = f"{bn}.pos_int_max"
    names[R_UMAX] = "u_max"
    names[R_CINT] = "cur_int_max"
    names[R_DUTY] = "duty_max"
    for ch, cn in enumerate(CHANNEL_NAMES):
        names[R_TST_POS + ch] = f"test_pos.{cn}"
        names[R_TST_CUR + ch] = f"test_cur.{cn}"
    names[R_COMP_EN] = "comp.enable"
    names[R_COMP_MODE] = "comp.mode"
    for b, bn in enumerate(("upper", "lower")):
        names[comp_reg(b, QG_M)] = f"comp_{bn}.gain_m"
        names[comp_reg(b, QG_F)] = f"comp_{bn}.gain_f"
        names[comp_reg(b, QPH)] = f"comp_{bn}.phase"
    names[R_ANGLE] = "angle"
    assert all(names), "every register must be named"
    return names


def _signed(bits: int) -> tuple[int, int]:
    return -(1 << (bits - 1)), (1 << (bits - 1)) - 1


#: largest ``icmd_max``: the current error ``e = I* - (i << 8)`` then stays in s26
#: (``|i << 8| <= 2^23``), so the pre-adder sum ``e + e_prev`` fits the 27-bit port
ICMD_MAX_LIMIT = (1 << 25) - (1 << 23) - 1
#: largest integrator limit: a clamped integrator then stays in s48
INT_MAX_LIMIT = (1 << 47) - 1
#: largest ``u_max``: the set voltage register ``u_set`` is s27
UMAX_LIMIT = (1 << 26) - 1
#: largest ``duty_max``: the duty register is s16
DUTY_LIMIT = (1 << 15) - 1


def register_ranges() -> list[tuple[int, int]]:
    """Allowed contents ``(lo, hi)`` of every register (DATAPATH.md section 4).

    Inside these ranges every intermediate of the datapath keeps the width
    budget (operands s27, coefficients s18, products at most 2^43, states s48)
    for any ADC codes and any state that itself is inside :func:`state_ranges`.
    """
    from firmware_model import formats as f
    r = [(0, 0)] * NREG
    r[R_VERSION] = (DATAPATH_VERSION, DATAPATH_VERSION)
    mant, shift = _signed(f.W_COEF), (0, f.COEF_SHIFT_MAX)
    for base, stride, npair in ((R_POS, POS_STRIDE, 5), (R_CPL, CPL_STRIDE, 3), (R_CUR, CUR_STRIDE, 3)):
        for blk in range(2):
            for k in range(npair):
                r[base + blk * stride + 2 * k] = mant
                r[base + blk * stride + 2 * k + 1] = shift
    for b in range(2):
        r[cur_reg(b, ILP_EN)] = (0, 1)
        r[lim_reg(b, LIM_ICMD)] = (0, ICMD_MAX_LIMIT)
        r[lim_reg(b, LIM_PINT)] = (0, INT_MAX_LIMIT)
    r[R_UMAX] = (0, UMAX_LIMIT)
    r[R_CINT] = (0, INT_MAX_LIMIT)
    r[R_DUTY] = (0, DUTY_LIMIT)
    for ch in range(4):
        r[R_TST_POS + ch] = _signed(f.ADC_BITS)
        r[R_TST_CUR + ch] = _signed(f.ADC_BITS)
    r[R_COMP_EN] = (0, 1)
    r[R_COMP_MODE] = (0, 1)
    for b in range(2):
        r[comp_reg(b, QG_M)] = mant
        r[comp_reg(b, QG_F)] = shift
        r[comp_reg(b, QPH)] = (0, (1 << f.PHASE_BITS) - 1)
    r[R_ANGLE] = (0, (1 << f.ANGLE_BITS) - 1)
    return r


def state_ranges() -> list[tuple[int, int]]:
    """Allowed contents ``(lo, hi)`` of every state register (the widths of :func:`state_formats`)."""
    from firmware_model import formats as f
    acc, flag = _signed(f.W_ACC), (-1, 1)
    per = [_signed(f.ADC_BITS), acc, acc, _signed(f.W_SUM), acc, acc, flag, _signed(f.W_SUM),
           acc, _signed(f.W_SUM), acc, flag, _signed(f.W_SUM), _signed(f.W_DATA), _signed(16)]
    comp = [(-f.COMP_INT_MAX, f.COMP_INT_MAX)] * 2 + [_signed(18)]
    return per * 4 + comp * 4


def _check(values, ranges, names, source: str, what: str) -> None:
    from twin.errors import InputError
    vals = list(values)
    if len(vals) != len(ranges):
        raise InputError(source, what, f"has {len(vals)} entries, the datapath (version {DATAPATH_VERSION}) "
                                       f"has {len(ranges)}")
    for i, (v, (lo, hi), name) in enumerate(zip(vals, ranges, names)):
        if not isinstance(v, int) and not (hasattr(v, "dtype") and v.dtype.kind in "iu"):
            raise InputError(source, f"{what}[{i}] ({name})", f"{v!r} is not an integer")
        if not lo <= int(v) <= hi:
            raise InputError(source, f"{what}[{i}] ({name})", f"{int(v)} outside the allowed range [{lo}, {hi}]")


def check_registers(regs, source: str, what: str = "registers") -> None:
    """Raise :class:`twin.errors.InputError` naming file, register and range if a register is out of range."""
    _check(regs, register_ranges(), register_names(), source, what)


def check_state(state, source: str, what: str = "initial_state") -> None:
    """Raise :class:`twin.errors.InputError` if a state register is outside its width."""
    _check(state, state_ranges(), state_names(), source, what)


def state_names() -> list[str]:
    """Names of all ``NSTATE`` state registers, ``'<channel>.<register>'``."""
    from firmware_model.formats import CHANNEL_NAMES
    return ([f"{ch}.{n}" for ch in CHANNEL_NAMES for n in STATE_NAMES_CH]
            + [f"{ch}.{n}" for ch in CHANNEL_NAMES for n in STATE_NAMES_COMP_CH])


def upgrade_v2(regs=None, state=None):
    """A version-2 register set / state as version 3: the compensation registers and states 0 (off).

    Returns ``(regs, state)`` as int64 arrays (``None`` stays ``None``); ``regs[R_VERSION]``
    becomes 3. Arrays that already have the version-3 length are returned unchanged (copies).
    """
    import numpy as np
    r = s = None
    if regs is not None:
        r = np.asarray(regs, dtype=np.int64).copy()
        if r.shape == (NREG_V2,):
            r = np.concatenate([r, np.zeros(NREG - NREG_V2, np.int64)])
            r[R_VERSION] = DATAPATH_VERSION
    if state is not None:
        s = np.asarray(state, dtype=np.int64).copy()
        if s.shape == (NSTATE_V2,):
            s = np.concatenate([s, np.zeros(NSTATE - NSTATE_V2, np.int64)])
    return r, s


def state_formats() -> list[str]:
    """Human-readable format of each state register (``NSTATE_CH`` per channel, then the compensation's)."""
    from firmware_model import formats as f
    g = f.GUARD_STATE
    return [
        "Q16.0 position code",
        f"s48, I-format+{g} (current LSB * 2^-{f.FRAC_I + g})",
        f"s48, position code * 2^-{g}",
        f"s{f.W_SUM}, I-format (current LSB * 2^-{f.FRAC_I})",
        f"s48, current LSB * 2^-{f.FRAC_I + g}",
        f"s48, position code * 2^-{g}",
        "s2, -1/0/+1",
        f"s{f.W_SUM}, current LSB * 2^-{f.FRAC_I}",
        f"s48, duty count * 2^-{f.FRAC_U + g}",
        f"s{f.W_SUM}, duty count * 2^-{f.FRAC_U}",
        f"s48, duty count * 2^-{f.FRAC_U + g}",
        "s2, -1/0/+1",
        f"s{f.W_SUM}, current LSB * 2^-{f.FRAC_I}",
        f"s{f.W_DATA}, duty count * 2^-{f.FRAC_U}",
        "s16, duty count",
    ]


def state_formats_comp() -> list[str]:
    """Format of each per-channel compensation state (``STATE_NAMES_COMP_CH``)."""
    from firmware_model import formats as f
    return [f"s41 (|v| <= 2^40 - 1), position code * 2^-{f.GUARD_COMP}",
            f"s41 (|v| <= 2^40 - 1), position code * 2^-{f.GUARD_COMP}", "s18, position code"]
