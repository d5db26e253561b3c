/* The motor-controller protocol logic (docs/rig-protocol.md); see protocol.h. */
#include "protocol.h"

#include <math.h>
#include <string.h>

static int is_space(char c) {
    return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\v' || c == '\f';
}

unsigned proto_checksum(const char *s, size_t n) {
    unsigned c = 0;
    size_t i;
    for (i = 0; i < n; i++) c ^= (unsigned char)s[i];
    return c & 0xFFu;
}

static char hex_digit(unsigned v) { return (char)(v < 10 ? '0' + v : 'A' + (v - 10)); }

static int hex_value(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
}

static size_t put_str(char *out, size_t at, const char *s) {
    while (*s && at < PROTO_REPLY_MAX - 5) out[at++] = *s++;  /* room for "*CK\n\0" */
    return at;
}

static size_t put_uint(char *out, size_t at, uint32_t v) {
    char tmp[11];
    size_t n = 0;
    do { tmp[n++] = (char)('0' + v % 10); v /= 10; } while (v);
    while (n && at < PROTO_REPLY_MAX - 5) out[at++] = tmp[--n];
    return at;
}

static size_t put_hex(char *out, size_t at, unsigned v) {   /* "%X" */
    char tmp[8];
    size_t n = 0;
    do { tmp[n++] = hex_digit(v & 0xFu); v >>= 4; } while (v);
    while (n && at < PROTO_REPLY_MAX - 5) out[at++] = tmp[--n];
    return at;
}

size_t proto_format_fixed5(double x, char *out) {
    char tmp[24];
    size_t n = 0, len = 0;
    int k;
    double ax = fabs(x);
    uint64_t v, ip;
    if (signbit(x)) out[len++] = '-';
    if (ax > 9.0e13) ax = 9.0e13;        /* saturate: never reached by encoders or set-points */
    v = (uint64_t)floor(ax * 100000.0 + 0.5);
    ip = v / 100000u;
    do { tmp[n++] = (char)('0' + (int)(ip % 10u)); ip /= 10u; } while (ip);
    while (n) out[len++] = tmp[--n];
    out[len++] = '.';
    v %= 100000u;
    for (k = 10000; k >= 1; k /= 10) { out[len++] = (char)('0' + (int)(v / (uint64_t)k)); v %= (uint64_t)k; }
    out[len] = '\0';
    return len;
}

static size_t put_fixed5(char *out, size_t at, double x) {
    char tmp[24];
    size_t n = proto_format_fixed5(x, tmp), i;
    for (i = 0; i < n && at < PROTO_REPLY_MAX - 5; i++) out[at++] = tmp[i];
    return at;
}

static size_t finish(char *out, size_t at) {   /* append "*CK\n" */
    unsigned ck = proto_checksum(out, at);
    out[at++] = '*';
    out[at++] = hex_digit(ck >> 4);
    out[at++] = hex_digit(ck & 0xFu);
    out[at++] = '\n';
    out[at] = '\0';
    return at;
}

static size_t reply_error(char *out, uint32_t seq, const char *code) {
    size_t at = put_str(out, 0, "E ");
    at = put_uint(out, at, seq);
    at = put_str(out, at, " ");
    at = put_str(out, at, code);
    return finish(out, at);
}

static size_t reply_ack(struct proto_state *st, char *out, uint32_t seq) {
    double q[3];
    int i;
    size_t at = put_str(out, 0, "A ");
    st->hw.read_encoders(st->hw.ctx, q);
    at = put_uint(out, at, seq);
    for (i = 0; i < 3; i++) {
        at = put_str(out, at, " ");
        at = put_fixed5(out, at, q[i]);
    }
    at = put_str(out, at, " ");
    at = put_hex(out, at, st->flags | st->hw.hw_flags(st->hw.ctx));
    return finish(out, at);
}

static size_t reply_identity(struct proto_state *st, char *out, uint32_t seq) {
    size_t at = put_str(out, 0, "I ");
    at = put_uint(out, at, seq);
    at = put_str(out, at, " ");
    at = put_str(out, at, st->cfg.name);
    at = put_str(out, at, " ");
    at = put_str(out, at, st->cfg.version);
    at = put_str(out, at, " ");
    at = put_uint(out, at, st->watchdog_ms);
    return finish(out, at);
}

/* A decimal integer with an optional sign; 0 when s[0..n) is not one. Saturates. */
static int parse_int(const char *s, size_t n, long *out) {
    size_t i = 0;
    int neg = 0;
    long v = 0;
    if (i < n && (s[i] == '+' || s[i] == '-')) neg = s[i++] == '-';
    if (i == n) return 0;
    for (; i < n; i++) {
        if (s[i] < '0' || s[i] > '9') return 0;
        if (v < 100000000L) v = v * 10 + (s[i] - '0');   /* saturate well inside long */
    }
    *out = neg ? -v : v;
    return 1;
}

/* A decimal number [sign] digits [. digits] [e [sign] digits]; 0 when not one or not finite.
 * Up to 19 significant digits; m / 10^k with exact powers is correctly rounded like strtod for
 * the protocol's 5-decimal numbers. */
static int parse_number(const char *s, size_t n, double *out) {
    size_t i = 0;
    int neg = 0, digits = 0, scale = 0, e = 0, eneg = 0, edigits = 0;
    uint64_t m = 0;
    double v;
    if (i < n && (s[i] == '+' || s[i] == '-')) neg = s[i++] == '-';
    for (; i < n && s[i] >= '0' && s[i] <= '9'; i++, digits++) {
        if (m < 1000000000000000000ULL) m = m * 10u + (uint64_t)(s[i] - '0');
        else scale++;
    }
    if (i < n && s[i] == '.') {
        for (i++; i < n && s[i] >= '0' && s[i] <= '9'; i++, digits++) {
            if (m < 1000000000000000000ULL) { m = m * 10u + (uint64_t)(s[i] - '0'); scale--; }
        }
    }
    if (!digits) return 0;
    if (i < n && (s[i] == 'e' || s[i] == 'E')) {
        i++;
        if (i < n && (s[i] == '+' || s[i] == '-')) eneg = s[i++] == '-';
        for (; i < n && s[i] >= '0' && s[i] <= '9'; i++, edigits++) if (e < 10000) e = e * 10 + (s[i] - '0');
        if (!edigits) return 0;
    }
    if (i != n) return 0;
    scale += eneg ? -e : e;
    v = (double)m;
    if (m) {
        while (scale > 22) { v *= 1e22; scale -= 22; }
        while (scale < -22) { v /= 1e22; scale += 22; }
        {
            double p = 1.0;
            int k = scale < 0 ? -scale : scale;
            while (k--) p *= 10.0;          /* exact up to 1e22 */
            v = scale < 0 ? v / p : v * p;
        }
    }
    if (!isfinite(v)) return 0;
    *out = neg ? -v : v;
    return 1;
}

void proto_init(struct proto_state *st, const struct proto_config *cfg, const struct proto_hw *hw,
                uint32_t now_ms) {
    static const double zero[3] = {0.0, 0.0, 0.0};
    memset(st, 0, sizeof(*st));
    st->cfg = *cfg;
    st->hw = *hw;
    st->watchdog_ms = cfg->watchdog_ms < PROTO_WATCHDOG_MIN_MS ? PROTO_WATCHDOG_MIN_MS : cfg->watchdog_ms;
    st->t_last_cmd = now_ms;
    st->last_seq = -1;
    st->hw.set_velocity(st->hw.ctx, zero);
}

static int moving(const struct proto_state *st) {
    return st->qdot[0] != 0.0 || st->qdot[1] != 0.0 || st->qdot[2] != 0.0;
}

static void set_qdot(struct proto_state *st, const double v[3]) {
    memcpy(st->qdot, v, sizeof(st->qdot));
    st->hw.set_velocity(st->hw.ctx, st->qdot);
}

void proto_poll(struct proto_state *st, uint32_t now_ms) {
    static const double zero[3] = {0.0, 0.0, 0.0};
    if (moving(st) && (uint32_t)(now_ms - st->t_last_cmd) >= st->watchdog_ms) {
        set_qdot(st, zero);
        st->flags |= PROTO_FLAG_WATCHDOG;
    }
}

/* newer than last (mod 2^16, within half the range); any number when none was accepted yet */
static int seq_newer(uint32_t seq, int32_t last) {
    uint32_t d;
    if (last < 0) return 1;
    d = (seq - (uint32_t)last) % PROTO_SEQ_MOD;
    return d > 0 && d < PROTO_SEQ_MOD / 2;
}

#define MAX_PARTS 6  /* kept: type, seq and up to 4 fields (V has 3) */

size_t proto_handle_line(struct proto_state *st, const char *line, size_t len, uint32_t now_ms,
                         char *out) {
    static const double zero[3] = {0.0, 0.0, 0.0};
    const char *part[MAX_PARTS];
    size_t plen[MAX_PARTS];
    size_t a = 0, b = len, star, i, nparts = 0;
    long seq_l;
    uint32_t seq;
    char kind;
    int hi, lo;

    proto_poll(st, now_ms);
    for (i = 0; i < len; i++)
        if ((unsigned char)line[i] > 127) return reply_error(out, 0, "CKSUM");
    while (a < b && is_space(line[a])) a++;
    while (b > a && is_space(line[b - 1])) b--;
    for (star = b; star > a && line[star - 1] != '*'; star--) {}
    if (star == a) return reply_error(out, 0, "CKSUM");                 /* no '*' */
    star--;                                                               /* index of '*' */
    if (b - star != 3) return reply_error(out, 0, "CKSUM");
    hi = hex_value(line[star + 1]);
    lo = hex_value(line[star + 2]);
    if (hi < 0 || lo < 0 || (unsigned)(hi * 16 + lo) != proto_checksum(line + a, star - a))
        return reply_error(out, 0, "CKSUM");
    for (i = a; i < star;) {                                              /* split on whitespace */
        while (i < star && is_space(line[i])) i++;
        if (i == star) break;
        {
            const char *p0 = line + i;
            while (i < star && !is_space(line[i])) i++;
            if (nparts < MAX_PARTS) { part[nparts] = p0; plen[nparts] = (size_t)(line + i - p0); }
            nparts++;                                  /* counted beyond MAX_PARTS, not kept */
        }
    }
    if (nparts < 2 || !parse_int(part[1], plen[1], &seq_l) || seq_l < 0 || seq_l >= (long)PROTO_SEQ_MOD)
        return reply_error(out, 0, "CKSUM");
    seq = (uint32_t)seq_l;
    kind = plen[0] == 1 ? part[0][0] : '?';

    if ((kind == 'V' || kind == 'S') && !seq_newer(seq, st->last_seq))
        return reply_error(out, seq, "SEQ");
    if (kind == 'V') {
        double v[3];
        if (nparts != 5) return reply_error(out, seq, "ARGS");
        for (i = 0; i < 3; i++) {
            if (!parse_number(part[2 + i], plen[2 + i], &v[i])) return reply_error(out, seq, "ARGS");
            if (v[i] > st->cfg.qdot_max[i]) v[i] = st->cfg.qdot_max[i];
            if (v[i] < -st->cfg.qdot_max[i]) v[i] = -st->cfg.qdot_max[i];
        }
        set_qdot(st, v);
    } else if (kind == 'S') {
        set_qdot(st, zero);
    } else if (kind == 'Q') {
        return reply_ack(st, out, seq);
    } else if (kind == 'P') {
        return reply_identity(st, out, seq);
    } else if (kind == 'W') {
        long ms;
        if (nparts < 3 || !parse_int(part[2], plen[2], &ms)) return reply_error(out, seq, "ARGS");
        st->watchdog_ms = ms < PROTO_WATCHDOG_MIN_MS ? PROTO_WATCHDOG_MIN_MS : (uint32_t)ms;
        return reply_identity(st, out, seq);
    } else {
        return reply_error(out, seq, "CMD");
    }
    st->last_seq = (int32_t)seq;
    st->t_last_cmd = now_ms;
    if (kind == 'V') st->flags &= ~PROTO_FLAG_WATCHDOG;
    return reply_ack(st, out, seq);
}

size_t proto_rx_byte(struct proto_state *st, char c, uint32_t now_ms, char *out) {
    size_t i, n;
    if (c != '\n') {
        if (st->len < PROTO_LINE_MAX - 1) st->line[st->len++] = c;
        else st->overflow = 1;
        return 0;
    }
    n = st->len;
    st->len = 0;
    if (st->overflow) {
        st->overflow = 0;
        proto_poll(st, now_ms);
        return reply_error(out, 0, "CKSUM");
    }
    for (i = 0; i < n && is_space(st->line[i]); i++) {}
    if (i == n) return 0;                                                /* blank line: no reply */
    return proto_handle_line(st, st->line, n, now_ms, out);
}
