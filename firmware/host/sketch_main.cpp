/* Runs motor_controller.ino on the host with arduino_stub.h: the bytes on stdin are the serial
 * input, the sketch's serial output goes to stdout; the clock advances 1 ms per loop() pass and
 * every digital input reads HIGH (limit switches and driver faults inactive). */
#include <stdio.h>

#include "arduino_stub.h"

void setup();
void loop();

static uint32_t now_us = 0;
static int pending = -2;   // -2: not read yet; -1: EOF

StubSerial Serial;
void StubSerial::begin(long) {}
int StubSerial::available() {
    if (pending == -2) pending = getchar();
    return pending >= 0;
}
int StubSerial::read() {
    int c = available() ? pending : -1;
    pending = -2;
    return c;
}
size_t StubSerial::write(const uint8_t *data, size_t n) { return fwrite(data, 1, n, stdout); }

void pinMode(uint8_t, uint8_t) {}
void digitalWrite(uint8_t, uint8_t) {}
int digitalRead(uint8_t) { return HIGH; }
void analogWrite(uint8_t, int) {}
uint32_t millis() { return now_us / 1000; }
uint32_t micros() { return now_us; }
void delayMicroseconds(unsigned us) { now_us += us; }
void noInterrupts() {}
void interrupts() {}
int digitalPinToInterrupt(uint8_t pin) { return pin; }
void attachInterrupt(int, void (*)(void), int) {}

int main() {
    setup();
    for (int k = 0; k < 2000; k++) {   // 2 s of firmware time
        loop();
        now_us += 1000;
    }
    return 0;
}
