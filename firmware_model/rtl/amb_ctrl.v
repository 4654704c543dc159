// amb_ctrl: the AMB controller datapath (firmware_model/DATAPATH.md, datapath version 2) as
// synthesizable Verilog-2005. Bit-exact with firmware_model/kernel.py and oracle.py.
//
// One main cycle (tick) per `start` pulse: 8 ADC codes in, 4 duty codes out, 60 state words and
// 17 event counters updated, `done` set. One shared 27x18 -> 45 bit multiplier (one DSP48E2:
// registered A/B, M/P registers) runs the tick's 44 products; a variable round-half-up shifter
// and a 50-bit ALU do every saturation, clamp and alignment of DATAPATH.md section 2-3.
// Schedule and timing: DATAPATH.md section 7 (182 clocks per tick from the start edge to done).
//
// Host port (one clock per write, writes ignored while busy or while start is taken):
//   0x00        version (read-only, reads 2)
//   0x01-0x3d   registers 1..61 of regmap.py (write; read back as stored, sign-extended)
//   0x40 + 16*ch + w   state word w (0..14) of channel ch (regmap.STATE_NAMES_CH), read/write
//   0x80 + k    counter k (0..16, regmap.COUNTER_NAMES), 32 bit, read/write, read back zero-extended
// host_rdata is combinational in host_addr.
`default_nettype none

module amb_ctrl (
    input  wire         clk,
    input  wire         rst,          // synchronous, active high: clears everything
    input  wire         host_we,
    input  wire [7:0]   host_addr,
    input  wire [47:0]  host_wdata,
    output reg  [47:0]  host_rdata,
    input  wire         start,        // sampled when !busy: latch adc, begin a tick
    input  wire [127:0] adc,          // s16 codes: [16*j +: 16], j = pos ux,uy,lx,ly, cur ux,uy,lx,ly
    output wire         busy,
    output reg          done,         // set when a tick ends, cleared by the next start
    output wire [63:0]  duty          // s16 duty codes [16*ch +: 16]; channel ch changes at clock 103 + 26 ch of a tick
);
    localparam integer W = 50;                       // ALU width (every intermediate < 2^49)
    localparam signed [W-1:0] ONE = {{(W-1){1'b0}}, 1'b1};
    localparam signed [W-1:0] ZERO = {W{1'b0}};

    // counter indices (regmap.py)
    localparam integer C_PDIFF = 0, C_DOP = 1, C_PSUM = 2, C_PINT = 3, C_PAW = 4, C_PLP = 5,
                       C_CMDSUM = 6, C_ICMD = 7, C_ERR = 8, C_IINT = 9, C_IAW = 10, C_ISUM = 11,
                       C_ILP = 12, C_UCL = 13, C_DUTY = 14, C_STATE = 15, C_TST = 16;
    localparam integer NCNT = 17;
    localparam [4:0] NCNT5 = 5'd17;

    // ---------------------------------------------------------------- helpers (combinational)
    function signed [W-1:0] hi_of(input integer b);            // 2^(b-1) - 1
        hi_of = (ONE <<< (b - 1)) - ONE;
    endfunction
    function signed [W-1:0] sat(input signed [W-1:0] v, input integer b);
        sat = (v > hi_of(b)) ? hi_of(b) : ((v < -hi_of(b) - ONE) ? -hi_of(b) - ONE : v);
    endfunction
    function ovf(input signed [W-1:0] v, input integer b);     // sat() clips
        ovf = (v > hi_of(b)) || (v < -hi_of(b) - ONE);
    endfunction
    // symmetric clamp to [-lim, lim]; nlim = -lim is a register (written with lim), so that the
    // clamp is two compares in parallel
    function signed [W-1:0] clampv(input signed [W-1:0] v, input signed [W-1:0] lim, input signed [W-1:0] nlim);
        clampv = (v > lim) ? lim : ((v < nlim) ? nlim : v);
    endfunction
    function signed [1:0] clampdir(input signed [W-1:0] v, input signed [W-1:0] lim, input signed [W-1:0] nlim);
        clampdir = (v > lim) ? 2'sd1 : ((v < nlim) ? -2'sd1 : 2'sd0);
    endfunction
    function signed [W-1:0] rsh(input signed [W-1:0] v, input integer n);  // shr_round, n >= 1
        rsh = (v + (ONE <<< (n - 1))) >>> n;
    endfunction
    function signed [W-1:0] x16(input [15:0] v); x16 = $signed({{(W-16){v[15]}}, v}); endfunction
    function signed [W-1:0] x26(input [25:0] v); x26 = $signed({{(W-26){v[25]}}, v}); endfunction
    function signed [W-1:0] x27(input [26:0] v); x27 = $signed({{(W-27){v[26]}}, v}); endfunction
    function signed [W-1:0] x48(input [47:0] v); x48 = $signed({{(W-48){v[47]}}, v}); endfunction

    // ---------------------------------------------------------------- registers (regmap.py)
    reg signed [17:0] coef_m [0:21];   // pair p: pos b 5b+{kp,ki,kdw,alpha_d,alpha_lp},
    reg        [5:0]  coef_f [0:21];   //   cpl c 10+3c+{kp,kdw,alpha}, cur b 16+3b+{kp,ki,alpha}
    reg        [1:0]  lpen;            // CI_uu/CI_ll.lp_enable
    reg signed [47:0] lim [0:6];       // icmd_max0, pos_int_max0, icmd_max1, pos_int_max1,
                                       // u_max, cur_int_max, duty_max (registers 47..53)
    reg signed [47:0] nlim [0:6];      // their negatives
    reg signed [15:0] tst [0:7];       // test_pos[0..3], test_cur[0..3] (registers 54..61)

    // ---------------------------------------------------------------- state (section 5)
    reg signed [15:0] s_yprev  [0:3];
    reg signed [47:0] s_pint   [0:3];
    reg signed [47:0] s_dlp    [0:3];
    reg signed [25:0] s_pvprev [0:3];
    reg signed [47:0] s_plp    [0:3];
    reg signed [47:0] s_clp    [0:3];
    reg signed [1:0]  s_pflag  [0:3];
    reg signed [25:0] s_eprev  [0:3];
    reg signed [47:0] s_iint   [0:3];
    reg signed [25:0] s_ivprev [0:3];
    reg signed [47:0] s_ilp    [0:3];
    reg signed [1:0]  s_uflag  [0:3];
    reg signed [25:0] s_icmd   [0:3];
    reg signed [26:0] s_u      [0:3];
    reg signed [15:0] s_duty   [0:3];
    reg        [31:0] cnt      [0:NCNT-1];

    // per-tick working registers
    reg signed [15:0] y_r  [0:3];      // position code + test signal (step 0)
    reg signed [15:0] ic_r [0:3];      // current code + test signal
    reg signed [W-1:0] cpl_r [0:3];    // coupling output fed by channel ch (I-format)
    reg signed [W-1:0] t_p, t_c, t_v, t_s, t_e, t_hp, t_d;   // products and sums kept between steps
    reg signed [W-1:0] r_a, r_b;       // aligned state words (shr_round(., 7 | 10 | 16)), one step ahead
    reg signed [W-1:0] r_ys;           // pre-adder y + y_prev
    reg signed [W-1:0] r_s1, r_s2;     // raw sums, saturated or clamped in the next step
    reg                r_frz;          // anti-windup decision for the next step
    reg [NCNT*4-1:0]   cinc_r;         // counter increments, added one clock later

    // ---------------------------------------------------------------- sequencer
    localparam [1:0] PH_IDLE = 2'd0, PH_A = 2'd1, PH_B = 2'd2, PH_END = 2'd3;
    localparam [4:0] KA_LAST = 5'd18, KB_LAST = 5'd25;
    reg [1:0] phase;
    reg [1:0] ch;
    reg [4:0] k;
    assign busy = (phase != PH_IDLE);
    assign duty = {s_duty[3], s_duty[2], s_duty[1], s_duty[0]};

    // ---------------------------------------------------------------- shared multiplier
    // issue in step S: operands registered at the end of S, product at the end of S+1,
    // rounded at the end of S+2; `mres` is read in step S+3.
    reg signed [26:0] ma;
    reg signed [17:0] mb;
    reg        [5:0]  mf0, mf1;
    reg signed [44:0] prod;
    reg signed [W-1:0] mres;
    wire signed [44:0] ma_x = {{18{ma[26]}}, ma};
    wire signed [44:0] mb_x = {{27{mb[17]}}, mb};
    wire signed [W-1:0] prod_x = $signed({{(W-45){prod[44]}}, prod});
    wire signed [W-1:0] half = (mf1 == 6'd0) ? ZERO : (ONE <<< (mf1 - 6'd1));
    wire signed [W-1:0] prod_rnd = (prod_x + half) >>> mf1;   // shr_round(prod, f)

    // ---------------------------------------------------------------- host address decode
    localparam [2:0] DK_NONE = 3'd0, DK_VER = 3'd1, DK_M = 3'd2, DK_F = 3'd3, DK_LPEN = 3'd4,
                     DK_LIM = 3'd5, DK_TST = 3'd6;
    reg [2:0] dk;
    reg [4:0] di;
    reg [7:0] da;
    always @* begin
        dk = DK_NONE; di = 5'd0; da = 8'd0;
        if (host_addr == 8'd0) dk = DK_VER;
        else if (host_addr <= 8'd20) begin
            da = host_addr - 8'd1;  dk = da[0] ? DK_F : DK_M; di = da[5:1];
        end else if (host_addr <= 8'd32) begin
            da = host_addr - 8'd21; dk = da[0] ? DK_F : DK_M; di = 5'd10 + da[5:1];
        end else if (host_addr <= 8'd38) begin
            da = host_addr - 8'd33; dk = da[0] ? DK_F : DK_M; di = 5'd16 + da[5:1];
        end else if (host_addr == 8'd39) begin
            dk = DK_LPEN; di = 5'd0;
        end else if (host_addr <= 8'd45) begin
            da = host_addr - 8'd40; dk = da[0] ? DK_F : DK_M; di = 5'd19 + da[5:1];
        end else if (host_addr == 8'd46) begin
            dk = DK_LPEN; di = 5'd1;
        end else if (host_addr <= 8'd53) begin
            da = host_addr - 8'd47; dk = DK_LIM; di = da[4:0];
        end else if (host_addr <= 8'd61) begin
            da = host_addr - 8'd54; dk = DK_TST; di = da[4:0];
        end
    end

    wire [1:0] hch = host_addr[5:4];
    wire [3:0] hw = host_addr[3:0];
    always @* begin
        host_rdata = 48'd0;
        if (host_addr[7:6] == 2'b00) begin
            case (dk)
                DK_VER:  host_rdata = 48'd2;
                DK_M:    host_rdata = {{30{coef_m[di][17]}}, coef_m[di]};
                DK_F:    host_rdata = {42'd0, coef_f[di]};
                DK_LPEN: host_rdata = {47'd0, lpen[di[0]]};
                DK_LIM:  host_rdata = lim[di[2:0]];
                DK_TST:  host_rdata = {{32{tst[di[2:0]][15]}}, tst[di[2:0]]};
                default: host_rdata = 48'd0;
            endcase
        end else if (host_addr[7:6] == 2'b01) begin
            case (hw)
                4'd0:  host_rdata = {{32{s_yprev[hch][15]}}, s_yprev[hch]};
                4'd1:  host_rdata = s_pint[hch];
                4'd2:  host_rdata = s_dlp[hch];
                4'd3:  host_rdata = {{22{s_pvprev[hch][25]}}, s_pvprev[hch]};
                4'd4:  host_rdata = s_plp[hch];
                4'd5:  host_rdata = s_clp[hch];
                4'd6:  host_rdata = {{46{s_pflag[hch][1]}}, s_pflag[hch]};
                4'd7:  host_rdata = {{22{s_eprev[hch][25]}}, s_eprev[hch]};
                4'd8:  host_rdata = s_iint[hch];
                4'd9:  host_rdata = {{22{s_ivprev[hch][25]}}, s_ivprev[hch]};
                4'd10: host_rdata = s_ilp[hch];
                4'd11: host_rdata = {{46{s_uflag[hch][1]}}, s_uflag[hch]};
                4'd12: host_rdata = {{22{s_icmd[hch][25]}}, s_icmd[hch]};
                4'd13: host_rdata = {{21{s_u[hch][26]}}, s_u[hch]};
                4'd14: host_rdata = {{32{s_duty[hch][15]}}, s_duty[hch]};
                default: host_rdata = 48'd0;
            endcase
        end else if (host_addr[7:5] == 3'b100 && host_addr[4:0] < NCNT5) begin
            host_rdata = {16'd0, cnt[host_addr[4:0]]};
        end
    end

    // ---------------------------------------------------------------- datapath (combinational)
    // reads of the channel being processed
    wire        bb = ch[1];                       // bearing: 0 upper, 1 lower
    wire [4:0]  pb = bb ? 5'd5 : 5'd0;            // position PID coefficient pairs
    wire [4:0]  cb = bb ? 5'd10 : 5'd13;          // coupling fed by ch: lower -> C_q,ul, upper -> C_q,lu
    wire [4:0]  ib = bb ? 5'd19 : 5'd16;          // current PI
    wire signed [W-1:0] yc    = x16(y_r[ch]);
    wire signed [W-1:0] ypc   = x16(s_yprev[ch]);
    wire signed [W-1:0] dlp   = x48(s_dlp[ch]);
    wire signed [W-1:0] clp   = x48(s_clp[ch]);
    wire signed [W-1:0] pint  = x48(s_pint[ch]);
    wire signed [W-1:0] plp   = x48(s_plp[ch]);
    wire signed [W-1:0] iint  = x48(s_iint[ch]);
    wire signed [W-1:0] ilp   = x48(s_ilp[ch]);
    wire signed [W-1:0] lim_icmd = x48(lim[bb ? 2 : 0]);
    wire signed [W-1:0] lim_pint = x48(lim[bb ? 3 : 1]);
    wire signed [W-1:0] lim_umax = x48(lim[4]);
    wire signed [W-1:0] lim_cint = x48(lim[5]);
    wire signed [W-1:0] lim_duty = x48(lim[6]);
    wire signed [W-1:0] nlim_icmd = x48(nlim[bb ? 2 : 0]);
    wire signed [W-1:0] nlim_pint = x48(nlim[bb ? 3 : 1]);
    wire signed [W-1:0] nlim_umax = x48(nlim[4]);
    wire signed [W-1:0] nlim_cint = x48(nlim[5]);
    wire signed [W-1:0] nlim_duty = x48(nlim[6]);
    wire                lp_on = lpen[bb];

    reg                mul_go;
    reg signed [W-1:0] mul_a;       // operand (s27 by construction)
    reg [4:0]          mul_c;       // coefficient pair
    reg [NCNT*4-1:0]   cinc;        // counter increments of this clock
    // state writes of channel ch
    reg we_dlp, we_clp, we_pint, we_plp, we_pv, we_yprev, we_cpl, we_icmd, we_ev, we_iint,
        we_iv, we_ilp, we_u, we_duty;
    reg signed [W-1:0] n_dlp, n_clp, n_pint, n_plp, n_cpl, n_icmd, n_iint, n_ilp, n_u, n_duty;
    reg signed [1:0]   n_pflag, n_uflag;
    // working registers
    reg we_tp, we_tc, we_tv, we_ts, we_te, we_thp, we_td, we_ra, we_rb, we_ys, we_s1, we_s2, we_frz;
    reg signed [W-1:0] n_t, n_ra, n_rb, n_s1, n_s2;
    reg                n_frz;
    reg signed [W-1:0] x1;           // ALU intermediate
    reg signed [W-1:0] n_hp;
    reg [63:0]         y_in, i_in;   // step 0 results (sat16 of code + test signal)
    integer j;

    // Every clock does at most one add/subtract and one compare (saturation or clamp) in series;
    // the multiplier's result `mres` of an issue in step s is read in step s + 3.
    always @* begin
        mul_go = 1'b0; mul_a = ZERO; mul_c = 5'd0; cinc = {NCNT*4{1'b0}};
        we_dlp = 1'b0; we_clp = 1'b0; we_pint = 1'b0; we_plp = 1'b0; we_pv = 1'b0;
        we_yprev = 1'b0; we_cpl = 1'b0; we_icmd = 1'b0; we_ev = 1'b0; we_iint = 1'b0;
        we_iv = 1'b0; we_ilp = 1'b0; we_u = 1'b0; we_duty = 1'b0;
        n_dlp = ZERO; n_clp = ZERO; n_pint = ZERO; n_plp = ZERO; n_cpl = ZERO; n_icmd = ZERO;
        n_iint = ZERO; n_ilp = ZERO; n_u = ZERO; n_duty = ZERO; n_pflag = 2'sd0; n_uflag = 2'sd0;
        we_tp = 1'b0; we_tc = 1'b0; we_tv = 1'b0; we_ts = 1'b0; we_te = 1'b0; we_thp = 1'b0; we_td = 1'b0;
        we_ra = 1'b0; we_rb = 1'b0; we_ys = 1'b0; we_s1 = 1'b0; we_s2 = 1'b0; we_frz = 1'b0;
        n_t = ZERO; n_ra = ZERO; n_rb = ZERO; n_s1 = ZERO; n_s2 = ZERO; n_frz = 1'b0;
        x1 = ZERO; n_hp = ZERO;
        y_in = 64'd0; i_in = 64'd0;
        if (phase == PH_IDLE) begin
            if (start) begin                           // step 0: test signals, counted
                for (j = 0; j < 4; j = j + 1) begin
                    x1 = x16(adc[16*j +: 16]) + x16(tst[j]);
                    if (ovf(x1, 16)) cinc[C_TST*4 +: 4] = cinc[C_TST*4 +: 4] + 4'd1;
                    n_t = sat(x1, 16);
                    y_in[16*j +: 16] = n_t[15:0];
                    x1 = x16(adc[16*(j+4) +: 16]) + x16(tst[j+4]);
                    if (ovf(x1, 16)) cinc[C_TST*4 +: 4] = cinc[C_TST*4 +: 4] + 4'd1;
                    n_t = sat(x1, 16);
                    i_in[16*j +: 16] = n_t[15:0];
                end
                n_t = ZERO;
            end
        end else if (phase == PH_A) begin               // steps 1-5 for channel ch
            case (k)
            5'd0: begin   // align the low-pass states, pre-adder
                we_ra = 1'b1; n_ra = rsh(dlp, 7);
                we_rb = 1'b1; n_rb = rsh(clp, 7);
                we_ys = 1'b1;
            end
            5'd1: begin   // derivative low-pass difference -> alpha_d
                x1 = (r_ys <<< 9) - (r_a <<< 1);
                if (ovf(x1, 27)) cinc[C_PDIFF*4 +: 4] = 4'd1;
                mul_go = 1'b1; mul_a = sat(x1, 27); mul_c = pb + 5'd3;
            end
            5'd2: begin   // coupling low-pass difference -> alpha
                x1 = (r_ys <<< 9) - (r_b <<< 1);
                if (ovf(x1, 27)) cinc[C_PDIFF*4 +: 4] = 4'd1;
                mul_go = 1'b1; mul_a = sat(x1, 27); mul_c = cb + 5'd2;
            end
            5'd3: begin   // P
                mul_go = 1'b1; mul_a = yc; mul_c = pb;
            end
            5'd4: begin   // I increment (pre-adder); d_lp + product
                mul_go = 1'b1; mul_a = r_ys; mul_c = pb + 5'd1;
                we_s1 = 1'b1; n_s1 = dlp + mres;
            end
            5'd5: begin   // d_lp saturated; cpl_lp + product
                if (ovf(r_s1, 48)) cinc[C_STATE*4 +: 4] = 4'd1;
                we_dlp = 1'b1; n_dlp = sat(r_s1, 48);
                we_s2 = 1'b1; n_s2 = clp + mres;
            end
            5'd6: begin   // cpl_lp saturated; p; align d_lp
                if (ovf(r_s2, 48)) cinc[C_STATE*4 +: 4] = 4'd1;
                we_clp = 1'b1; n_clp = sat(r_s2, 48);
                we_tp = 1'b1; n_t = mres;
                we_ra = 1'b1; n_ra = rsh(dlp, 7);
            end
            5'd7: begin   // inc: integrator sum, anti-windup decision; D operand -> kdw; align cpl_lp
                we_s1 = 1'b1; n_s1 = pint + mres;
                we_frz = 1'b1;
                n_frz = ((s_pflag[ch] > 2'sd0) && (mres < ZERO)) || ((s_pflag[ch] < 2'sd0) && (mres > ZERO));
                x1 = (yc <<< 9) - r_a;
                if (ovf(x1, 27)) cinc[C_DOP*4 +: 4] = 4'd1;
                mul_go = 1'b1; mul_a = sat(x1, 27); mul_c = pb + 5'd2;
                we_rb = 1'b1; n_rb = rsh(clp, 7);
            end
            5'd8: begin   // integrator clamped (or frozen); coupling high-pass (before lp's saturation), lp -> ckp
                if (r_frz) cinc[C_PAW*4 +: 4] = 4'd1;
                else begin
                    if (clampdir(r_s1, lim_pint, nlim_pint) != 2'sd0) cinc[C_PINT*4 +: 4] = 4'd1;
                    we_pint = 1'b1; n_pint = clampv(r_s1, lim_pint, nlim_pint);
                end
                x1 = (yc <<< 9) - r_b;
                cinc[C_DOP*4 +: 4] = {3'd0, ovf(x1, 27)} + {3'd0, ovf(r_b, 27)};
                we_thp = 1'b1; n_hp = sat(x1, 27);
                mul_go = 1'b1; mul_a = sat(r_b, 27); mul_c = cb;
            end
            5'd9: begin   // hp -> ckdw; align pos_int
                mul_go = 1'b1; mul_a = t_hp; mul_c = cb + 5'd1;
                we_ra = 1'b1; n_ra = rsh(pint, 16);
            end
            5'd10: begin  // d; p + integrator
                we_td = 1'b1; n_t = mres;
                we_s1 = 1'b1; n_s1 = t_p + r_a;
            end
            5'd11: begin  // coupling P product; + d; align pos_lp
                we_tc = 1'b1; n_t = mres;
                we_s1 = 1'b1; n_s1 = r_s1 + t_d;
                we_rb = 1'b1; n_rb = rsh(plp, 16);
            end
            5'd12: begin  // coupling output; PID sum saturated
                we_cpl = 1'b1; n_cpl = t_c + mres;
                if (ovf(r_s1, 26)) cinc[C_PSUM*4 +: 4] = 4'd1;
                we_tv = 1'b1; n_t = sat(r_s1, 26);
            end
            5'd13: begin  // v + v_prev
                we_s2 = 1'b1; n_s2 = t_v + x26(s_pvprev[ch]);
                we_pv = 1'b1;
            end
            5'd14: begin  // output low-pass difference -> alpha_lp
                x1 = r_s2 - (r_b <<< 1);
                if (ovf(x1, 27)) cinc[C_PLP*4 +: 4] = 4'd1;
                mul_go = 1'b1; mul_a = sat(x1, 27); mul_c = pb + 5'd4;
            end
            5'd17: begin  // pos_lp + product
                we_s1 = 1'b1; n_s1 = plp + mres;
            end
            5'd18: begin  // pos_lp saturated; y_prev = y
                if (ovf(r_s1, 48)) cinc[C_STATE*4 +: 4] = 4'd1;
                we_plp = 1'b1; n_plp = sat(r_s1, 48);
                we_yprev = 1'b1;
            end
            default: ;
            endcase
        end else if (phase == PH_B) begin               // steps 6-9 for channel ch
            case (k)
            5'd0: begin   // align pos_lp
                we_ra = 1'b1; n_ra = rsh(plp, 16);
            end
            5'd1: begin   // + coupling of the other bearing
                we_s1 = 1'b1; n_s1 = r_a + cpl_r[ch ^ 2'd2];
            end
            5'd2: begin   // saturated
                if (ovf(r_s1, 27)) cinc[C_CMDSUM*4 +: 4] = 4'd1;
                we_ts = 1'b1; n_t = sat(r_s1, 27);
            end
            5'd3: begin   // -s
                we_s1 = 1'b1; n_s1 = -t_s;
            end
            5'd4: begin   // I* = clamp(-s), flag for next tick's anti-windup
                if (clampdir(r_s1, lim_icmd, nlim_icmd) != 2'sd0) cinc[C_ICMD*4 +: 4] = 4'd1;
                we_icmd = 1'b1; n_icmd = clampv(r_s1, lim_icmd, nlim_icmd); n_pflag = clampdir(r_s1, lim_icmd, nlim_icmd);
            end
            5'd5: begin   // current error
                we_s1 = 1'b1; n_s1 = x26(s_icmd[ch]) - (x16(ic_r[ch]) <<< 8);
            end
            5'd6: begin   // saturated
                if (ovf(r_s1, 27)) cinc[C_ERR*4 +: 4] = 4'd1;
                we_te = 1'b1; n_t = sat(r_s1, 27);
            end
            5'd7: begin   // P; pre-adder e + e_prev
                mul_go = 1'b1; mul_a = t_e; mul_c = ib;
                we_s1 = 1'b1; n_s1 = t_e + x26(s_eprev[ch]);
            end
            5'd8: begin   // I increment
                mul_go = 1'b1; mul_a = r_s1; mul_c = ib + 5'd1;
                we_ev = 1'b1;
            end
            5'd10: begin  // p
                we_tp = 1'b1; n_t = mres;
            end
            5'd11: begin  // inc: integrator sum, anti-windup decision
                we_s1 = 1'b1; n_s1 = iint + mres;
                we_frz = 1'b1;
                n_frz = ((s_uflag[ch] > 2'sd0) && (mres > ZERO)) || ((s_uflag[ch] < 2'sd0) && (mres < ZERO));
            end
            5'd12: begin  // integrator clamped (or frozen)
                if (r_frz) cinc[C_IAW*4 +: 4] = 4'd1;
                else begin
                    if (clampdir(r_s1, lim_cint, nlim_cint) != 2'sd0) cinc[C_IINT*4 +: 4] = 4'd1;
                    we_iint = 1'b1; n_iint = clampv(r_s1, lim_cint, nlim_cint);
                end
            end
            5'd13: begin  // align cur_int
                we_ra = 1'b1; n_ra = rsh(iint, 16);
            end
            5'd14: begin  // PI sum
                we_s1 = 1'b1; n_s1 = t_p + r_a;
            end
            5'd15: begin  // saturated; align cur_lp
                if (ovf(r_s1, 26)) cinc[C_ISUM*4 +: 4] = 4'd1;
                we_tv = 1'b1; n_t = sat(r_s1, 26);
                we_rb = 1'b1; n_rb = rsh(ilp, 16);
            end
            5'd16: begin  // v + v_prev, or the bypass
                we_s2 = 1'b1; n_s2 = t_v + x26(s_ivprev[ch]);
                if (!lp_on) begin
                    we_ilp = 1'b1; n_ilp = t_v <<< 16;
                end
                we_iv = 1'b1;
            end
            5'd17: begin  // output low-pass difference -> alpha
                if (lp_on) begin
                    x1 = r_s2 - (r_b <<< 1);
                    if (ovf(x1, 27)) cinc[C_ILP*4 +: 4] = 4'd1;
                    mul_go = 1'b1; mul_a = sat(x1, 27); mul_c = ib + 5'd2;
                end
            end
            5'd20: begin  // cur_lp + product
                we_s1 = 1'b1; n_s1 = ilp + mres;
            end
            5'd21: begin  // cur_lp saturated
                if (lp_on) begin
                    if (ovf(r_s1, 48)) cinc[C_STATE*4 +: 4] = 4'd1;
                    we_ilp = 1'b1; n_ilp = sat(r_s1, 48);
                end
            end
            5'd22: begin  // u
                we_ra = 1'b1; n_ra = lp_on ? rsh(ilp, 16) : t_v;
            end
            5'd23: begin  // set voltage, clamp flag
                if (clampdir(r_a, lim_umax, nlim_umax) != 2'sd0) cinc[C_UCL*4 +: 4] = 4'd1;
                we_u = 1'b1; n_u = clampv(r_a, lim_umax, nlim_umax); n_uflag = clampdir(r_a, lim_umax, nlim_umax);
            end
            5'd24: begin  // align u_set
                we_ra = 1'b1; n_ra = rsh(x27(s_u[ch]), 10);
            end
            5'd25: begin  // duty
                if (clampdir(r_a, lim_duty, nlim_duty) != 2'sd0) cinc[C_DUTY*4 +: 4] = 4'd1;
                we_duty = 1'b1; n_duty = clampv(r_a, lim_duty, nlim_duty);
            end
            default: ;
            endcase
        end
    end

    // the ALU is W bits wide; only the low bits of these reach a register (Verilator idiom)
    wire _unused = &{1'b0, da[7:6], mul_a[W-1:27], n_dlp[W-1:48], n_clp[W-1:48], n_pint[W-1:48],
                     n_plp[W-1:48], n_icmd[W-1:26], n_iint[W-1:48], n_ilp[W-1:48], n_u[W-1:27],
                     n_duty[W-1:16]};

    // ---------------------------------------------------------------- sequential
    wire host_ok = host_we && !busy && !start;
    integer q;
    always @(posedge clk) begin
        if (rst) begin
            phase <= PH_IDLE; ch <= 2'd0; k <= 5'd0; done <= 1'b0; cinc_r <= {NCNT*4{1'b0}};
            lpen <= 2'b00;
            ma <= 27'sd0; mb <= 18'sd0; mf0 <= 6'd0; mf1 <= 6'd0; prod <= 45'sd0; mres <= ZERO;
            t_p <= ZERO; t_c <= ZERO; t_v <= ZERO; t_s <= ZERO; t_e <= ZERO; t_hp <= ZERO; t_d <= ZERO;
            r_a <= ZERO; r_b <= ZERO; r_ys <= ZERO; r_s1 <= ZERO; r_s2 <= ZERO; r_frz <= 1'b0;
            for (q = 0; q < 22; q = q + 1) begin coef_m[q] <= 18'sd0; coef_f[q] <= 6'd0; end
            for (q = 0; q < 7; q = q + 1) begin lim[q] <= 48'sd0; nlim[q] <= 48'sd0; end
            for (q = 0; q < 8; q = q + 1) tst[q] <= 16'sd0;
            for (q = 0; q < NCNT; q = q + 1) cnt[q] <= 32'd0;
            for (q = 0; q < 4; q = q + 1) begin
                s_yprev[q] <= 16'sd0; s_pint[q] <= 48'sd0; s_dlp[q] <= 48'sd0; s_pvprev[q] <= 26'sd0;
                s_plp[q] <= 48'sd0; s_clp[q] <= 48'sd0; s_pflag[q] <= 2'sd0; s_eprev[q] <= 26'sd0;
                s_iint[q] <= 48'sd0; s_ivprev[q] <= 26'sd0; s_ilp[q] <= 48'sd0; s_uflag[q] <= 2'sd0;
                s_icmd[q] <= 26'sd0; s_u[q] <= 27'sd0; s_duty[q] <= 16'sd0;
                y_r[q] <= 16'sd0; ic_r[q] <= 16'sd0; cpl_r[q] <= ZERO;
            end
        end else begin
            // multiplier pipeline
            if (mul_go) begin
                ma <= mul_a[26:0]; mb <= coef_m[mul_c]; mf0 <= coef_f[mul_c];
            end
            prod <= ma_x * mb_x;
            mf1 <= mf0;
            mres <= prod_rnd;
            // counters
            cinc_r <= cinc;
            for (q = 0; q < NCNT; q = q + 1) cnt[q] <= cnt[q] + {28'd0, cinc_r[q*4 +: 4]};
            // sequencer
            case (phase)
            PH_IDLE: if (start) begin
                for (q = 0; q < 4; q = q + 1) begin
                    y_r[q]  <= y_in[16*q +: 16];
                    ic_r[q] <= i_in[16*q +: 16];
                end
                phase <= PH_A; ch <= 2'd0; k <= 5'd0; done <= 1'b0;
            end
            PH_A: if (k == KA_LAST) begin
                k <= 5'd0; ch <= ch + 2'd1;
                if (ch == 2'd3) phase <= PH_B;
            end else k <= k + 5'd1;
            PH_B: if (k == KB_LAST) begin
                k <= 5'd0; ch <= ch + 2'd1;
                if (ch == 2'd3) phase <= PH_END;
            end else k <= k + 5'd1;
            default: begin           // PH_END: the last step's counter increments are added
                phase <= PH_IDLE; done <= 1'b1;
            end
            endcase
            // working registers
            if (we_tp) t_p <= n_t;
            if (we_tc) t_c <= n_t;
            if (we_tv) t_v <= n_t;
            if (we_ts) t_s <= n_t;
            if (we_te) t_e <= n_t;
            if (we_thp) t_hp <= n_hp;
            if (we_td) t_d <= n_t;
            if (we_ra) r_a <= n_ra;
            if (we_rb) r_b <= n_rb;
            if (we_ys) r_ys <= yc + ypc;
            if (we_s1) r_s1 <= n_s1;
            if (we_s2) r_s2 <= n_s2;
            if (we_frz) r_frz <= n_frz;
            // state of channel ch
            if (we_dlp)   s_dlp[ch] <= n_dlp[47:0];
            if (we_clp)   s_clp[ch] <= n_clp[47:0];
            if (we_pint)  s_pint[ch] <= n_pint[47:0];
            if (we_plp)   s_plp[ch] <= n_plp[47:0];
            if (we_pv)    s_pvprev[ch] <= t_v[25:0];
            if (we_yprev) s_yprev[ch] <= y_r[ch];
            if (we_cpl)   cpl_r[ch] <= n_cpl;
            if (we_icmd)  begin s_icmd[ch] <= n_icmd[25:0]; s_pflag[ch] <= n_pflag; end
            if (we_ev)    s_eprev[ch] <= t_e[25:0];
            if (we_iint)  s_iint[ch] <= n_iint[47:0];
            if (we_iv)    s_ivprev[ch] <= t_v[25:0];
            if (we_ilp)   s_ilp[ch] <= n_ilp[47:0];
            if (we_u)     begin s_u[ch] <= n_u[26:0]; s_uflag[ch] <= n_uflag; end
            if (we_duty)  s_duty[ch] <= n_duty[15:0];
            // host writes (idle only)
            if (host_ok) begin
                if (host_addr[7:6] == 2'b00) begin
                    case (dk)
                        DK_M:    coef_m[di] <= host_wdata[17:0];
                        DK_F:    coef_f[di] <= host_wdata[5:0];
                        DK_LPEN: lpen[di[0]] <= host_wdata[0];
                        DK_LIM:  begin lim[di[2:0]] <= host_wdata; nlim[di[2:0]] <= -host_wdata; end
                        DK_TST:  tst[di[2:0]] <= host_wdata[15:0];
                        default: ;
                    endcase
                end else if (host_addr[7:6] == 2'b01) begin
                    case (hw)
                        4'd0:  s_yprev[hch]  <= host_wdata[15:0];
                        4'd1:  s_pint[hch]   <= host_wdata;
                        4'd2:  s_dlp[hch]    <= host_wdata;
                        4'd3:  s_pvprev[hch] <= host_wdata[25:0];
                        4'd4:  s_plp[hch]    <= host_wdata;
                        4'd5:  s_clp[hch]    <= host_wdata;
                        4'd6:  s_pflag[hch]  <= host_wdata[1:0];
                        4'd7:  s_eprev[hch]  <= host_wdata[25:0];
                        4'd8:  s_iint[hch]   <= host_wdata;
                        4'd9:  s_ivprev[hch] <= host_wdata[25:0];
                        4'd10: s_ilp[hch]    <= host_wdata;
                        4'd11: s_uflag[hch]  <= host_wdata[1:0];
                        4'd12: s_icmd[hch]   <= host_wdata[25:0];
                        4'd13: s_u[hch]      <= host_wdata[26:0];
                        4'd14: s_duty[hch]   <= host_wdata[15:0];
                        default: ;
                    endcase
                end else if (host_addr[7:5] == 3'b100 && host_addr[4:0] < NCNT5) begin
                    cnt[host_addr[4:0]] <= host_wdata[31:0];
                end
            end
        end
    end
endmodule

`default_nettype wire
