#include "servos.h"
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>
#include "config.h"

const ServoCal SERVO_CAL[SERVO_COUNT] = {
  // neutral_us, direction, us_per_90deg, min_dd, max_dd      servo
  {1500, 1, 500, -900, 900},   // L1: left stroke plane
  {1500, 1, 500, -900, 900},   // L2: left sweep
  {1500, 1, 500, -900, 900},   // L3: left feathering
  {1500, 1, 500, -900, 900},   // R1: right stroke plane
  {1500, 1, 500, -900, 900},   // R2: right sweep
  {1500, 1, 500, -900, 900},   // R3: right feathering
};

// Timer1 at clk/8: 0.5 us per tick. A frame: each servo's pulse in turn, then a wait to 20 ms.
// Every edge happens exactly EDGE_DELAY after its compare match: the ISR waits for that
// moment before it touches the pins, so whatever delayed its entry (the UART's, the TWI's and
// millis()'s interrupts) does not show in the pulse widths.
#define TICKS_PER_US 2
#define FRAME_TICKS (20000U * TICKS_PER_US)
#define EDGE_DELAY_TICKS (16 * TICKS_PER_US)
#define SERVO_MASK (((1 << SERVO_COUNT) - 1) << SERVO_FIRST_PIN_BIT)
static volatile uint16_t ticks[SERVO_COUNT];
static volatile int8_t channel = -1;

ISR(TIMER1_COMPA_vect) {
  uint16_t match = OCR1A;
  int8_t next = channel + 1;
  uint8_t pins = next < SERVO_COUNT ? (1 << (SERVO_FIRST_PIN_BIT + next)) : 0;
  if (next < SERVO_COUNT) {
    OCR1A = match + ticks[next];               // from the last compare: widths exact
  } else if (next == SERVO_COUNT) {
    OCR1A = FRAME_TICKS;                       // the rest of the 20 ms frame
  }
  uint16_t edge = match + EDGE_DELAY_TICKS;
  while ((int16_t)(TCNT1 - edge) < 0) {
  }
  PORTD = (PORTD & ~SERVO_MASK) | pins;        // the last pulse ends as the next begins
  if (next > SERVO_COUNT) {                    // a new frame
    TCNT1 = 0;
    OCR1A = 20;
    next = -1;
  }
  channel = next;
}

// microseconds per 0.1 degree as a 16.16 fixed-point factor, so that the conversion of each
// target (several hundred times a second) is a multiply, not a 32-bit division
static int32_t us_per_dd_q16[SERVO_COUNT];

static uint16_t pulse_of(uint8_t i, int16_t dd) {
  const ServoCal &c = SERVO_CAL[i];
  if (dd < c.min_dd) dd = c.min_dd;
  if (dd > c.max_dd) dd = c.max_dd;
  int32_t q = (int32_t)dd * us_per_dd_q16[i];
  int32_t us = c.neutral_us + (q >= 0 ? (q + 32768) >> 16 : -((-q + 32768) >> 16));
  if (us < PULSE_MIN_US) us = PULSE_MIN_US;
  if (us > PULSE_MAX_US) us = PULSE_MAX_US;
  return (uint16_t)us;
}

void servos_begin() {
  for (uint8_t i = 0; i < SERVO_COUNT; i++) {
    us_per_dd_q16[i] = ((int32_t)SERVO_CAL[i].direction * SERVO_CAL[i].us_per_90deg * 65536L + 450) / 900;
    DDRD |= (1 << (SERVO_FIRST_PIN_BIT + i));
    PORTD &= ~(1 << (SERVO_FIRST_PIN_BIT + i));
    ticks[i] = pulse_of(i, 0) * TICKS_PER_US;
  }
  TCCR1A = 0;
  TCCR1B = (1 << CS11);                        // clk/8
  TCNT1 = 0;
  OCR1A = 100;
  TIFR1 = (1 << OCF1A);
  TIMSK1 |= (1 << OCIE1A);
}

void servos_set(const int16_t dd[6]) {
  uint16_t t[SERVO_COUNT];
  for (uint8_t i = 0; i < SERVO_COUNT; i++) t[i] = pulse_of(i, dd[i]) * TICKS_PER_US;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    for (uint8_t i = 0; i < SERVO_COUNT; i++) ticks[i] = t[i];
  }
}

uint16_t servo_pulse_us(uint8_t i) {
  uint16_t t;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = ticks[i]; }
  return t / TICKS_PER_US;
}
