#include "sensors.h"
#include <Arduino.h>
#include <Wire.h>
#include "config.h"

static uint8_t faults = 0;
static bool gyro_ready = false;
static uint32_t gyro_retry_ms = 0;

static bool gyro_write(uint8_t reg, uint8_t value) {
  Wire.beginTransmission(GYRO_ADDR);
  Wire.write(reg);
  Wire.write(value);
  return Wire.endTransmission() == 0;
}

static bool gyro_read(uint8_t reg, uint8_t *out, uint8_t n) {
  Wire.beginTransmission(GYRO_ADDR);
  Wire.write(reg);
  if (Wire.endTransmission(false) != 0) return false;          // a repeated start follows
  if (Wire.requestFrom((uint8_t)GYRO_ADDR, n) != n) return false;
  for (uint8_t i = 0; i < n; i++) out[i] = Wire.read();
  return true;
}

static void gyro_init() {
  uint8_t who = 0;
  gyro_ready = gyro_read(0x0F, &who, 1) && who == GYRO_WHO_AM_I
               && gyro_write(0x23, 0x00)            // CTRL_REG4: 250 dps
               && gyro_write(0x20, 0x0F);           // CTRL_REG1: normal mode, x y z, 100 Hz
  if (gyro_ready) faults &= ~FAULT_GYRO;
  else faults |= FAULT_GYRO;
}

void sensors_begin() {
  analogReference(EXTERNAL);                       // AREF: the accelerometer's 3.3 V
  Wire.begin();
  Wire.setClock(400000);
  Wire.setWireTimeout(WIRE_TIMEOUT_US, true);      // a bus that hangs is reset, not waited on
  gyro_init();
}

static int32_t accel_axis(uint8_t pin) {
  int32_t counts = analogRead(pin);
  return (counts * 10 - ACCEL_ZERO_X10) * ACCEL_MM_S2_PER_COUNT_X100 / 1000;
}

void read_accel(int32_t mm_s2[3]) {
  mm_s2[0] = ACCEL_SIGN_X * accel_axis(ACCEL_PIN_X);
  mm_s2[1] = ACCEL_SIGN_Y * accel_axis(ACCEL_PIN_Y);
  mm_s2[2] = ACCEL_SIGN_Z * accel_axis(ACCEL_PIN_Z);
  // an axis stuck at a rail means a broken wire or supply
  if (mm_s2[2] < -60000L || mm_s2[2] > 60000L) faults |= FAULT_ACCEL;
  else faults &= ~FAULT_ACCEL;
}

void read_gyro(int32_t out[3]) {
  uint8_t raw[6];
  if (!gyro_ready) {
    if (millis() - gyro_retry_ms >= 1000) {       // try again once a second
      gyro_retry_ms = millis();
      gyro_init();
    }
  }
  if (gyro_ready && gyro_read(0x28 | 0x80, raw, 6)) {    // OUT_X_L, auto-increment
    int16_t v[3];
    for (uint8_t i = 0; i < 3; i++) v[i] = (int16_t)((uint16_t)raw[2 * i] | ((uint16_t)raw[2 * i + 1] << 8));
    out[0] = GYRO_SIGN_X * (int32_t)v[0] * GYRO_UNITS_PER_COUNT_X10000 / 10000;
    out[1] = GYRO_SIGN_Y * (int32_t)v[1] * GYRO_UNITS_PER_COUNT_X10000 / 10000;
    out[2] = GYRO_SIGN_Z * (int32_t)v[2] * GYRO_UNITS_PER_COUNT_X10000 / 10000;
    return;
  }
  gyro_ready = false;
  faults |= FAULT_GYRO;
  out[0] = out[1] = out[2] = 0;
}

uint16_t battery_mv() {
  int32_t counts = analogRead(BATTERY_PIN);
  return (uint16_t)(counts * AREF_MV * BATTERY_DIVIDER / 1023);
}

uint8_t sensor_faults() { return faults; }
