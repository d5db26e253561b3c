// Reference motor-controller firmware for the lumenseg rig (docs/rig-protocol.md, firmware/README.md).
//
// Two DC motors with quadrature encoders (the antagonistic cable pairs; velocity PID each) and one
// stepper linear stage (step/dir driver, limit switches at both ends; velocity by step rate).
// The protocol, its sequence checks and the watchdog are protocol.c, the same file the tests
// compile on the host (tests/servo/test_rig_protocol_vectors.py); this sketch is only the hardware
// behind struct proto_hw. Pins and scales below are an example: set them for your rig.
//
// Board: a 32-bit one (Arduino Due, Zero, Nano 33, Teensy 3/4): on 8-bit AVR boards `double` is a
// 32-bit float and encoder readings above ~100 rev lose the protocol's 5th decimal.

#include "protocol.h"

// ---- the rig (edit) ----------------------------------------------------------------------
const uint8_t PIN_M_PWM[2] = {5, 6};         // H-bridge PWM per DC motor
const uint8_t PIN_M_DIR[2] = {7, 8};         // H-bridge direction
const uint8_t PIN_M_FAULT[2] = {9, 10};      // driver fault outputs (active low), or 255: none
const uint8_t PIN_ENC_A[2] = {2, 3};         // encoder channel A (interrupt pins)
const uint8_t PIN_ENC_B[2] = {4, 11};        // encoder channel B
const uint8_t PIN_STEP = 12, PIN_STAGE_DIR = 13;
const uint8_t PIN_LIMIT_MIN = A0, PIN_LIMIT_MAX = A1;   // stage limit switches (active low)
const double COUNTS_PER_REV = 4.0 * 12.0 * 30.0;        // quadrature x CPR x gear ratio
const double STEPS_PER_MM = 400.0;                      // microsteps per mm of stage travel
const double KP = 200.0, KI = 2000.0, KD = 0.0;         // velocity PID (PWM per rev/s)
const uint32_t CONTROL_PERIOD_US = 1000;                // PID rate: 1 kHz
const long BAUD = 115200;                               // docs/rig-protocol.md: 8N1

static const struct proto_config CONFIG = {"lumenseg-fw", "1.0", 300, {0.5, 0.5, 5.0}};

// ---- hardware state ------------------------------------------------------------------------
static volatile long enc_count[2] = {0, 0};
static double set_v[3] = {0.0, 0.0, 0.0};     // [rev/s, rev/s, mm/s] from the protocol
static double pid_i[2] = {0.0, 0.0}, pid_prev_e[2] = {0.0, 0.0};
static long prev_count[2] = {0, 0};
static long stage_steps = 0;
static uint32_t t_control = 0, t_step = 0;

static void enc_isr0() { enc_count[0] += digitalRead(PIN_ENC_B[0]) ? -1 : 1; }
static void enc_isr1() { enc_count[1] += digitalRead(PIN_ENC_B[1]) ? -1 : 1; }

static bool limit_min() { return digitalRead(PIN_LIMIT_MIN) == LOW; }
static bool limit_max() { return digitalRead(PIN_LIMIT_MAX) == LOW; }

static void drive(int m, double u) {            // u in PWM counts, signed
  if (u > 255) u = 255;
  if (u < -255) u = -255;
  digitalWrite(PIN_M_DIR[m], u >= 0 ? HIGH : LOW);
  analogWrite(PIN_M_PWM[m], (int)(u >= 0 ? u : -u));
}

// ---- struct proto_hw ------------------------------------------------------------------------
static void hw_set_velocity(void *, const double qdot[3]) {
  for (int i = 0; i < 3; i++) set_v[i] = qdot[i];
  if (qdot[0] == 0.0 && qdot[1] == 0.0) {       // a stop is a stop now, not after the PID decays
    for (int m = 0; m < 2; m++) { pid_i[m] = 0.0; drive(m, 0.0); }
  }
}

static void hw_read_encoders(void *, double q[3]) {
  noInterrupts();
  long c0 = enc_count[0], c1 = enc_count[1];
  interrupts();
  q[0] = c0 / COUNTS_PER_REV;
  q[1] = c1 / COUNTS_PER_REV;
  q[2] = stage_steps / STEPS_PER_MM;
}

static unsigned hw_flags(void *) {
  unsigned f = 0;
  if (limit_min()) f |= PROTO_FLAG_STAGE_MIN;
  if (limit_max()) f |= PROTO_FLAG_STAGE_MAX;
  for (int m = 0; m < 2; m++)
    if (PIN_M_FAULT[m] != 255 && digitalRead(PIN_M_FAULT[m]) == LOW) f |= PROTO_FLAG_MOTOR_FAULT;
  return f;
}

static struct proto_state proto;
static char reply[PROTO_REPLY_MAX];

// ---- low-level loops ----------------------------------------------------------------------
static void control_step(double dt) {           // velocity PID per DC motor
  for (int m = 0; m < 2; m++) {
    noInterrupts();
    long c = enc_count[m];
    interrupts();
    double w = (c - prev_count[m]) / COUNTS_PER_REV / dt;   // rev/s
    prev_count[m] = c;
    double e = set_v[m] - w;
    if (set_v[m] == 0.0) { pid_i[m] = 0.0; drive(m, 0.0); pid_prev_e[m] = 0.0; continue; }
    pid_i[m] += e * dt;
    double u = KP * e + KI * pid_i[m] + KD * (e - pid_prev_e[m]) / dt;
    pid_prev_e[m] = e;
    drive(m, u);
  }
}

static void stage_step(uint32_t now_us) {       // step pulses at |v| * STEPS_PER_MM
  double v = set_v[2];
  if (v == 0.0 || (v < 0 && limit_min()) || (v > 0 && limit_max())) return;
  uint32_t period_us = (uint32_t)(1e6 / (fabs(v) * STEPS_PER_MM));
  if ((uint32_t)(now_us - t_step) < period_us) return;
  t_step = now_us;
  digitalWrite(PIN_STAGE_DIR, v > 0 ? HIGH : LOW);
  digitalWrite(PIN_STEP, HIGH);
  delayMicroseconds(2);
  digitalWrite(PIN_STEP, LOW);
  stage_steps += v > 0 ? 1 : -1;
}

void setup() {
  for (int m = 0; m < 2; m++) {
    pinMode(PIN_M_PWM[m], OUTPUT);
    pinMode(PIN_M_DIR[m], OUTPUT);
    if (PIN_M_FAULT[m] != 255) pinMode(PIN_M_FAULT[m], INPUT_PULLUP);
    pinMode(PIN_ENC_A[m], INPUT_PULLUP);
    pinMode(PIN_ENC_B[m], INPUT_PULLUP);
    drive(m, 0.0);
  }
  attachInterrupt(digitalPinToInterrupt(PIN_ENC_A[0]), enc_isr0, RISING);
  attachInterrupt(digitalPinToInterrupt(PIN_ENC_A[1]), enc_isr1, RISING);
  pinMode(PIN_STEP, OUTPUT);
  pinMode(PIN_STAGE_DIR, OUTPUT);
  pinMode(PIN_LIMIT_MIN, INPUT_PULLUP);
  pinMode(PIN_LIMIT_MAX, INPUT_PULLUP);
  Serial.begin(BAUD);
  struct proto_hw hw = {nullptr, hw_set_velocity, hw_read_encoders, hw_flags};
  proto_init(&proto, &CONFIG, &hw, millis());
  t_control = micros();
}

void loop() {
  uint32_t now_us = micros();
  while (Serial.available() > 0) {
    size_t n = proto_rx_byte(&proto, (char)Serial.read(), millis(), reply);
    if (n) Serial.write((const uint8_t *)reply, n);
  }
  proto_poll(&proto, millis());                 // the watchdog
  if ((uint32_t)(now_us - t_control) >= CONTROL_PERIOD_US) {
    control_step((now_us - t_control) * 1e-6);
    t_control = now_us;
  }
  stage_step(now_us);
}
