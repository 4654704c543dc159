/* The HIL port: frames, transports (shared-memory rings, UDP), the twin's side (one call per
 * 40 kHz tick, from the simulator's compiled kernel) and the controller's side (a serve loop
 * that calls a compiled controller step per sample). Protocol: twin/hil/PROTOCOL.md.
 *
 * Everything here is plain C99 + POSIX; all multi-byte fields are little-endian (the build
 * refuses a big-endian host). Frames are fixed-size per type and are checked (size, magic,
 * version, type, CRC32C, session nonce, sender) before any field is used; nothing in a frame
 * is used as a path, a size to allocate or an address.
 */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sched.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/random.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#if !defined(__BYTE_ORDER__) || __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "the HIL port assumes a little-endian host"
#endif

/* ------------------------------------------------------------------ protocol constants */
#define HIL_MAGIC 0x48424D41u /* bytes 'A' 'M' 'B' 'H' */
#define HIL_VERSION 1
#define T_HELLO 0x01
#define T_SAMPLE 0x02
#define T_REGS 0x03
#define T_STOP 0x04
#define T_PING 0x05
#define T_PONG 0x85
#define T_HELLO_ACK 0x81
#define T_DUTY 0x82
#define T_BYE 0x84
#define MAXREG 128
#define NCNT_DELTA 20
#define NCNT_BYE 32
#define REGS_PER_FRAME 8

#define HDR 24
#define SZ_HELLO (HDR + 8 + 8 * MAXREG + 4)              /* 1060 */
#define SZ_HELLO_ACK (HDR + 24 + 4)                      /* 52 */
#define SZ_SAMPLE (HDR + 16 + 8 + 4)                     /* 52 */
#define SZ_REGS (HDR + 8 + 4 * REGS_PER_FRAME + 8 * REGS_PER_FRAME + 4) /* 132 */
#define SZ_STOP (HDR + 4 + 4)                            /* 32 */
#define SZ_DUTY (HDR + 8 + 8 + 4 + 4 + NCNT_DELTA + 4)   /* 72 */
#define SZ_BYE (HDR + 8 + 8 * NCNT_BYE + 4)              /* 292 */
#define SZ_PING (HDR + 8 + 4)                            /* 36 */
#define MAXFRAME SZ_HELLO

/* SAMPLE status bits (twin -> controller) */
#define S_RESET 1u    /* hold the controller in reset this tick (amplifier tripped / fault) */
#define S_TRIPPED 2u  /* the watchdog has tripped the amplifier; a re-arm request clears it */
/* DUTY status bits (controller -> twin) */
#define C_REARM 1u    /* request to re-arm the tripped amplifier */
#define C_FAULT 2u    /* the controller reports an internal fault */
/* HELLO_ACK status */
#define A_OK 0
#define A_VERSION 1
#define A_NREG 2
#define A_REGS 3
#define A_BUSY 4

/* ------------------------------------------------------------------ CRC32C (Castagnoli) */
static uint32_t crc_table[256];
static int crc_ready = 0;

static void crc_init(void) {
    for (uint32_t i = 0; i < 256; ++i) {
        uint32_t c = i;
        for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
        crc_table[i] = c;
    }
    crc_ready = 1;
}

static uint32_t crc_soft(const uint8_t *p, int64_t n) {
    if (!crc_ready) crc_init();
    uint32_t c = 0xFFFFFFFFu;
    for (int64_t i = 0; i < n; ++i) c = crc_table[(c ^ p[i]) & 0xFF] ^ (c >> 8);
    return c ^ 0xFFFFFFFFu;
}

#if defined(__x86_64__)
/* the SSE4.2 crc32 instruction computes the same CRC32C, 8 bytes per instruction */
__attribute__((target("sse4.2"))) static uint32_t crc_hw(const uint8_t *p, int64_t n) {
    uint64_t c = 0xFFFFFFFFu;
    int64_t i = 0;
    for (; i + 8 <= n; i += 8) {
        uint64_t v;
        memcpy(&v, p + i, 8);
        c = __builtin_ia32_crc32di(c, v);
    }
    uint32_t c32 = (uint32_t)c;
    for (; i < n; ++i) c32 = __builtin_ia32_crc32qi(c32, p[i]);
    return c32 ^ 0xFFFFFFFFu;
}
#endif

static int crc_mode = -1; /* -1 undecided, 0 table, 1 SSE4.2 */

uint32_t hil_crc32c(const uint8_t *p, int64_t n) {
#if defined(__x86_64__)
    if (crc_mode < 0) crc_mode = __builtin_cpu_supports("sse4.2") ? 1 : 0;
    if (crc_mode == 1) return crc_hw(p, n);
#endif
    return crc_soft(p, n);
}

/* the table version alone (tests compare both) */
uint32_t hil_crc32c_table(const uint8_t *p, int64_t n) { return crc_soft(p, n); }

/* ------------------------------------------------------------------ little-endian field access */
static inline void put16(uint8_t *b, int o, uint16_t v) { memcpy(b + o, &v, 2); }
static inline void put32(uint8_t *b, int o, uint32_t v) { memcpy(b + o, &v, 4); }
static inline void put64(uint8_t *b, int o, uint64_t v) { memcpy(b + o, &v, 8); }
static inline uint16_t get16(const uint8_t *b, int o) { uint16_t v; memcpy(&v, b + o, 2); return v; }
static inline uint32_t get32(const uint8_t *b, int o) { uint32_t v; memcpy(&v, b + o, 4); return v; }
static inline uint64_t get64(const uint8_t *b, int o) { uint64_t v; memcpy(&v, b + o, 8); return v; }

static int frame_size(int type) {
    switch (type) {
    case T_HELLO: return SZ_HELLO;
    case T_SAMPLE: return SZ_SAMPLE;
    case T_REGS: return SZ_REGS;
    case T_STOP: return SZ_STOP;
    case T_HELLO_ACK: return SZ_HELLO_ACK;
    case T_DUTY: return SZ_DUTY;
    case T_BYE: return SZ_BYE;
    case T_PING: case T_PONG: return SZ_PING;
    default: return 0;
    }
}

static void hdr(uint8_t *b, int type, uint32_t nonce, uint64_t tick) {
    memset(b, 0, frame_size(type));
    put32(b, 0, HIL_MAGIC);
    b[4] = HIL_VERSION;
    b[5] = (uint8_t)type;
    put16(b, 6, 0);
    put32(b, 8, nonce);
    put16(b, 12, (uint16_t)frame_size(type));
    put64(b, 16, tick);
}

static void seal(uint8_t *b) {
    int n = frame_size(b[5]);
    put32(b, n - 4, hil_crc32c(b, n - 4));
}

/* check result codes */
#define V_OK 0
#define V_BAD 1     /* malformed: size, magic, version, type */
#define V_CRC 2
#define V_SESSION 3
#define V_VERSION 4 /* well-formed header of another protocol version */

/* Validate a received frame before any field is used. */
static int check_frame(const uint8_t *b, int n, uint32_t nonce, int check_nonce) {
    if (n < HDR + 4 || n > MAXFRAME) return V_BAD;
    if (get32(b, 0) != HIL_MAGIC) return V_BAD;
    if (b[4] != HIL_VERSION) return V_VERSION;
    int sz = frame_size(b[5]);
    if (sz == 0 || sz != n || get16(b, 12) != n) return V_BAD;
    if (get32(b, n - 4) != hil_crc32c(b, n - 4)) return V_CRC;
    if (check_nonce && get32(b, 8) != nonce) return V_SESSION;
    return V_OK;
}

/* ------------------------------------------------------------------ clock */
static inline int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

int64_t hil_now_ns(void) { return now_ns(); }

static inline int log2bin(int64_t v) {
    if (v <= 0) return 0;
    int b = 64 - __builtin_clzll((uint64_t)v);
    return b > 31 ? 31 : b;
}

/* ------------------------------------------------------------------ transports */
#define SHM_MAGIC 0x314D4853424D41ULL /* "AMBSHM1" */
#define SLOT 1088
#define NSLOT 64
#define SHM_HDR 256
#define RING_HDR 128

typedef struct {
    volatile uint64_t *head; /* written by the producer */
    volatile uint64_t *tail; /* written by the consumer */
    uint8_t *slots;
} ring;

typedef struct {
    int kind; /* 1 shm, 2 udp */
    /* shm */
    uint8_t *base;
    size_t len;
    ring tx, rx;
    char shm_name[128];
    int owner;
    /* udp */
    int fd, alt_fd;
    struct sockaddr_in peer;
    int peer_set;
    int64_t wrong_sender;
    int64_t tx_full;
} transport;

static size_t shm_len(void) { return SHM_HDR + 2 * (RING_HDR + (size_t)NSLOT * SLOT); }

static void ring_at(ring *r, uint8_t *base) {
    r->head = (volatile uint64_t *)base;
    r->tail = (volatile uint64_t *)(base + 64);
    r->slots = base + RING_HDR;
}

/* down = twin -> controller (ring 0), up = controller -> twin (ring 1) */
static void shm_rings(transport *t, int controller_side) {
    uint8_t *r0 = t->base + SHM_HDR, *r1 = r0 + RING_HDR + (size_t)NSLOT * SLOT;
    if (controller_side) { ring_at(&t->rx, r0); ring_at(&t->tx, r1); }
    else { ring_at(&t->tx, r0); ring_at(&t->rx, r1); }
}

static int tp_send(transport *t, const uint8_t *b, int n) {
    if (t->kind == 1) {
        uint64_t h = *t->tx.head;
        uint64_t tl = __atomic_load_n(t->tx.tail, __ATOMIC_ACQUIRE);
        if (h - tl >= NSLOT) { t->tx_full++; return 0; }
        uint8_t *s = t->tx.slots + (h % NSLOT) * SLOT;
        put32(s, 0, (uint32_t)n);
        memcpy(s + 4, b, n);
        __atomic_store_n(t->tx.head, h + 1, __ATOMIC_RELEASE);
        return n;
    }
    ssize_t r = sendto(t->fd, b, n, 0, (struct sockaddr *)&t->peer, sizeof t->peer);
    return r < 0 ? 0 : (int)r;
}

/* send from another socket (the fault "answer from another address") */
static int tp_send_alt(transport *t, const uint8_t *b, int n) {
    if (t->kind != 2 || t->alt_fd < 0) return tp_send(t, b, n);
    ssize_t r = sendto(t->alt_fd, b, n, 0, (struct sockaddr *)&t->peer, sizeof t->peer);
    return r < 0 ? 0 : (int)r;
}

/* Receive one frame into b (capacity MAXFRAME + 4); 0 none, -1 discarded (wrong sender or
 * oversize), else its length. accept_any: a UDP listener before its peer is known. */
static int tp_recv(transport *t, uint8_t *b, int accept_any, struct sockaddr_in *from_out) {
    if (t->kind == 1) {
        uint64_t tl = *t->rx.tail;
        uint64_t h = __atomic_load_n(t->rx.head, __ATOMIC_ACQUIRE);
        if (tl == h) return 0;
        const uint8_t *s = t->rx.slots + (tl % NSLOT) * SLOT;
        uint32_t n = get32(s, 0);
        int ok = n <= MAXFRAME;
        if (ok) memcpy(b, s + 4, n);
        __atomic_store_n(t->rx.tail, tl + 1, __ATOMIC_RELEASE);
        return ok ? (int)n : -1;
    }
    struct sockaddr_in from;
    socklen_t fl = sizeof from;
    ssize_t r = recvfrom(t->fd, b, MAXFRAME + 4, MSG_DONTWAIT, (struct sockaddr *)&from, &fl);
    if (r <= 0) return 0;
    if (from_out) *from_out = from;
    if (!accept_any && (from.sin_addr.s_addr != t->peer.sin_addr.s_addr || from.sin_port != t->peer.sin_port)) {
        t->wrong_sender++;
        return -1;
    }
    if (r > MAXFRAME) return -1;
    return (int)r;
}

static int parse_ipv4(const char *host, struct in_addr *a) { return inet_pton(AF_INET, host, a) == 1; }

static void tp_close(transport *t) {
    if (t->kind == 1 && t->base) {
        munmap(t->base, t->len);
        if (t->owner) shm_unlink(t->shm_name);
        t->base = NULL;
    }
    if (t->kind == 2) {
        if (t->fd >= 0) close(t->fd);
        if (t->alt_fd >= 0) close(t->alt_fd);
        t->fd = t->alt_fd = -1;
    }
    t->kind = 0;
}

/* ------------------------------------------------------------------ the twin's side */
typedef struct {            /* all int64: mirrored by twin/hil/port.py PortConfig */
    int64_t mode;           /* 0 lockstep, 1 soft, 2 strict */
    int64_t period_ns;      /* 25,000 */
    int64_t answer_budget_ns; /* paced: answer deadline after the sample is sent */
    int64_t lockstep_timeout_ns; /* lockstep: a tick without answer after this counts missing */
    int64_t vanish_ns;      /* no valid frame for this long: the controller is lost, the run stops */
    int64_t connect_ns;     /* the handshake's time-out */
    int64_t hold_ticks;     /* missing answers: hold the last duty this many ticks, then zero */
    int64_t trip_ticks;     /* this many missing answers in a row trip the amplifier */
    int64_t max_misses;     /* strict: stop at the (max_misses + 1)-th deadline miss */
    int64_t max_late_ticks; /* a late answer older than this (in ticks) is stale */
    int64_t late_start_ns;  /* paced: a tick that starts later than this counts as a late start */
    int64_t nreg;
    int64_t start_tick;
    int64_t angle_reg;      /* register carrying the encoder angle (sent in SAMPLE), -1 none */
    int64_t spin_yield;     /* lockstep: sched_yield every this many empty polls (0 never) */
    int64_t udp;            /* 1 UDP, 0 shm */
    int64_t port;           /* UDP: controller port */
    int64_t bind_port;      /* UDP: the twin's own port (0 ephemeral) */
    int64_t ncounter;       /* firmware counters carried as per-tick increments (<= NCNT_DELTA) */
} port_config;

#define NHIST 32
typedef struct {            /* all int64: mirrored by twin/hil/port.py STAT_FIELDS */
    int64_t ticks, on_time, late, missing, stale, duplicate, malformed, bad_crc, wrong_session,
        wrong_sender, future, deadline_misses, late_starts, overruns, longest_miss_run, watchdog_trips,
        rearms, holds, zeroed, reg_frames, reg_writes, regs_mismatch, tx_full, min_headroom_ns,
        max_lateness_ns, max_compute_ns, max_latency_ns, sum_latency_ns, n_latency, stop_reason,
        stop_tick, first_trip_tick, ctrl_status_faults, tripped_ticks;
    int64_t age[8];               /* applied answers by their age in ticks (0: on time) */
    int64_t h_lateness[NHIST];    /* log2 bins (ns) of the tick's start lateness (paced) */
    int64_t h_compute[NHIST];     /* log2 bins (ns) of the twin's compute between two calls */
    int64_t h_latency[NHIST];     /* log2 bins (ns) of sample sent -> answer received */
} port_stats;

/* per-tick trace flags */
#define TR_ON_TIME 1
#define TR_LATE 2
#define TR_HELD 4
#define TR_ZEROED 8
#define TR_TRIPPED 16
#define TR_LATE_START 32
#define TR_DEADLINE_MISS 64

/* stop reasons */
#define STOP_NONE 0
#define STOP_MISSES 1
#define STOP_LOST 2
#define STOP_BYE 3

typedef struct {
    port_config c;
    port_stats s;
    transport t;
    uint32_t nonce;
    int64_t tick;
    int64_t t0, last_return, last_valid_rx;
    int64_t silent_ns;      /* time spent waiting since the last valid frame (the twin's own pauses excluded) */
    int64_t shadow[MAXREG];
    uint32_t regs_crc;
    int64_t last_applied;
    int64_t miss_run;
    int tripped, stop;
    int16_t last_duty[4];
    int16_t *tr_flags;      /* per-tick trace for the log (hil_port_trace), index (tick - start) % tr_n */
    int32_t *tr_lat;
    int64_t tr_n;
    char err[256];
    uint8_t buf[MAXFRAME + 8];
} port;

static uint32_t regs_crc_of(const int64_t *regs, int64_t nreg, int64_t angle_reg) {
    int64_t tmp[MAXREG];
    memcpy(tmp, regs, nreg * 8);
    if (angle_reg >= 0 && angle_reg < nreg) tmp[angle_reg] = 0;
    return hil_crc32c((const uint8_t *)tmp, nreg * 8);
}

static uint32_t random_nonce(void) {
    uint32_t v = 0;
    while (v == 0)
        if (getrandom(&v, sizeof v, 0) != sizeof v) v = (uint32_t)now_ns() | 1u;
    return v;
}

static int udp_socket(const char *bind_host, int bind_port) {
    int fd = socket(AF_INET, SOCK_DGRAM, 0);
    if (fd < 0) return -1;
    struct sockaddr_in a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons((uint16_t)bind_port);
    if (!parse_ipv4(bind_host, &a.sin_addr)) { close(fd); return -2; }
    if (bind(fd, (struct sockaddr *)&a, sizeof a) < 0) { close(fd); return -3; }
    return fd;
}

void hil_port_close(int64_t h);

/* Open the twin's side and run the handshake. ``target``: the shm name, or the controller's
 * IPv4 address; ``bind_host``: the twin's own UDP address (loopback unless given). Returns the
 * handle, or 0 with the reason in ``err`` (256 bytes). */
int64_t hil_port_open(const port_config *cfg, const char *target, const char *bind_host, const int64_t *regs,
                      char *err) {
    port *p = calloc(1, sizeof(port));
    if (!p) { snprintf(err, 256, "out of memory"); return 0; }
    p->c = *cfg;
    p->t.fd = p->t.alt_fd = -1;
    p->s.min_headroom_ns = INT64_MAX;
    p->s.first_trip_tick = -1;
    p->s.stop_tick = -1;
    p->tick = cfg->start_tick;
    p->last_applied = cfg->start_tick - 1;
    if (cfg->ncounter < 0 || cfg->ncounter > NCNT_DELTA) { snprintf(err, 256, "counter count %lld outside 0..%d", (long long)cfg->ncounter, NCNT_DELTA); free(p); return 0; }
    if (cfg->nreg <= 0 || cfg->nreg > MAXREG) { snprintf(err, 256, "register count %lld outside 1..%d", (long long)cfg->nreg, MAXREG); free(p); return 0; }
    int64_t deadline = now_ns() + cfg->connect_ns;
    if (!cfg->udp) {
        p->t.kind = 1;
        snprintf(p->t.shm_name, sizeof p->t.shm_name, "/amb-hil-%s", target);
        int fd = -1;
        while ((fd = shm_open(p->t.shm_name, O_RDWR, 0600)) < 0 && now_ns() < deadline) usleep(2000);
        if (fd < 0) { snprintf(err, 256, "no controller is listening at shm://%s (waited %.1f s)", target, cfg->connect_ns / 1e9); free(p); return 0; }
        struct stat st;
        while (fstat(fd, &st) == 0 && (size_t)st.st_size < shm_len() && now_ns() < deadline) usleep(2000);
        p->t.len = shm_len();
        void *m = mmap(NULL, p->t.len, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
        close(fd);
        if (m == MAP_FAILED) { snprintf(err, 256, "shm://%s: mmap failed (%s)", target, strerror(errno)); free(p); return 0; }
        p->t.base = m;
        while (get64(p->t.base, 0) != SHM_MAGIC && now_ns() < deadline) usleep(1000);
        if (get64(p->t.base, 0) != SHM_MAGIC) { snprintf(err, 256, "shm://%s is not a HIL port (bad segment header)", target); tp_close(&p->t); free(p); return 0; }
        int64_t zero = 0, me = getpid();
        if (!__atomic_compare_exchange_n((int64_t *)(p->t.base + 24), &zero, me, 0, __ATOMIC_ACQ_REL, __ATOMIC_ACQUIRE)) {
            snprintf(err, 256, "shm://%s is in use by process %lld", target, (long long)zero); tp_close(&p->t); free(p); return 0;
        }
        shm_rings(&p->t, 0);
    } else {
        p->t.kind = 2;
        int fd = udp_socket(bind_host, (int)cfg->bind_port);
        if (fd < 0) { snprintf(err, 256, "cannot bind the twin's UDP socket to %s:%lld (%s)", bind_host, (long long)cfg->bind_port, fd == -2 ? "not an IPv4 address" : strerror(errno)); free(p); return 0; }
        p->t.fd = fd;
        memset(&p->t.peer, 0, sizeof p->t.peer);
        p->t.peer.sin_family = AF_INET;
        p->t.peer.sin_port = htons((uint16_t)cfg->port);
        if (!parse_ipv4(target, &p->t.peer.sin_addr)) { snprintf(err, 256, "udp://%s: not an IPv4 address", target); tp_close(&p->t); free(p); return 0; }
    }
    /* handshake */
    p->nonce = random_nonce();
    memcpy(p->shadow, regs, cfg->nreg * 8);
    p->regs_crc = regs_crc_of(regs, cfg->nreg, cfg->angle_reg);
    uint8_t hello[SZ_HELLO];
    hdr(hello, T_HELLO, p->nonce, (uint64_t)cfg->start_tick);
    put32(hello, HDR, (uint32_t)cfg->nreg);
    put32(hello, HDR + 4, p->regs_crc);
    for (int i = 0; i < cfg->nreg; ++i) put64(hello, HDR + 8 + 8 * i, (uint64_t)regs[i]);
    seal(hello);
    int64_t next_send = 0;
    for (;;) {
        int64_t now = now_ns();
        if (now > deadline) {
            snprintf(err, 256, "no answer to the handshake from %s%s within %.1f s", cfg->udp ? "udp://" : "shm://", target, cfg->connect_ns / 1e9);
            hil_port_close((int64_t)p); return 0;
        }
        if (now >= next_send) { tp_send(&p->t, hello, SZ_HELLO); next_send = now + (cfg->udp ? 100000000LL : deadline); }
        int n = tp_recv(&p->t, p->buf, 0, NULL);
        if (n <= 0) { usleep(200); continue; }
        int v = check_frame(p->buf, n, p->nonce, 1);
        if (v == V_VERSION) {
            snprintf(err, 256, "the controller speaks HIL protocol version %u, the twin speaks version %d", p->buf[4], HIL_VERSION);
            hil_port_close((int64_t)p); return 0;
        }
        if (v != V_OK || p->buf[5] != T_HELLO_ACK) continue;
        uint32_t st = get32(p->buf, HDR);
        if (st == A_OK) break;
        const char *why = st == A_VERSION ? "it speaks another protocol version"
                        : st == A_NREG ? "its register file has another size"
                        : st == A_REGS ? "its register set differs from the scenario's first set"
                        : st == A_BUSY ? "it already serves another twin" : "unknown reason";
        snprintf(err, 256, "the controller refused the handshake: %s (its registers crc %08x, the scenario's %08x, its datapath version %u)",
                 why, get32(p->buf, HDR + 4), p->regs_crc, get32(p->buf, HDR + 12));
        hil_port_close((int64_t)p); return 0;
    }
    p->last_valid_rx = now_ns();
    return (int64_t)p;
}

static void port_send_regs(port *p, const int64_t *regs) {
    int idx[REGS_PER_FRAME];
    int n = 0, sent = 0;
    for (int i = 0; i <= p->c.nreg; ++i) {
        int flush = (i == p->c.nreg);
        if (!flush && i != p->c.angle_reg && regs[i] != p->shadow[i]) {
            idx[n++] = i;
            p->shadow[i] = regs[i];
            flush = (n == REGS_PER_FRAME);
        }
        if (flush && n > 0) {
            uint8_t *b = p->buf;
            hdr(b, T_REGS, p->nonce, (uint64_t)p->tick);
            put32(b, HDR, (uint32_t)n);
            for (int j = 0; j < n; ++j) {
                put32(b, HDR + 8 + 4 * j, (uint32_t)idx[j]);
                put64(b, HDR + 8 + 4 * REGS_PER_FRAME + 8 * j, (uint64_t)regs[idx[j]]);
            }
            seal(b);
            tp_send(&p->t, b, SZ_REGS);
            p->s.reg_frames++;
            p->s.reg_writes += n;
            sent = 1;
            n = 0;
        }
    }
    if (sent) p->regs_crc = regs_crc_of(p->shadow, p->c.nreg, p->c.angle_reg);
}

static void apply_duty(port *p, const uint8_t *b, int64_t age, int64_t *duty, int64_t *counters) {
    for (int ch = 0; ch < 4; ++ch) {
        int16_t d = (int16_t)get16(b, HDR + 8 + 2 * ch);
        duty[ch] = d;
        p->last_duty[ch] = d;
    }
    for (int q = 0; q < p->c.ncounter; ++q) counters[q] += b[HDR + 24 + q];
    if (get32(b, HDR + 20) != p->regs_crc) p->s.regs_mismatch++;
    uint16_t st = get16(b, HDR + 16);
    if (st & C_FAULT) p->s.ctrl_status_faults++;
    if ((st & C_REARM) && p->tripped) { p->tripped = 0; p->s.rearms++; p->miss_run = 0; }
    p->s.age[age < 7 ? age : 7]++;
    p->last_applied = (int64_t)get64(b, 16);
}

/* One main cycle, called by the simulator's kernel in place of the firmware (twin/sim/extctrl.py).
 * Returns bit 0 while the watchdog holds the amplifier tripped, bit 1 to end the run. */
int64_t hil_port_step(int64_t h, int64_t mode, int64_t regs_p, int64_t adc_p, int64_t duty_p, int64_t cnt_p) {
    port *p = (port *)h;
    const int64_t *regs = (const int64_t *)regs_p;
    const int64_t *adc = (const int64_t *)adc_p;
    int64_t *duty = (int64_t *)duty_p, *counters = (int64_t *)cnt_p;
    int paced = p->c.mode != 0;
    int64_t k = p->tick, now = now_ns();
    if (p->last_return > 0) {
        int64_t comp = now - p->last_return;
        p->s.h_compute[log2bin(comp)]++;
        if (comp > p->s.max_compute_ns) p->s.max_compute_ns = comp;
        if (paced && comp > p->c.period_ns - p->c.answer_budget_ns) p->s.overruns++;
    }
    int late_start = 0;
    if (paced) {
        if (p->s.ticks == 0) p->t0 = now;
        int64_t target = p->t0 + (k - p->c.start_tick) * p->c.period_ns;
        if (p->s.ticks > 0) {
            int64_t headroom = target - now; /* what was left of the previous period */
            if (headroom < p->s.min_headroom_ns) p->s.min_headroom_ns = headroom;
        }
        while (now < target) now = now_ns();
        int64_t lateness = now - target;
        p->s.h_lateness[log2bin(lateness)]++;
        if (lateness > p->s.max_lateness_ns) p->s.max_lateness_ns = lateness;
        if (lateness > p->c.late_start_ns) { p->s.late_starts++; late_start = 1; }
    }
    port_send_regs(p, regs);
    uint8_t *b = p->buf;
    hdr(b, T_SAMPLE, p->nonce, (uint64_t)k);
    for (int i = 0; i < 8; ++i) {
        int64_t v = adc[i] < -32768 ? -32768 : adc[i] > 32767 ? 32767 : adc[i];
        put16(b, HDR + 2 * i, (uint16_t)(int16_t)v);
    }
    uint32_t angle = (p->c.angle_reg >= 0 && p->c.angle_reg < p->c.nreg) ? (uint32_t)regs[p->c.angle_reg] : 0;
    put32(b, HDR + 16, angle);
    put16(b, HDR + 20, (uint16_t)((mode == 1 ? S_RESET : 0) | (p->tripped ? S_TRIPPED : 0)));
    seal(b);
    int64_t t_send = now_ns();
    tp_send(&p->t, b, SZ_SAMPLE);
    int64_t deadline = t_send + (paced ? p->c.answer_budget_ns : p->c.lockstep_timeout_ns);
    int got = 0, got_late = 0;
    int64_t polls = 0, lat_ns = 0;
    for (;;) {
        int n = tp_recv(&p->t, b, 0, NULL);
        if (n != 0) {
            int64_t t_rx = now_ns();
            int v = n < 0 ? V_BAD : check_frame(b, n, p->nonce, 1);
            if (n < 0) { /* wrong sender or oversize: counted by the transport / here */
                if (p->t.kind == 1) p->s.malformed++;
            } else if (v == V_BAD || v == V_VERSION) p->s.malformed++;
            else if (v == V_CRC) p->s.bad_crc++;
            else if (v == V_SESSION) p->s.wrong_session++;
            else if (b[5] == T_BYE) { p->stop = STOP_BYE; p->last_valid_rx = t_rx; break; }
            else if (b[5] != T_DUTY) p->s.malformed++;
            else {
                p->last_valid_rx = t_rx;
                p->silent_ns = 0;
                int64_t a = (int64_t)get64(b, 16);
                if (a > k) p->s.future++;
                else if (a == k && !got && a != p->last_applied) {
                    apply_duty(p, b, 0, duty, counters);
                    got = 1;
                    int64_t lat = t_rx - t_send;
                    lat_ns = lat;
                    p->s.h_latency[log2bin(lat)]++;
                    p->s.sum_latency_ns += lat;
                    p->s.n_latency++;
                    if (lat > p->s.max_latency_ns) p->s.max_latency_ns = lat;
                } else if (a == p->last_applied || (a == k && got)) p->s.duplicate++;
                else if (a < p->last_applied) p->s.stale++;
                else if (k - a <= p->c.max_late_ticks) { apply_duty(p, b, k - a, duty, counters); got_late = 1; p->s.late++; }
                else p->s.stale++;
            }
        }
        if (got) break;
        int64_t t = now_ns();
        int64_t waited = t - (p->last_valid_rx > t_send ? p->last_valid_rx : t_send);
        if (t > deadline) { p->silent_ns += waited; break; }
        if (p->silent_ns + waited > p->c.vanish_ns) { p->stop = STOP_LOST; break; }
        if (!paced && p->c.spin_yield > 0 && n == 0 && ++polls % p->c.spin_yield == 0) sched_yield();
    }
    p->s.wrong_sender = p->t.wrong_sender;
    p->s.tx_full = p->t.tx_full;
    if (got) { p->s.on_time++; p->miss_run = 0; }
    else if (got_late) p->miss_run = 0;
    else if (!p->stop) {
        p->s.missing++;
        p->miss_run++;
        if (p->miss_run <= p->c.hold_ticks) {
            p->s.holds++;
            for (int ch = 0; ch < 4; ++ch) duty[ch] = p->last_duty[ch];
        } else {
            p->s.zeroed++;
            for (int ch = 0; ch < 4; ++ch) duty[ch] = 0;
        }
        if (p->miss_run >= p->c.trip_ticks && !p->tripped) {
            p->tripped = 1;
            p->s.watchdog_trips++;
            if (p->s.first_trip_tick < 0) p->s.first_trip_tick = k;
        }
    }
    if (p->miss_run > p->s.longest_miss_run) p->s.longest_miss_run = p->miss_run;
    if (p->tripped) p->s.tripped_ticks++;
    if (paced && (late_start || !got)) {
        p->s.deadline_misses++;
        if (p->c.mode == 2 && p->s.deadline_misses > p->c.max_misses && !p->stop) p->stop = STOP_MISSES;
    }
    if (p->tr_n > 0) {
        int64_t i = (k - p->c.start_tick) % p->tr_n;
        int fl = (got ? TR_ON_TIME : 0) | (got_late ? TR_LATE : 0) | (p->tripped ? TR_TRIPPED : 0)
               | (late_start ? TR_LATE_START : 0) | ((paced && (late_start || !got)) ? TR_DEADLINE_MISS : 0);
        if (!got && !got_late && !p->stop) fl |= (p->miss_run <= p->c.hold_ticks) ? TR_HELD : TR_ZEROED;
        p->tr_flags[i] = (int16_t)fl;
        p->tr_lat[i] = (int32_t)(lat_ns > INT32_MAX ? INT32_MAX : lat_ns);
    }
    p->s.ticks++;
    if (p->stop && p->s.stop_reason == STOP_NONE) { p->s.stop_reason = p->stop; p->s.stop_tick = k; }
    p->tick = k + 1;
    p->last_return = now_ns();
    return (p->tripped ? 1 : 0) | (p->stop ? 2 : 0);
}

void hil_port_stats(int64_t h, port_stats *out) { *out = ((port *)h)->s; }

/* Where the port writes its per-tick trace (flags, answer latency in ns); n = 0 switches it off. */
void hil_port_trace(int64_t h, int16_t *flags, int32_t *lat, int64_t n) {
    port *p = (port *)h;
    p->tr_flags = flags;
    p->tr_lat = lat;
    p->tr_n = n;
}

/* Round trips of n PING frames before the run (the controller answers PONG at once, its state
 * untouched); the times (ns) go into rtt[n]. Returns how many came back. */
int64_t hil_port_ping(int64_t h, int64_t n, int64_t *rtt, int64_t timeout_ns) {
    port *p = (port *)h;
    uint8_t *b = p->buf;
    int64_t back = 0;
    for (int64_t i = 0; i < n; ++i) {
        hdr(b, T_PING, p->nonce, (uint64_t)i);
        int64_t t0 = now_ns();
        put64(b, HDR, (uint64_t)t0);
        seal(b);
        tp_send(&p->t, b, SZ_PING);
        rtt[i] = -1;
        while (now_ns() - t0 < timeout_ns) {
            int m = tp_recv(&p->t, b, 0, NULL);
            if (m <= 0) continue;
            if (check_frame(b, m, p->nonce, 1) == V_OK && b[5] == T_PONG && get64(b, 16) == (uint64_t)i) {
                rtt[i] = now_ns() - t0;
                back++;
                break;
            }
        }
    }
    p->last_valid_rx = now_ns();
    return back;
}

/* Tell the controller the run is over and wait briefly for its goodbye (its counters). */
int64_t hil_port_stop(int64_t h, int64_t *bye_counters, int64_t wait_ns) {
    port *p = (port *)h;
    uint8_t *b = p->buf;
    hdr(b, T_STOP, p->nonce, (uint64_t)p->tick);
    seal(b);
    tp_send(&p->t, b, SZ_STOP);
    int64_t deadline = now_ns() + wait_ns;
    while (now_ns() < deadline) {
        int n = tp_recv(&p->t, b, 0, NULL);
        if (n <= 0) { if (n == 0) usleep(100); continue; }
        if (check_frame(b, n, p->nonce, 1) == V_OK && b[5] == T_BYE) {
            for (int q = 0; q < NCNT_BYE; ++q) bye_counters[q] = (int64_t)get64(b, HDR + 8 + 8 * q);
            return (int64_t)get64(b, HDR);
        }
    }
    return -1;
}

void hil_port_close(int64_t h) {
    port *p = (port *)h;
    if (!p) return;
    if (p->t.kind == 1 && p->t.base) __atomic_store_n((int64_t *)(p->t.base + 24), 0, __ATOMIC_RELEASE);
    tp_close(&p->t);
    free(p);
}

/* ------------------------------------------------------------------ the controller's side */
typedef struct {            /* all int64: mirrored by twin/hil/controller.py ServeConfig */
    int64_t udp, port;
    int64_t nreg;
    int64_t angle_reg;
    int64_t accept_ns;      /* wait this long for a twin's handshake (0: forever) */
    int64_t idle_ns;        /* after the handshake: no frame for this long ends the session */
    int64_t rearm_after;    /* request a re-arm after this many tripped samples (0: never) */
    int64_t kind;           /* what it runs, reported in the handshake (1 firmware, 2 RTL) */
    int64_t datapath_version;
    int64_t nfaults;
    int64_t spin_yield;
} serve_config;

typedef struct {
    int64_t samples, answers, reg_frames, malformed, bad_crc, wrong_session, wrong_sender, dropped,
        delayed, corrupted, duplicated, old, from_other, stopped_at, end_reason;
} serve_stats;

/* fault kinds of the reference controller (twin/hil/faults.py) */
#define F_DROP 1
#define F_DELAY 2
#define F_CORRUPT 3
#define F_DUPLICATE 4
#define F_OLD 5
#define F_STOP 6
#define F_SENDER 7

typedef int64_t (*step_fn)(int64_t, int64_t, int64_t, int64_t, int64_t, int64_t);

static volatile sig_atomic_t serve_interrupted = 0;
static void on_term(int sig) { (void)sig; serve_interrupted = 1; }

#define QMAX 256
/* Serve one twin. ``faults``: nfaults rows (kind, first tick, ticks, argument). Returns 0 after a
 * STOP, 1 if no twin connected in time, 2 if the twin went silent, 3 if interrupted, <0 on a
 * transport error (``err``). */
int64_t hil_serve(const serve_config *c, const char *name_or_host, const int64_t *regs_expected, int64_t step_addr,
                  int64_t step_h, const int64_t *faults, serve_stats *st, char *err) {
    transport t;
    memset(&t, 0, sizeof t);
    t.fd = t.alt_fd = -1;
    memset(st, 0, sizeof *st);
    st->stopped_at = -1;
    if (!c->udp) {
        t.kind = 1;
        t.owner = 1;
        snprintf(t.shm_name, sizeof t.shm_name, "/amb-hil-%s", name_or_host);
        int old = shm_open(t.shm_name, O_RDONLY, 0);
        if (old >= 0) { /* a segment of this name: refuse if its listener lives, else it is stale */
            struct stat st;
            int64_t pid = 0;
            if (fstat(old, &st) == 0 && (size_t)st.st_size >= shm_len()) {
                void *m = mmap(NULL, shm_len(), PROT_READ, MAP_SHARED, old, 0);
                if (m != MAP_FAILED) { pid = (int64_t)get64(m, 32); munmap(m, shm_len()); }
            }
            close(old);
            if (pid > 0 && pid != getpid() && kill((pid_t)pid, 0) == 0) {
                snprintf(err, 256, "shm://%s is served by process %lld", name_or_host, (long long)pid);
                return -1;
            }
            shm_unlink(t.shm_name);
        }
        int fd = shm_open(t.shm_name, O_RDWR | O_CREAT | O_EXCL, 0600);
        if (fd < 0) { snprintf(err, 256, "shm://%s: cannot create (%s)", name_or_host, strerror(errno)); return -1; }
        t.len = shm_len();
        if (ftruncate(fd, (off_t)t.len) != 0) { close(fd); snprintf(err, 256, "shm://%s: ftruncate failed", name_or_host); return -1; }
        void *m = mmap(NULL, t.len, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
        close(fd);
        if (m == MAP_FAILED) { snprintf(err, 256, "shm://%s: mmap failed", name_or_host); shm_unlink(t.shm_name); return -1; }
        t.base = m;
        memset(t.base, 0, t.len);
        put32(t.base, 8, 1);
        put32(t.base, 12, SLOT);
        put32(t.base, 16, NSLOT);
        put64(t.base, 32, (uint64_t)getpid());
        __atomic_store_n((uint64_t *)t.base, SHM_MAGIC, __ATOMIC_RELEASE);
        shm_rings(&t, 1);
    } else {
        t.kind = 2;
        t.fd = udp_socket(name_or_host, (int)c->port);
        if (t.fd < 0) { snprintf(err, 256, "udp://%s:%lld: cannot bind (%s)", name_or_host, (long long)c->port, t.fd == -2 ? "not an IPv4 address" : strerror(errno)); return -1; }
        t.alt_fd = udp_socket(name_or_host, 0);
    }
    struct sigaction on, old_term, old_int;
    memset(&on, 0, sizeof on);
    on.sa_handler = on_term;
    sigaction(SIGTERM, &on, &old_term);
    sigaction(SIGINT, &on, &old_int);
    serve_interrupted = 0;
    int64_t regs[MAXREG], counters[NCNT_BYE], before[NCNT_BYE], adc[8], duty[4];
    memcpy(regs, regs_expected, c->nreg * 8);
    memset(counters, 0, sizeof counters);
    uint32_t expect_crc = regs_crc_of(regs, c->nreg, c->angle_reg), crc = expect_crc;
    int crc_dirty = 0;
    uint8_t b[MAXFRAME + 8], ack[SZ_HELLO_ACK];
    uint8_t q[QMAX][SZ_DUTY];
    int64_t q_release[QMAX];
    int qn = 0;
    uint32_t nonce = 0;
    int64_t start = now_ns(), last_rx = 0, tripped_samples = 0, polls = 0;
    int in_session = 0, stopped_answering = 0;
    step_fn step = (step_fn)step_addr;
    int64_t rc = 0;
    for (;;) {
        if (serve_interrupted) { rc = 3; break; }
        struct sockaddr_in from;
        int n = tp_recv(&t, b, !in_session, &from);
        int64_t now = now_ns();
        if (n == 0) {
            if (!in_session && c->accept_ns > 0 && now - start > c->accept_ns) { rc = 1; break; }
            if (in_session && now - last_rx > c->idle_ns) { rc = 2; break; }
            if (c->spin_yield > 0 && ++polls % c->spin_yield == 0) sched_yield();
            continue;
        }
        if (n < 0) { st->malformed++; continue; }
        int v = check_frame(b, n, nonce, in_session);
        if (!in_session) {
            if (v == V_VERSION && n >= HDR && get32(b, 0) == HIL_MAGIC) {
                /* answer in our own version so the twin can say what is wrong */
                hdr(ack, T_HELLO_ACK, get32(b, 8), get64(b, 16));
                put32(ack, HDR, A_VERSION);
                seal(ack);
                if (t.kind == 2) { t.peer = from; }
                tp_send(&t, ack, SZ_HELLO_ACK);
                continue;
            }
            if (v != V_OK || b[5] != T_HELLO) { st->malformed++; continue; }
            nonce = get32(b, 8);
            uint32_t nreg = get32(b, HDR);
            uint32_t status = A_OK;
            int64_t hregs[MAXREG];
            for (uint32_t i = 0; i < nreg && i < MAXREG; ++i) hregs[i] = (int64_t)get64(b, HDR + 8 + 8 * i);
            if (nreg != (uint32_t)c->nreg) status = A_NREG;
            else if (regs_crc_of(hregs, nreg, c->angle_reg) != expect_crc) status = A_REGS;
            hdr(ack, T_HELLO_ACK, nonce, get64(b, 16));
            put32(ack, HDR, status);
            put32(ack, HDR + 4, expect_crc);
            put32(ack, HDR + 8, (uint32_t)c->kind);
            put32(ack, HDR + 12, (uint32_t)c->datapath_version);
            put32(ack, HDR + 16, (uint32_t)c->nreg);
            put32(ack, HDR + 20, HIL_VERSION);
            seal(ack);
            if (t.kind == 2) { t.peer = from; t.peer_set = 1; }
            tp_send(&t, ack, SZ_HELLO_ACK);
            if (status != A_OK) { nonce = 0; if (t.kind == 2) t.peer_set = 0; continue; }
            in_session = 1;
            last_rx = now;
            continue;
        }
        if (v == V_CRC) { st->bad_crc++; continue; }
        if (v == V_SESSION) { st->wrong_session++; continue; }
        if (v != V_OK) { st->malformed++; continue; }
        last_rx = now;
        int type = b[5];
        if (type == T_HELLO) { /* the twin repeats its handshake: answer again */
            tp_send(&t, ack, SZ_HELLO_ACK);
            continue;
        }
        if (type == T_REGS) {
            uint32_t cnt = get32(b, HDR);
            if (cnt > REGS_PER_FRAME) { st->malformed++; continue; }
            for (uint32_t j = 0; j < cnt; ++j) {
                uint32_t i = get32(b, HDR + 8 + 4 * j);
                if (i >= (uint32_t)c->nreg || i == 0) { st->malformed++; continue; } /* 0: the version register */
                regs[i] = (int64_t)get64(b, HDR + 8 + 4 * REGS_PER_FRAME + 8 * j);
            }
            crc_dirty = 1;
            st->reg_frames++;
            continue;
        }
        if (type == T_PING) {
            b[5] = T_PONG;
            seal(b);
            tp_send(&t, b, SZ_PING);
            continue;
        }
        if (type == T_STOP) {
            uint8_t *y = b;
            hdr(y, T_BYE, nonce, get64(b, 16));
            put64(y, HDR, (uint64_t)st->answers);
            for (int qq = 0; qq < NCNT_BYE; ++qq) put64(y, HDR + 8 + 8 * qq, (uint64_t)counters[qq]);
            seal(y);
            tp_send(&t, y, SZ_BYE);
            rc = 0;
            break;
        }
        if (type != T_SAMPLE) { st->malformed++; continue; }
        int64_t k = (int64_t)get64(b, 16);
        st->samples++;
        for (int i = 0; i < 8; ++i) adc[i] = (int16_t)get16(b, HDR + 2 * i);
        if (c->angle_reg >= 0 && c->angle_reg < c->nreg) regs[c->angle_reg] = (int64_t)get32(b, HDR + 16);
        uint16_t sst = get16(b, HDR + 20);
        int64_t mode = (sst & (S_RESET | S_TRIPPED)) ? 1 : 0;
        tripped_samples = (sst & S_TRIPPED) ? tripped_samples + 1 : 0;
        memcpy(before, counters, sizeof counters);
        duty[0] = duty[1] = duty[2] = duty[3] = 0;
        step(step_h, mode, (int64_t)regs, (int64_t)adc, (int64_t)duty, (int64_t)counters);
        if (mode == 1) duty[0] = duty[1] = duty[2] = duty[3] = 0;
        if (crc_dirty) { crc = regs_crc_of(regs, c->nreg, c->angle_reg); crc_dirty = 0; }
        uint8_t *y = q[qn < QMAX ? qn : QMAX - 1];
        hdr(y, T_DUTY, nonce, (uint64_t)k);
        put64(y, HDR, (uint64_t)k);
        for (int ch = 0; ch < 4; ++ch) {
            int64_t d = duty[ch] < -32768 ? -32768 : duty[ch] > 32767 ? 32767 : duty[ch];
            put16(y, HDR + 8 + 2 * ch, (uint16_t)(int16_t)d);
        }
        uint16_t cst = (c->rearm_after > 0 && tripped_samples >= c->rearm_after) ? C_REARM : 0;
        put16(y, HDR + 16, cst);
        put32(y, HDR + 20, crc);
        for (int qq = 0; qq < NCNT_DELTA; ++qq) {
            int64_t dd = counters[qq] - before[qq];
            y[HDR + 24 + qq] = (uint8_t)(dd < 0 ? 0 : dd > 255 ? 255 : dd);
        }
        seal(y);
        /* faults active at this tick */
        int drop = 0, dup = 0, corrupt = 0, alt = 0;
        int64_t delay = 0;
        for (int64_t f = 0; f < c->nfaults; ++f) {
            const int64_t *fr = faults + 4 * f;
            if (fr[0] == F_STOP && k >= fr[1]) { if (!stopped_answering) st->stopped_at = k; stopped_answering = 1; }
            if (k < fr[1] || k >= fr[1] + fr[2]) continue;
            switch (fr[0]) {
            case F_DROP: drop = 1; break;
            case F_DELAY: delay = fr[3]; break;
            case F_CORRUPT: corrupt = 1; break;
            case F_DUPLICATE: dup = 1; break;
            case F_OLD: put64(y, 16, (uint64_t)(k - fr[3])); seal(y); st->old++; break;
            case F_SENDER: alt = 1; break;
            }
        }
        if (stopped_answering || drop) { st->dropped += !stopped_answering; }
        else {
            if (corrupt) { y[SZ_DUTY - 1] ^= 0x5A; st->corrupted++; }
            q_release[qn < QMAX ? qn : QMAX - 1] = k + delay;
            if (delay > 0) st->delayed++;
            if (qn < QMAX) qn++;
            if (dup) st->duplicated++;
            if (alt) st->from_other++;
            /* send what is due, in order */
            int w = 0;
            for (int r = 0; r < qn; ++r) {
                if (q_release[r] <= k) {
                    if (alt && r == qn - 1) tp_send_alt(&t, q[r], SZ_DUTY);
                    else tp_send(&t, q[r], SZ_DUTY);
                    if (dup && r == qn - 1) tp_send(&t, q[r], SZ_DUTY);
                    st->answers++;
                } else {
                    if (w != r) { memcpy(q[w], q[r], SZ_DUTY); q_release[w] = q_release[r]; }
                    w++;
                }
            }
            qn = w;
        }
    }
    st->wrong_sender = t.wrong_sender;
    st->end_reason = rc;
    tp_close(&t);
    sigaction(SIGTERM, &old_term, NULL);
    sigaction(SIGINT, &old_int, NULL);
    return rc;
}

/* ------------------------------------------------------------------ pre-flight probes */
/* Busy-wait pacing alone for n periods: fills a log2 histogram of the start lateness (ns),
 * returns the number of periods started later than late_ns. */
int64_t hil_probe_pacing(int64_t n, int64_t period_ns, int64_t late_ns, int64_t *hist, int64_t *max_ns) {
    int64_t t0 = now_ns(), late = 0;
    *max_ns = 0;
    for (int64_t k = 1; k <= n; ++k) {
        int64_t target = t0 + k * period_ns, now;
        while ((now = now_ns()) < target) {}
        int64_t l = now - target;
        hist[log2bin(l)]++;
        if (l > *max_ns) *max_ns = l;
        if (l > late_ns) late++;
    }
    return late;
}
