// The IMU at the centroid: an L3G4200D gyroscope (I2C) and an ADXL335 accelerometer (ADC),
// in the protocol's units and the body axes (x forward, y left, z up).
#pragma once
#include <stdint.h>

void sensors_begin();
void read_accel(int32_t mm_s2[3]);
void read_gyro(int32_t units_1e4_rad_s[3]);   // zeros, and FAULT_GYRO set, when it does not answer
uint16_t battery_mv();
uint8_t sensor_faults();
