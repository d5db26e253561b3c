/* The motor-controller line protocol (docs/rig-protocol.md): the firmware's logic, no hardware.
 *
 * Plain C99, no heap, no stdio: the Arduino sketch (motor_controller.ino) and the host harness
 * (firmware/host/harness.c, run by tests/servo/test_rig_protocol_vectors.py against the same
 * vectors as the Python emulator servo/rigs/emulator.py) compile this same file.
 *
 * The hardware is reached only through struct proto_hw: set the three velocity set-points,
 * read the encoders, read the status flags (limit switches, motor fault). Time is milliseconds
 * from any monotonic clock (Arduino millis(); wrap-around is handled by unsigned differences).
 */
#ifndef LUMENSEG_PROTOCOL_H
#define LUMENSEG_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define PROTO_SEQ_MOD 65536UL
#define PROTO_LINE_MAX 128        /* longer request lines are answered E 0 CKSUM */
#define PROTO_REPLY_MAX 96        /* the longest reply (A with three encoders) fits */
#define PROTO_WATCHDOG_MIN_MS 50

/* status flags of A replies (hex), as servo/rigs/protocol.py */
#define PROTO_FLAG_WATCHDOG 0x1u
#define PROTO_FLAG_STAGE_MIN 0x2u
#define PROTO_FLAG_STAGE_MAX 0x4u
#define PROTO_FLAG_MOTOR_FAULT 0x8u

/* The hardware behind the protocol. ctx is passed back to every call. */
struct proto_hw {
    void *ctx;
    /* new set-points [rev/s, rev/s, mm/s], already clipped to the limits */
    void (*set_velocity)(void *ctx, const double qdot[3]);
    /* encoders [rev, rev, mm] at the motor shafts and the stage */
    void (*read_encoders)(void *ctx, double q[3]);
    /* PROTO_FLAG_STAGE_MIN | PROTO_FLAG_STAGE_MAX | PROTO_FLAG_MOTOR_FAULT as they are now */
    unsigned (*hw_flags)(void *ctx);
};

struct proto_config {
    const char *name;             /* identity of P and W replies (one word) */
    const char *version;          /* one word */
    uint32_t watchdog_ms;         /* initial watchdog timeout (docs: 300) */
    double qdot_max[3];           /* velocity limits [rev/s, rev/s, mm/s] (docs: 0.5, 0.5, 5) */
};

struct proto_state {
    struct proto_config cfg;
    struct proto_hw hw;
    uint32_t watchdog_ms;
    uint32_t t_last_cmd;          /* ms of the last accepted V or S */
    int32_t last_seq;             /* last accepted V/S sequence number, -1: none yet */
    double qdot[3];               /* the set-points in force */
    unsigned flags;               /* PROTO_FLAG_WATCHDOG (the hardware flags are read live) */
    char line[PROTO_LINE_MAX];
    size_t len;
    int overflow;                 /* the current line was too long: answered CKSUM at its end */
};

void proto_init(struct proto_state *st, const struct proto_config *cfg, const struct proto_hw *hw,
                uint32_t now_ms);

/* The watchdog: call often (every loop pass). Stops the motors and raises the WATCHDOG flag
 * when set-points are non-zero and no V or S was accepted for watchdog_ms. */
void proto_poll(struct proto_state *st, uint32_t now_ms);

/* Feed one received byte. When it ends a non-blank line ('\n'), the reply is written to out
 * (NUL-terminated, ending in '\n') and its length returned; else 0. out holds PROTO_REPLY_MAX. */
size_t proto_rx_byte(struct proto_state *st, char c, uint32_t now_ms, char *out);

/* One request line (without '\n') -> its reply in out (PROTO_REPLY_MAX); returns the length. */
size_t proto_handle_line(struct proto_state *st, const char *line, size_t len, uint32_t now_ms,
                         char *out);

/* "%.5f" of x without stdio (AVR printf has no floats); out holds 24 chars. Returns the length. */
size_t proto_format_fixed5(double x, char *out);

/* XOR of the bytes of s[0..n) (the protocol checksum). */
unsigned proto_checksum(const char *s, size_t n);

#ifdef __cplusplus
}
#endif

#endif
