"""Independent second implementation of the datapath in plain Python integers.

Used only by the tests and by ``twin firmware verify``/``check``. It is
written separately from :mod:`firmware_model.kernel` (no shared helpers:
rounding here is done with ``divmod``, saturation with explicit bounds)
and it *asserts* the width budget of DATAPATH.md at every site: each
multiplier operand fits 27 bits, each coefficient 18 bits, each product
and accumulator 48 bits. A violated budget raises ``AssertionError``.
Slow (about 4.5k ticks/s, against ~2.4M ticks/s for the numba kernel); fine for an oracle.
"""
from __future__ import annotations

from firmware_model import formats as fm
from firmware_model import regmap as rm


class WidthError(AssertionError):
    """An intermediate value exceeded its declared word length."""


def _fits(v: int, bits: int, what: str) -> int:
    if not -(1 << (bits - 1)) <= v < (1 << (bits - 1)):
        raise WidthError(f"{what} = {v} exceeds s{bits}")
    return v


def _round_shift(v: int, n: int) -> int:
    # round half up: floor(v / 2^n + 1/2), via divmod on Python ints
    if n == 0:
        return v
    q, r = divmod(v, 1 << n)
    return q + (1 if 2 * r >= (1 << n) else 0)


def _saturate(v: int, bits: int, counters: list, site: int) -> int:
    top = 2 ** (bits - 1)
    if v >= top:
        counters[site] += 1
        return top - 1
    if v < -top:
        counters[site] += 1
        return -top
    return v


def _limit(v: int, lim: int, counters: list, site: int) -> tuple[int, int]:
    if v > lim:
        counters[site] += 1
        return lim, 1
    if -v > lim:
        counters[site] += 1
        return -lim, -1
    return v, 0


def _product(x: int, m: int, f: int, what: str) -> int:
    _fits(x, fm.W_DATA, what + " operand")
    _fits(m, fm.W_COEF, what + " coefficient")
    assert 0 <= f <= fm.COEF_SHIFT_MAX, f"{what}: shift {f}"
    return _round_shift(_fits(x * m, fm.W_ACC, what + " product"), f)


def _sin_entry(k: int) -> int:
    # the sine table's definition (DATAPATH.md step 0b), written out again: round half away
    # from zero of 2^16 sin(2 pi k / 1024), by symmetry from the first quadrant
    import math
    n = 1 << fm.SINCOS_BITS
    k %= n
    sign = 1
    if k >= n // 2:
        k, sign = k - n // 2, -1
    if k > n // 4:
        k = n // 2 - k
    x = fm.SINCOS_ONE * math.sin(math.pi * k / (n // 2))
    return sign * int(math.floor(x + 0.5))


_SIN = [_sin_entry(k) for k in range(1 << fm.SINCOS_BITS)]


class OracleController:
    """Pure-Python-int controller with the same registers, state and counters.

    Parameters
    ----------
    regs : sequence of int
        ``NREG`` register values.
    state : sequence of int, optional
        ``NSTATE`` initial state (zeros by default).
    """

    def __init__(self, regs, state=None):
        self.regs = [int(r) for r in regs]
        self.state = [0] * rm.NSTATE if state is None else [int(s) for s in state]
        self.counters = [0] * rm.NCOUNTER

    def _reg(self, i: int) -> int:
        return self.regs[i]

    def _lowpass(self, idx: int, u: int, u_prev: int, m: int, f: int, mul_guard: int,
                 diff_site: int, what: str) -> int:
        g = fm.GUARD_STATE
        s = self.state[idx]
        s_at_port = _round_shift(s, g - mul_guard)
        diff = _saturate((u + u_prev) * 2 ** mul_guard - 2 * s_at_port, fm.W_DATA,
                         self.counters, diff_site)
        s = _saturate(s + _product(diff, m, f, what), fm.W_ACC, self.counters, rm.C_STATE_SAT)
        self.state[idx] = s
        return _round_shift(s, g - mul_guard)

    def _notch(self, ch: int, y: int) -> int:
        R, st, cn = self._reg, self.state, self.counters
        base = rm.S_COMP + rm.NSTATE_COMP_CH * ch
        if R(rm.R_COMP_EN) == 0:
            st[base:base + 3] = [0, 0, 0]
            return y
        bear = 0 if ch < 2 else 1
        angle = R(rm.R_ANGLE)
        assert 0 <= angle < 2 ** fm.ANGLE_BITS
        turn16 = angle // 2 ** (fm.ANGLE_BITS - fm.PHASE_BITS)
        n = 1 << fm.SINCOS_BITS
        per = 2 ** (fm.PHASE_BITS - fm.SINCOS_BITS)
        k_dem = turn16 // per
        k_rem = ((turn16 + R(rm.comp_reg(bear, rm.QPH))) % 2 ** fm.PHASE_BITS) // per
        s_dem, c_dem = _SIN[k_dem], _SIN[(k_dem + n // 4) % n]
        s_rem, c_rem = _SIN[k_rem], _SIN[(k_rem + n // 4) % n]
        a, b = st[base + rm.SQ_A], st[base + rm.SQ_B]
        a9 = _fits(_round_shift(a, fm.COMP_EST_SHIFT), fm.W_DATA, "notch cos state")
        b9 = _fits(_round_shift(b, fm.COMP_EST_SHIFT), fm.W_DATA, "notch sin state")
        est = _fits(a9 * c_rem, fm.W_ACC, "notch a cos") + _fits(b9 * s_rem, fm.W_ACC, "notch b sin")
        y_hat = _fits(_round_shift(_fits(est, fm.W_ACC, "notch sum"),
                                   fm.GUARD_COMP - fm.COMP_EST_SHIFT + 16), 18, "y_hat")
        y_c = _saturate(y - y_hat, fm.ADC_BITS, cn, rm.C_COMP_SAT)
        err = y if R(rm.R_COMP_MODE) else y_c
        m, f = R(rm.comp_reg(bear, rm.QG_M)), R(rm.comp_reg(bear, rm.QG_F))
        for idx, table in ((base + rm.SQ_A, c_dem), (base + rm.SQ_B, s_dem)):
            demod = _round_shift(_fits(err * table, fm.W_ACC, "notch demod"), fm.COMP_DEMOD_SHIFT)
            st[idx], _ = _limit(st[idx] + _product(demod, m, f, "notch gain"), fm.COMP_INT_MAX, cn,
                                rm.C_COMP_INT_CLAMP)
        st[base + rm.SQ_YHAT] = y_hat
        return y_c

    def step(self, adc) -> list[int]:
        """One tick; ``adc`` 8 ints; returns the 4 duties."""
        g, gp = fm.GUARD_STATE, fm.GUARD_P_MUL
        st, cn, R = self.state, self.counters, self._reg
        adc = [int(a) for a in adc]
        for a in adc:
            _fits(a, fm.ADC_BITS, "adc")
        # step 0: test signals added to the codes, the sums saturated to the ADC's s16
        tests = [R(rm.R_TST_POS + ch) for ch in range(4)] + [R(rm.R_TST_CUR + ch) for ch in range(4)]
        for t in tests:
            _fits(t, fm.ADC_BITS, "test signal")
        adc = [_saturate(a + t, fm.ADC_BITS, cn, rm.C_TST_SAT) for a, t in zip(adc, tests)]
        # step 0b: synchronous compensation (generalized notch filter), per channel
        for ch in (0, 2, 1, 3):
            adc[ch] = self._notch(ch, adc[ch])
        pid_out, cpl_out = [0] * 4, [0] * 4
        for ch in range(4):
            bear = 0 if ch < 2 else 1
            base = ch * rm.NSTATE_CH
            y, y_old = adc[ch], st[base + rm.S_Y_PREV]
            pr = lambda off: R(rm.pos_reg(bear, off))  # noqa: E731
            prop = _product(y, pr(rm.PKP_M), pr(rm.PKP_F), "P")
            lpd = self._lowpass(base + rm.S_PDLP, y, y_old, pr(rm.PAD_M), pr(rm.PAD_F), gp,
                                rm.C_PDIFF_SAT, "D low-pass")
            hp = _saturate(y * 2 ** gp - lpd, fm.W_DATA, cn, rm.C_DOP_SAT)
            deriv = _product(hp, pr(rm.PKDW_M), pr(rm.PKDW_F), "D")
            step_i = _product(y + y_old, pr(rm.PKI_M), pr(rm.PKI_F), "I")
            direction = st[base + rm.S_PFLAG]
            # I* = -(... + integrator): a rising integrator lowers I*
            if direction * step_i < 0:
                cn[rm.C_PAW_FREEZE] += 1
            else:
                st[base + rm.S_PINT], _ = _limit(st[base + rm.S_PINT] + step_i,
                                                 R(rm.lim_reg(bear, rm.LIM_PINT)), cn,
                                                 rm.C_PINT_CLAMP)
            total = _saturate(prop + _round_shift(st[base + rm.S_PINT], g) + deriv, fm.W_SUM,
                              cn, rm.C_PSUM_SAT)
            pid_out[ch] = self._lowpass(base + rm.S_PLP, total, st[base + rm.S_PV_PREV],
                                        pr(rm.PAL_M), pr(rm.PAL_F), 0, rm.C_PLP_SAT, "PID LP")
            st[base + rm.S_PV_PREV] = total
            # coupling block fed by this channel's position drives the other bearing
            blk = 1 - bear
            cr = lambda off: R(rm.cpl_reg(blk, off))  # noqa: E731
            lpc = self._lowpass(base + rm.S_CLP, y, y_old, cr(rm.CA_M), cr(rm.CA_F), gp,
                                rm.C_PDIFF_SAT, "coupling LP")
            hpc = _saturate(y * 2 ** gp - lpc, fm.W_DATA, cn, rm.C_DOP_SAT)
            lpc = _saturate(lpc, fm.W_DATA, cn, rm.C_DOP_SAT)
            cpl_out[ch] = (_product(lpc, cr(rm.CKP_M), cr(rm.CKP_F), "coupling P")
                           + _product(hpc, cr(rm.CKDW_M), cr(rm.CKDW_F), "coupling D"))
        for ch in range(4):
            st[ch * rm.NSTATE_CH + rm.S_Y_PREV] = adc[ch]
        duties = [0] * 4
        # same evaluation order as the hardware: per axis, upper then lower
        for ch in (0, 2, 1, 3):
            bear = 0 if ch < 2 else 1
            base = ch * rm.NSTATE_CH
            other = (ch + 2) % 4
            s = _saturate(pid_out[ch] + cpl_out[other], fm.W_DATA, cn, rm.C_CMD_SUM_SAT)
            icmd, d = _limit(-s, R(rm.lim_reg(bear, rm.LIM_ICMD)), cn, rm.C_ICMD_CLAMP)
            st[base + rm.S_PFLAG] = d
            st[base + rm.S_ICMD] = icmd
            cr = lambda off: R(rm.cur_reg(bear, off))  # noqa: E731
            err = _saturate(icmd - adc[4 + ch] * 2 ** fm.FRAC_I, fm.W_DATA, cn, rm.C_ERR_SAT)
            prop = _product(err, cr(rm.IKP_M), cr(rm.IKP_F), "current P")
            step_i = _product(err + st[base + rm.S_E_PREV], cr(rm.IKI_M), cr(rm.IKI_F), "current I")
            st[base + rm.S_E_PREV] = err
            if st[base + rm.S_UFLAG] * step_i > 0:
                cn[rm.C_IAW_FREEZE] += 1
            else:
                st[base + rm.S_IINT], _ = _limit(st[base + rm.S_IINT] + step_i, R(rm.R_CINT), cn,
                                                 rm.C_IINT_CLAMP)
            total = _saturate(prop + _round_shift(st[base + rm.S_IINT], g), fm.W_SUM, cn,
                              rm.C_ISUM_SAT)
            if cr(rm.ILP_EN):
                u = self._lowpass(base + rm.S_ILP, total, st[base + rm.S_IV_PREV], cr(rm.IA_M),
                                  cr(rm.IA_F), 0, rm.C_ILP_SAT, "current LP")
            else:
                u = total
                st[base + rm.S_ILP] = total * 2 ** g
            st[base + rm.S_IV_PREV] = total
            u, d = _limit(u, R(rm.R_UMAX), cn, rm.C_U_CLAMP)
            st[base + rm.S_UFLAG] = d
            st[base + rm.S_U] = u
            duty, _ = _limit(_round_shift(u, fm.FRAC_U), R(rm.R_DUTY), cn, rm.C_DUTY_CLAMP)
            st[base + rm.S_DUTY] = duty
            duties[ch] = duty
        for v in st:
            _fits(v, fm.W_ACC, "state register")
        return duties

    def run(self, adc_block, trace: bool = False, test_block=None):
        """Run over ``(N, 8)`` codes; returns ``(duties (N,4) list, states (N,NSTATE) list)``.

        ``test_block`` ``(N, 8)``, optional: the test-signal registers (positions,
        then currents) written before each tick; ``(N, 9)``: column 8 the angle word.
        """
        duties, states = [], []
        for k, row in enumerate(adc_block):
            if test_block is not None:
                for j in range(4):
                    self.regs[rm.R_TST_POS + j] = int(test_block[k][j])
                    self.regs[rm.R_TST_CUR + j] = int(test_block[k][4 + j])
                if len(test_block[k]) > 8:
                    self.regs[rm.R_ANGLE] = int(test_block[k][8])
            duties.append(self.step(row))
            if trace:
                states.append(list(self.state))
        return duties, states
