// fintwin robot firmware: pins, calibration and limits, in one place.
#pragma once
#include <stdint.h>

#define FIRMWARE_NAME "fintwin-fw"
#define PROTOCOL_VERSION 1
#define BAUD 57600UL
#define IMU_PERIOD_MS 10          // 100 Hz
#define FIN_PERIOD_MS 100         // 10 Hz while a gait runs
#define STA_PERIOD_MS 1000        // 1 Hz
#define FAILSAFE_MS 1500          // no valid host line for this long while running: FAILSAFE

// Servos: L1 L2 L3 R1 R2 R3 on PD2..PD7 (Arduino pins 2-7). Joint angles are the
// [Ry Rz Ry] angles of each fin (docs/model.md): theta1 stroke plane, theta2 = +/- sweep,
// theta3 = -feathering, in 0.1 degree.
#define SERVO_COUNT 6
#define SERVO_FIRST_PIN_BIT 2      // PORTD bit of servo 0
struct ServoCal {
  int16_t neutral_us;              // pulse at joint angle 0
  int8_t direction;                // +1 or -1
  int16_t us_per_90deg;            // pulse change for 90 degrees (500: 1000-2000 us over 180 deg)
  int16_t min_dd, max_dd;          // joint angle limits, 0.1 degree
};
// The calibration table (servos.cpp): the same defaults as model.params.Servo, neutral
// 1500 us, 500 us per 90 deg, +/- 90 deg.
extern const ServoCal SERVO_CAL[SERVO_COUNT];
#define SERVO_MAX_SPEED_DPS 600    // the sweep servos' top speed (model.params.Servo.max_speed_deg_s)
#define PULSE_MIN_US 500
#define PULSE_MAX_US 2500

// ADXL335 on A0 (x), A1 (y), A2 (z); AREF tied to the accelerometer's 3.3 V supply, so the
// ADC is ratiometric: 330 mV/g at 3.3 V, 1.65 V at 0 g.
#define ACCEL_PIN_X 0
#define ACCEL_PIN_Y 1
#define ACCEL_PIN_Z 2
#define AREF_MV 3300L
#define ACCEL_ZERO_X10 5115L       // ADC counts x10 at 0 g (1.65 V): calibrate per axis if needed
#define ACCEL_MM_S2_PER_COUNT_X100 9587L   // 3300/1023 mV per count / 330 mV per g * 9806.65 mm/s^2
// body axes (x forward, y left, z up) from the sensor's axes: sign per axis
#define ACCEL_SIGN_X 1
#define ACCEL_SIGN_Y 1
#define ACCEL_SIGN_Z 1

// L3G4200D gyroscope on I2C, address 0x69 (SDO high), 250 dps full scale: 8.75 mdps per count
// = 1.5272e-4 rad/s; the protocol carries 1e-4 rad/s.
#define GYRO_ADDR 0x69
#define GYRO_WHO_AM_I 0xD3
#define GYRO_UNITS_PER_COUNT_X10000 15272L
#define GYRO_SIGN_X 1
#define GYRO_SIGN_Y 1
#define GYRO_SIGN_Z 1
#define WIRE_TIMEOUT_US 3000

// Battery on A3 through a 1:3 divider (20k over 10k).
#define BATTERY_PIN 3
#define BATTERY_DIVIDER 3L

// STA fault bits
#define FAULT_GYRO 1
#define FAULT_ACCEL 2
