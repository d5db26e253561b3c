/* Just enough of the Arduino API to compile motor_controller.ino on the host (a compile check
 * and a serial round trip in tests/servo/test_rig_protocol_vectors.py; no timing is simulated).
 * Build: c++ -std=c++11 -include arduino_stub.h -x c++ motor_controller.ino -x c protocol.c
 *        -x c++ sketch_main.cpp */
#ifndef ARDUINO_STUB_H
#define ARDUINO_STUB_H
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define HIGH 1
#define LOW 0
#define INPUT 0
#define OUTPUT 1
#define INPUT_PULLUP 2
#define RISING 3
#define A0 14
#define A1 15

void pinMode(uint8_t pin, uint8_t mode);
void digitalWrite(uint8_t pin, uint8_t value);
int digitalRead(uint8_t pin);
void analogWrite(uint8_t pin, int value);
uint32_t millis(void);
uint32_t micros(void);
void delayMicroseconds(unsigned us);
void noInterrupts(void);
void interrupts(void);
int digitalPinToInterrupt(uint8_t pin);
void attachInterrupt(int irq, void (*isr)(void), int mode);

struct StubSerial {
    void begin(long baud);
    int available(void);
    int read(void);
    size_t write(const uint8_t *data, size_t n);
};
extern StubSerial Serial;
#endif
