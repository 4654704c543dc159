"""Register, state and counter maps of the controller (index constants).

``regs`` (int64, ``(NREG,)``) is what would be loaded into the FPGA: one
coefficient = a mantissa register ``*_M`` (signed 18 bit) and a shift
register ``*_F`` (right shift, 0..COEF_SHIFT_MAX), plus enables and
limits. ``state`` (int64, ``(NSTATE,)``) holds every internal register
that survives a tick, ``NSTATE_CH`` per channel, channel-major.
``counters`` (int64, ``(NCOUNTER,)``) counts saturation / clamp /
anti-windup events per site, summed over channels.

Bearing index b: 0 upper, 1 lower. Channel ch: 0 upper_x, 1 upper_y,
2 lower_x, 3 lower_y; bearing of ch is ``ch // 2``; the same-axis
channel of the other bearing is ``ch ^ 2``.
"""
from __future__ import annotations

# --- registers ----------------------------------------------------------------
R_VERSION = 0                 # datapath format version, must equal DATAPATH_VERSION
DATAPATH_VERSION = 1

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
NREG = 54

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
NSTATE = 4 * NSTATE_CH

STATE_NAMES_CH = ("y_prev", "pos_int", "d_lp", "pos_sum_prev", "pos_lp", "cpl_lp",
                  "pos_clamp_flag", "err_prev", "cur_int", "cur_sum_prev", "cur_lp",
                  "volt_clamp_flag", "i_cmd", "u_set", "duty")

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
NCOUNTER = 16
COUNTER_NAMES = ("pdiff_sat", "dop_sat", "pos_sum_sat", "pos_int_clamp", "pos_aw_freeze",
                 "pos_lp_diff_sat", "cmd_sum_sat", "i_cmd_clamp", "err_sat", "cur_int_clamp",
                 "cur_aw_freeze", "cur_sum_sat", "cur_lp_diff_sat", "u_clamp", "duty_clamp",
                 "state_sat")


def pos_reg(b: int, off: int) -> int:
    """Index of register ``off`` of position block ``b`` (0 upper, 1 lower)."""
    return R_POS + b * POS_STRIDE + off


def cpl_reg(c: int, off: int) -> int:
    """Index of register ``off`` of coupling block ``c`` (0 C_q,ul, 1 C_q,lu)."""
    return R_CPL + c * CPL_STRIDE + off


def cur_reg(b: int, off: int) -> int:
    """Index of register ``off`` of current block ``b``."""
    return R_CUR + b * CUR_STRIDE + off


def lim_reg(b: int, off: int) -> int:
    """Index of limit register ``off`` of bearing ``b``."""
    return R_LIM + b * LIM_STRIDE + off


def state_names() -> list[str]:
    """Names of all ``NSTATE`` state registers, ``'<channel>.<register>'``."""
    from firmware_model.formats import CHANNEL_NAMES
    return [f"{ch}.{n}" for ch in CHANNEL_NAMES for n in STATE_NAMES_CH]


def state_formats() -> list[str]:
    """Human-readable format of each per-channel state register."""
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
        f"s{f.W_DATA}, current LSB * 2^-{f.FRAC_I}",
        f"s48, duty count * 2^-{f.FRAC_U + g}",
        f"s{f.W_SUM}, duty count * 2^-{f.FRAC_U}",
        f"s48, duty count * 2^-{f.FRAC_U + g}",
        "s2, -1/0/+1",
        f"s{f.W_DATA}, current LSB * 2^-{f.FRAC_I}",
        f"s{f.W_DATA}, duty count * 2^-{f.FRAC_U}",
        "s13, duty count",
    ]
