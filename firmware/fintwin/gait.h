// The gait generator: eq 27's schedule and the [Ry Rz Ry] servo angles, in integers.
//
// The phase is exact: milli-cycles since the gait began = (t_ms - start_ms) * f_mHz / 1000,
// kept per cycle (cycle start, and the remainder r = (cycle_start - start) * f - k * 1e6) so
// that no 64-bit arithmetic is needed. app/link/sim/firmware.py states the same rules in Python.
#pragma once
#include <stdint.h>
#include <avr/pgmspace.h>

struct GaitParams {
  int32_t f_mhz;                 // 100..5000
  int16_t pwr_pm, rec_pm;        // stroke fractions, per mille
  int16_t g0, g1, bp, br;        // sweep and feathering, 0.1 degree
  int16_t sl_pm, sr_pm;          // left and right sweep scale, per mille
  int16_t plane;                 // stroke plane, 0.1 degree
};

// nullptr if the gait is fine for this robot; else the reason (in flash) for $ACK ERR.
PGM_P gait_check(const GaitParams &g);
// nullptr if six joint angles (0.1 degree) are within the servos' limits; else the reason.
PGM_P pose_check(const int16_t dd[6]);

class GaitClock {
 public:
  void start(const GaitParams &g, uint32_t t_ms);
  void update(uint32_t now);                  // call often; moves to the next cycle when due
  uint32_t next_boundary() const;             // the first cycle boundary after the current time
  int16_t phase_pm(uint32_t now) const;       // 0..999
  uint32_t cycle() const { return k_; }
  // L1 L2 L3 R1 R2 R3, 0.1 degree, at now + us microseconds
  void joint_angles(uint32_t now, uint16_t us, int16_t out[6]) const;
  const GaitParams &params() const { return g_; }
 private:
  uint32_t micro_cycles(uint32_t now) const;  // into the current cycle, 1e-6 cycle
  GaitParams g_;
  uint32_t cs_ = 0;   // the current cycle's start, ms
  uint32_t r_ = 0;    // the remainder: (cs - start) * f - k * 1e6, in [0, f)
  uint32_t k_ = 0;    // cycles completed
};
