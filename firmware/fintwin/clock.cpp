#include "clock.h"
#include <Arduino.h>

static uint32_t last_us = 0;
static uint32_t ms = 0;
static uint16_t frac_us = 0;

Now clock_now() {
  uint32_t t = micros();
  uint16_t d = (uint16_t)(t - last_us) + frac_us;   // calls come far more often than 65 ms
  last_us = t;
  ms += d / 1000;
  frac_us = d % 1000;
  return {ms, frac_us};
}
