/* Host harness: the firmware's protocol logic (../motor_controller/protocol.c) on ideal motors,
 * driven from stdin, so tests/servo/test_rig_protocol_vectors.py runs it on the same vectors as
 * the Python emulator (servo/rigs/emulator.py). Build: cc -std=c99 -I../motor_controller
 * harness.c ../motor_controller/protocol.c -lm.
 *
 * stdin, one command a line:
 *   RESET <watchdog_ms>      a fresh controller at t = 0 ms, joints at 0
 *   SEND <t_ms> <hex bytes>  run the clock to t_ms (1 ms steps: motors, then the watchdog poll),
 *                            then receive the bytes; prints REPLY <hex> per reply, then END
 * stdout starts with ID <name> <version>.
 *
 * The motors are ideal, as the emulator's: joints integrate the set-points each millisecond; the
 * stage is clamped to [0, 200] mm, its limit flags updated when it moves (ControllerEmulator).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "protocol.h"

#define STAGE_LO 0.0
#define STAGE_HI 200.0

struct ideal_motors {
    double q[3], v[3];
    unsigned limit_flags;
};

static void set_velocity(void *ctx, const double qdot[3]) {
    memcpy(((struct ideal_motors *)ctx)->v, qdot, 3 * sizeof(double));
}

static void read_encoders(void *ctx, double q[3]) {
    memcpy(q, ((struct ideal_motors *)ctx)->q, 3 * sizeof(double));
}

static unsigned hw_flags(void *ctx) { return ((struct ideal_motors *)ctx)->limit_flags; }

static void step_1ms(struct ideal_motors *m) {
    int i;
    for (i = 0; i < 3; i++) m->q[i] += m->v[i] * 0.001;
    m->limit_flags = 0;
    if (m->q[2] <= STAGE_LO + 1e-9) { m->q[2] = STAGE_LO; m->limit_flags = PROTO_FLAG_STAGE_MIN; }
    else if (m->q[2] >= STAGE_HI - 1e-9) { m->q[2] = STAGE_HI; m->limit_flags = PROTO_FLAG_STAGE_MAX; }
}

static int hexval(int c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

int main(void) {
    static char buf[65536];
    struct ideal_motors motors;
    struct proto_state st;
    struct proto_config cfg = {"lumenseg-fw", "1.0", 300, {0.5, 0.5, 5.0}};
    struct proto_hw hw;
    uint32_t now = 0;
    char out[PROTO_REPLY_MAX];

    hw.ctx = &motors;
    hw.set_velocity = set_velocity;
    hw.read_encoders = read_encoders;
    hw.hw_flags = hw_flags;
    memset(&motors, 0, sizeof(motors));
    proto_init(&st, &cfg, &hw, 0);
    printf("ID %s %s\n", cfg.name, cfg.version);
    while (fgets(buf, sizeof(buf), stdin)) {
        unsigned long a;
        char *p;
        if (sscanf(buf, "RESET %lu", &a) == 1) {
            memset(&motors, 0, sizeof(motors));
            cfg.watchdog_ms = (uint32_t)a;
            now = 0;
            proto_init(&st, &cfg, &hw, 0);
        } else if (sscanf(buf, "SEND %lu", &a) == 1) {
            if ((uint32_t)a < now) { fprintf(stderr, "time went back\n"); return 2; }
            while (now < (uint32_t)a) {
                now++;
                step_1ms(&motors);
                proto_poll(&st, now);
            }
            p = strchr(buf + 5, ' ');
            p = p ? p + 1 : buf + strlen(buf);
            while (hexval(p[0]) >= 0 && hexval(p[1]) >= 0) {
                char c = (char)(hexval(p[0]) * 16 + hexval(p[1]));
                size_t n = proto_rx_byte(&st, c, now, out), i;
                p += 2;
                if (n) {
                    printf("REPLY ");
                    for (i = 0; i < n; i++) printf("%02X", (unsigned char)out[i]);
                    printf("\n");
                }
            }
            printf("END\n");
        } else if (buf[0] != '\n') {
            fprintf(stderr, "harness: bad command %s", buf);
            return 2;
        }
        fflush(stdout);
    }
    return 0;
}
