#include "gait.h"
#include "config.h"

#define MICRO 1000000L

static bool in(int32_t v, int32_t lo, int32_t hi) { return v >= lo && v <= hi; }

// a * b / c rounded to the nearest integer (c > 0), not truncated toward zero
static int32_t muldiv(int32_t a, int32_t b, int32_t c) {
  int32_t p = a * b;
  return p >= 0 ? (p + c / 2) / c : -((-p + c / 2) / c);
}

static const char R_FREQ[] PROGMEM = "range:freq_hz";
static const char R_PWR[] PROGMEM = "range:tr_pwr";
static const char R_REC[] PROGMEM = "range:tr_rec";
static const char R_G0[] PROGMEM = "range:gamma0";
static const char R_G1[] PROGMEM = "range:gamma1";
static const char R_BP[] PROGMEM = "range:beta_pwr";
static const char R_BR[] PROGMEM = "range:beta_rec";
static const char R_PLANE[] PROGMEM = "range:stroke_plane";
static const char R_SL[] PROGMEM = "range:scale_left";
static const char R_SR[] PROGMEM = "range:scale_right";
static const char L_PLANE[] PROGMEM = "limits:stroke_plane";
static const char L_G0[] PROGMEM = "limits:gamma0";
static const char L_G1[] PROGMEM = "limits:gamma1";
static const char L_BP[] PROGMEM = "limits:beta_pwr";
static const char L_BR[] PROGMEM = "limits:beta_rec";
static const char S_FREQ[] PROGMEM = "speed:freq";
static const char L_L1[] PROGMEM = "limits:L1";
static const char L_L2[] PROGMEM = "limits:L2";
static const char L_L3[] PROGMEM = "limits:L3";
static const char L_R1[] PROGMEM = "limits:R1";
static const char L_R2[] PROGMEM = "limits:R2";
static const char L_R3[] PROGMEM = "limits:R3";

static bool servo_ok(uint8_t i, int32_t dd) { return dd >= SERVO_CAL[i].min_dd && dd <= SERVO_CAL[i].max_dd; }

PGM_P gait_check(const GaitParams &g) {
  if (!in(g.f_mhz, 100, 5000)) return R_FREQ;
  if (!in(g.pwr_pm, 1, 999)) return R_PWR;
  if (!in(g.rec_pm, 1, 999) || g.pwr_pm + g.rec_pm > 1000) return R_REC;
  if (!in(g.g0, -900, 900)) return R_G0;
  if (!in(g.g1, -900, 900)) return R_G1;
  if (!in(g.bp, -900, 900)) return R_BP;
  if (!in(g.br, -900, 900)) return R_BR;
  if (!in(g.plane, -900, 900)) return R_PLANE;
  if (!in(g.sl_pm, 0, 2000)) return R_SL;
  if (!in(g.sr_pm, 0, 2000)) return R_SR;
  // the extremes every servo reaches over a cycle, in the order model.servos checks them
  for (uint8_t side = 0; side < 2; side++) {
    int32_t sigma = side == 0 ? 1 : -1;
    int32_t scale = side == 0 ? g.sl_pm : g.sr_pm;
    int32_t far = g.g0 + scale * (g.g1 - g.g0) / 1000;
    uint8_t s0 = side * 3;
    if (!servo_ok(s0, g.plane)) return L_PLANE;
    if (!servo_ok(s0 + 1, sigma * g.g0)) return L_G0;
    if (!servo_ok(s0 + 1, sigma * far)) return L_G1;
    if (!servo_ok(s0 + 2, -g.bp)) return L_BP;
    if (!servo_ok(s0 + 2, -g.br)) return L_BR;
  }
  // the sweep servos' speed in each stroke: |g1 - g0| * scale * f / tr, in 0.1 degree per second
  int32_t sweep = g.g1 > g.g0 ? g.g1 - g.g0 : g.g0 - g.g1;
  int32_t scales[2] = {g.sl_pm, g.sr_pm};
  int32_t tr[2] = {g.pwr_pm, g.rec_pm};
  for (uint8_t s = 0; s < 2; s++)
    for (uint8_t t = 0; t < 2; t++)
      if (sweep * scales[s] / 1000 * g.f_mhz / tr[t] > SERVO_MAX_SPEED_DPS * 10L) return S_FREQ;
  return nullptr;
}

PGM_P pose_check(const int16_t dd[6]) {
  static const char *const reasons[SERVO_COUNT] = {L_L1, L_L2, L_L3, L_R1, L_R2, L_R3};
  for (uint8_t i = 0; i < SERVO_COUNT; i++)
    if (!servo_ok(i, dd[i])) return reasons[i];
  return nullptr;
}

void GaitClock::start(const GaitParams &g, uint32_t t_ms) {
  g_ = g;
  cs_ = t_ms;
  r_ = 0;
  k_ = 0;
}

uint32_t GaitClock::micro_cycles(uint32_t now) const {
  return (now - cs_) * (uint32_t)g_.f_mhz + r_;
}

void GaitClock::update(uint32_t now) {
  while (micro_cycles(now) >= (uint32_t)MICRO) {
    uint32_t f = (uint32_t)g_.f_mhz;
    uint32_t step = (MICRO - r_ + f - 1) / f;     // ms to the next boundary, rounded up
    cs_ += step;
    r_ = r_ + step * f - MICRO;
    k_++;
  }
}

uint32_t GaitClock::next_boundary() const {
  uint32_t f = (uint32_t)g_.f_mhz;
  return cs_ + (MICRO - r_ + f - 1) / f;
}

int16_t GaitClock::phase_pm(uint32_t now) const {
  uint32_t u = micro_cycles(now);
  if (u >= (uint32_t)MICRO) u = MICRO - 1;
  return (int16_t)(u / 1000);
}

void GaitClock::joint_angles(uint32_t now, uint16_t us, int16_t out[6]) const {
  int32_t u = (int32_t)(micro_cycles(now) + (uint32_t)us * (uint32_t)g_.f_mhz / 1000);
  if (u >= MICRO) u = MICRO - 1;
  int32_t b1 = (int32_t)g_.pwr_pm * 1000;
  int32_t idle = (MICRO - ((int32_t)g_.pwr_pm + g_.rec_pm) * 1000) / 2;
  int32_t b2 = b1 + idle;
  int32_t b3 = b2 + (int32_t)g_.rec_pm * 1000;
  int32_t gamma, beta;
  if (u < b1) {                                   // power stroke: gamma0 -> gamma1, feathered beta_pwr
    gamma = g_.g0 + muldiv(g_.g1 - g_.g0, u, b1);
    beta = g_.bp;
  } else if (u < b2) {                            // idle: held at gamma1, beta turned to beta_rec
    gamma = g_.g1;
    beta = g_.br;
  } else if (u < b3) {                            // recovery: gamma1 -> gamma0
    gamma = g_.g1 + muldiv(g_.g0 - g_.g1, u - b2, b3 - b2);
    beta = g_.br;
  } else {                                        // idle: held at gamma0, beta back to beta_pwr
    gamma = g_.g0;
    beta = g_.bp;
  }
  int32_t left = g_.g0 + muldiv(g_.sl_pm, gamma - g_.g0, 1000);
  int32_t right = g_.g0 + muldiv(g_.sr_pm, gamma - g_.g0, 1000);
  out[0] = g_.plane;
  out[1] = (int16_t)left;
  out[2] = (int16_t)-beta;
  out[3] = g_.plane;
  out[4] = (int16_t)-right;
  out[5] = (int16_t)-beta;
}
