// C harness around the Verilated amb_ctrl, compiled into a shared library that Python loads
// with ctypes (firmware_model/rtl_sim.py). Every call runs whole ticks (or host accesses) in C++;
// Python never drives a clock. All values are int64, as in firmware_model.
#include "Vamb_ctrl.h"
#include "verilated.h"

#include <cstdint>

namespace {

struct Rtl {
    VerilatedContext* ctx;
    Vamb_ctrl* m;
    int64_t cycles;          // clocks since creation
    int64_t last_tick;       // clocks from start to done of the last tick
    int64_t shadow[71];      // registers as last written (rtl_fw_step writes only what changed)
    bool in_reset;           // rtl_fw_step mode 1 has cleared the state
};

inline void clock(Rtl* h) {
    h->m->clk = 0;
    h->m->eval();
    h->m->clk = 1;
    h->m->eval();
    h->cycles++;
}

inline int64_t sx48(uint64_t v) {
    v &= 0xFFFFFFFFFFFFull;
    return (v & 0x800000000000ull) ? static_cast<int64_t>(v | 0xFFFF000000000000ull)
                                   : static_cast<int64_t>(v);
}

inline void write(Rtl* h, int addr, int64_t v) {
    h->m->host_we = 1;
    h->m->host_addr = static_cast<uint8_t>(addr);
    h->m->host_wdata = static_cast<uint64_t>(v) & 0xFFFFFFFFFFFFull;
    clock(h);
    h->m->host_we = 0;
}

inline int64_t read(Rtl* h, int addr) {
    h->m->host_addr = static_cast<uint8_t>(addr);
    h->m->eval();
    return sx48(h->m->host_rdata);
}

// one tick: ADC codes in, duties out; returns the clocks from the start edge to done
inline int64_t tick(Rtl* h, const int64_t* adc, int64_t* duty) {
    for (int w = 0; w < 4; ++w) {
        uint32_t lo = static_cast<uint32_t>(adc[2 * w]) & 0xFFFFu;
        uint32_t hi = static_cast<uint32_t>(adc[2 * w + 1]) & 0xFFFFu;
        h->m->adc[w] = lo | (hi << 16);
    }
    h->m->start = 1;
    clock(h);
    h->m->start = 0;
    int64_t n = 1;
    while (!h->m->done) {
        clock(h);
        if (++n > 100000) return -1;   // never: the schedule is fixed
    }
    uint64_t d = h->m->duty;
    for (int ch = 0; ch < 4; ++ch) duty[ch] = static_cast<int16_t>((d >> (16 * ch)) & 0xFFFFu);
    h->last_tick = n;
    return n;
}

}  // namespace

extern "C" {

// address map (amb_ctrl.v)
static const int A_STATE = 0x40, A_CNT = 0x80, NREG = 71, NSTATE_CH = 15, NCNT = 19, NSTATE = 72;
static const int R_TST = 54, R_ANGLE = 70;

// host address of register i (0..70) and of state word j (0..71, regmap.py order)
static inline int reg_addr(int i) { return i < 62 ? i : 0xA0 + (i - 62); }
static inline int state_addr(int j) {
    return j < 60 ? A_STATE + 16 * (j / NSTATE_CH) + j % NSTATE_CH : 0xC0 + 4 * ((j - 60) / 3) + (j - 60) % 3;
}

void* rtl_new() {
    Rtl* h = new Rtl;
    h->ctx = new VerilatedContext;
    h->m = new Vamb_ctrl(h->ctx);
    h->cycles = 0;
    h->last_tick = 0;
    h->in_reset = false;
    for (int i = 0; i < NREG; ++i) h->shadow[i] = 0;
    h->m->host_we = 0;
    h->m->start = 0;
    h->m->rst = 1;
    clock(h);
    clock(h);
    h->m->rst = 0;
    return h;
}

void rtl_free(void* p) {
    Rtl* h = static_cast<Rtl*>(p);
    h->m->final();
    delete h->m;
    delete h->ctx;
    delete h;
}

void rtl_write(void* p, int64_t addr, int64_t v) { write(static_cast<Rtl*>(p), static_cast<int>(addr), v); }

int64_t rtl_read(void* p, int64_t addr) { return read(static_cast<Rtl*>(p), static_cast<int>(addr)); }

int64_t rtl_cycles(void* p) { return static_cast<Rtl*>(p)->cycles; }

// registers (NREG, index 0 is the read-only version and is skipped), state (72), counters (19)
void rtl_load(void* p, const int64_t* regs, const int64_t* state, const int64_t* counters) {
    Rtl* h = static_cast<Rtl*>(p);
    if (regs)
        for (int i = 1; i < NREG; ++i) {
            write(h, reg_addr(i), regs[i]);
            h->shadow[i] = regs[i];
        }
    if (state)
        for (int j = 0; j < NSTATE; ++j) write(h, state_addr(j), state[j]);
    if (counters)
        for (int k = 0; k < NCNT; ++k) write(h, A_CNT + k, counters[k]);
}

// read back registers (NREG), state (72) and counters (19); any pointer may be null
void rtl_dump(void* p, int64_t* regs, int64_t* state, int64_t* counters) {
    Rtl* h = static_cast<Rtl*>(p);
    if (regs)
        for (int i = 0; i < NREG; ++i) regs[i] = read(h, reg_addr(i));
    if (state)
        for (int j = 0; j < NSTATE; ++j) state[j] = read(h, state_addr(j));
    if (counters)
        for (int k = 0; k < NCNT; ++k) counters[k] = read(h, A_CNT + k);
}

// one tick (the co-simulation calls this from numba through its address)
int64_t rtl_tick(void* p, const int64_t* adc, int64_t* duty) { return tick(static_cast<Rtl*>(p), adc, duty); }

// The simulator's external-controller hook (twin/sim/extctrl.py), all arguments int64:
// mode 0: write the registers that differ from the last ones written (register-set switches,
// test signals, the angle), run one tick, duties out, the 19 counters read back; mode 1: held in reset
// (amplifier trip), the state cleared once per episode. Returns 0, or 2 (EXT_STOP: end the run)
// if a tick never finished; the clocks are counted in h->cycles (rtl_cycles).
int64_t rtl_fw_step(int64_t p, int64_t mode, int64_t regs_p, int64_t adc_p, int64_t duty_p, int64_t cnt_p) {
    Rtl* h = reinterpret_cast<Rtl*>(p);
    if (mode == 1) {
        if (!h->in_reset)
            for (int j = 0; j < NSTATE; ++j) write(h, state_addr(j), 0);
        h->in_reset = true;
        return 0;
    }
    h->in_reset = false;
    const int64_t* regs = reinterpret_cast<const int64_t*>(regs_p);
    for (int i = 1; i < NREG; ++i)
        if (regs[i] != h->shadow[i]) {
            write(h, reg_addr(i), regs[i]);
            h->shadow[i] = regs[i];
        }
    int64_t c = tick(h, reinterpret_cast<const int64_t*>(adc_p), reinterpret_cast<int64_t*>(duty_p));
    int64_t* cnt = reinterpret_cast<int64_t*>(cnt_p);
    for (int k = 0; k < NCNT; ++k) cnt[k] = read(h, A_CNT + k);
    return c < 0 ? 2 : 0;
}

// n ticks: adc (n, 8); test (n, ntest) written before each tick, or null: 8 test signals and, with
// ntest = 9, the angle word; duty (n, 4) out; trace (n, 72) state after each tick, or null.
// Returns the largest clock count from start to done, -1 if a tick never finished.
int64_t rtl_run(void* p, int64_t n, const int64_t* adc, const int64_t* test, int64_t ntest, int64_t* duty,
                int64_t* trace) {
    Rtl* h = static_cast<Rtl*>(p);
    int64_t worst = 0;
    for (int64_t t = 0; t < n; ++t) {
        if (test) {
            for (int j = 0; j < 8; ++j) write(h, R_TST + j, test[ntest * t + j]);
            if (ntest > 8) write(h, reg_addr(R_ANGLE), test[ntest * t + 8]);
        }
        int64_t c = tick(h, adc + 8 * t, duty + 4 * t);
        if (c < 0) return -1;
        if (c > worst) worst = c;
        if (trace)
            for (int j = 0; j < NSTATE; ++j) trace[NSTATE * t + j] = read(h, state_addr(j));
    }
    return worst;
}

// One tick like rtl_tick, with the duty port read after every clock: duty (max, 4) holds the four
// s16 codes after clock c (c = 1 is the edge that samples start) in row c - 1. Returns the clocks
// from start to done, -1 if done did not come within max clocks. For the timing of DATAPATH.md 7.
int64_t rtl_tick_clocks(void* p, const int64_t* adc, int64_t* duty, int64_t max) {
    Rtl* h = static_cast<Rtl*>(p);
    for (int w = 0; w < 4; ++w) {
        uint32_t lo = static_cast<uint32_t>(adc[2 * w]) & 0xFFFFu;
        uint32_t hi = static_cast<uint32_t>(adc[2 * w + 1]) & 0xFFFFu;
        h->m->adc[w] = lo | (hi << 16);
    }
    h->m->start = 1;
    for (int64_t n = 1; n <= max; ++n) {
        clock(h);
        h->m->start = 0;
        uint64_t d = h->m->duty;
        for (int ch = 0; ch < 4; ++ch) duty[4 * (n - 1) + ch] = static_cast<int16_t>((d >> (16 * ch)) & 0xFFFFu);
        if (h->m->done) {
            h->last_tick = n;
            return n;
        }
    }
    return -1;
}

}  // extern "C"
