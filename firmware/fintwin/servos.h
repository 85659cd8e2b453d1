// Six servo pulses (50 Hz frames, one pulse after another) from Timer1 compare interrupts.
#pragma once
#include <stdint.h>

void servos_begin();
// Joint angles (0.1 degree, L1 L2 L3 R1 R2 R3) to pulses through the calibration table,
// clamped to each servo's limits (the last guard before the metal).
void servos_set(const int16_t dd[6]);
uint16_t servo_pulse_us(uint8_t i);
