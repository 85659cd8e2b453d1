// The robot's clock: milliseconds (wrapping at 2^32, as the protocol's t_ms) and the
// microseconds into the current millisecond, counted from micros() (exact to 4 us). Arduino's
// millis() steps 1.024 ms at a time with a correction, so it lags true time by 0-1 ms.
#pragma once
#include <stdint.h>

struct Now {
  uint32_t ms;
  uint16_t us;     // 0..999
};

Now clock_now();   // call at least every 65 ms
