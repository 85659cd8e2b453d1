// fintwin robot firmware for the ATmega328P (16 MHz): the pectoral-fin robotic fish.
//
// Speaks fintwin's line protocol (docs/protocol.md) over the HC-05 at 57,600 baud: HELLO at
// boot, IMU lines with the gait phase at 100 Hz, FIN at 10 Hz while a gait runs, STA at 1 Hz,
// an ACK (or ERR with a reason) for every command; a new gait takes effect at the running
// gait's next cycle boundary; FAILSAFE (fins neutral, feathered) after 1.5 s without a valid
// host line while running. It never blocks on sending: output waits for room in the UART's
// buffer while input keeps being read, so a burst of host commands is never lost.
#include <Arduino.h>
#include <Wire.h>

#include "clock.h"
#include "config.h"
#include "gait.h"
#include "protocol.h"
#include "sensors.h"
#include "servos.h"

enum State : uint8_t { IDLE, RUN, POSE, FAILSAFE };
static const char S_IDLE[] PROGMEM = "IDLE";
static const char S_RUN[] PROGMEM = "RUN";
static const char S_POSE[] PROGMEM = "POSE";
static const char S_FAILSAFE[] PROGMEM = "FAILSAFE";
static const char *const STATE_NAME[] = {S_IDLE, S_RUN, S_POSE, S_FAILSAFE};
static const char R_FIELDS[] PROGMEM = "fields";
static const int16_t NEUTRAL[SERVO_COUNT] = {0, 0, 0, 0, 0, 0};   // fins out, plates level: feathered

static State state = IDLE;
static GaitClock clock_;
static GaitParams pending;
static uint32_t pending_at = 0;
static bool has_pending = false;
static int16_t pose[SERVO_COUNT] = {0, 0, 0, 0, 0, 0};
static uint32_t last_host_ms = 0;
static LineReader reader;

// --- output: what waits to be sent, most urgent first ------------------------------------------
struct Ack {
  uint16_t seq;
  uint32_t t_ms;
  PGM_P reason;     // nullptr: OK
};
#define ACKS 24      // a burst of 50 back-to-back commands backs up about 15 here
static Ack acks[ACKS];
static uint8_t ack_head = 0, ack_count = 0;
static bool want_hello = true;
static bool want_sta = false;
static uint32_t sta_t = 0;
static bool want_fin = false;
static uint32_t fin_t = 0;
static int16_t fin_dd[SERVO_COUNT];
static uint32_t fin_cycle = 0;
static bool want_imu = false;
static uint32_t imu_t = 0;
static int16_t imu_phase = -1;
static int32_t imu_a[3], imu_g[3];
static uint32_t imu_overruns = 0;
static OutLine out;
static uint8_t out_sent = 0;
static bool out_busy = false;

static void queue_ack(uint16_t seq, uint32_t t_ms, PGM_P reason) {
  if (ack_count == ACKS) return;        // cannot happen with a host that waits for its ACKs
  acks[(ack_head + ack_count) % ACKS] = {seq, t_ms, reason};
  ack_count++;
}

static bool next_line() {
  if (want_hello) {
    want_hello = false;
    out.begin("HELLO");
    out.ftext(FIRMWARE_NAME);
    out.field(PROTOCOL_VERSION);
    out.field(1000 / IMU_PERIOD_MS);
  } else if (ack_count) {
    const Ack &a = acks[ack_head];
    ack_head = (ack_head + 1) % ACKS;
    ack_count--;
    out.begin("ACK");
    out.fieldu(a.seq);
    out.ftext(a.reason ? "ERR" : "OK");
    out.fieldu(a.t_ms);
    if (a.reason) out.ftext_P(a.reason);
  } else if (want_sta) {
    want_sta = false;
    out.begin("STA");
    out.fieldu(sta_t);
    out.ftext_P(STATE_NAME[state]);
    out.fieldu(battery_mv());
    out.fieldu(reader.bad_lines);
    out.fieldu(sensor_faults());
  } else if (want_fin) {
    want_fin = false;
    out.begin("FIN");
    out.fieldu(fin_t);
    out.fieldu(fin_cycle);
    for (uint8_t i = 0; i < SERVO_COUNT; i++) out.field(fin_dd[i]);
  } else if (want_imu) {
    want_imu = false;
    out.begin("IMU");
    out.fieldu(imu_t);
    out.field(imu_phase);
    for (uint8_t i = 0; i < 3; i++) out.field(imu_a[i]);
    for (uint8_t i = 0; i < 3; i++) out.field(imu_g[i]);
  } else {
    return false;
  }
  out.finish();
  return true;
}

// At most PUMP_BYTES per pass of the loop: a pass stays short (the servo targets are refreshed
// every pass), and the UART, which drains 5.8 bytes a millisecond at 57,600 baud, never waits.
#define PUMP_BYTES 16

static void pump_output() {
  if (!out_busy) {
    if (!next_line()) return;
    out_busy = true;
    out_sent = 0;
    return;                           // formatting the line was this pass's work
  }
  int room = Serial.availableForWrite();
  if (room <= 0) return;
  uint8_t n = out.len - out_sent;
  if (n > room) n = room;
  if (n > PUMP_BYTES) n = PUMP_BYTES;
  Serial.write((const uint8_t *)out.buf + out_sent, n);
  out_sent += n;
  if (out_sent >= out.len) out_busy = false;
}

// --- commands ---------------------------------------------------------------------------------
static bool ints(const InLine &l, uint8_t from, uint8_t n, int32_t *v) {
  if (l.count != from + n) return false;
  for (uint8_t i = 0; i < n; i++)
    if (!parse_int(l.field[from + i], v[i])) return false;
  return true;
}

static void hold(const int16_t dd[SERVO_COUNT], State s) {
  for (uint8_t i = 0; i < SERVO_COUNT; i++) pose[i] = dd[i];
  state = s;
  has_pending = false;
}

static void handle(const InLine &l, uint32_t now) {
  const char *type = l.field[0];
  int32_t seq;
  if (strcmp(type, "HELLO") == 0 && l.count == 1) {
    last_host_ms = now;
    want_hello = true;
    return;
  }
  bool known = !strcmp(type, "PING") || !strcmp(type, "STOP") || !strcmp(type, "POSE") || !strcmp(type, "GAIT");
  if (!known || l.count < 2 || !parse_int(l.field[1], seq) || seq < 0 || seq > 65535) {
    reader.bad_lines++;             // no type we know, or no sequence number to answer to
    return;
  }
  last_host_ms = now;
  if (!strcmp(type, "PING")) {
    queue_ack(seq, now, l.count == 2 ? nullptr : R_FIELDS);
  } else if (!strcmp(type, "STOP")) {
    if (l.count != 2) return queue_ack(seq, now, R_FIELDS);
    hold(NEUTRAL, IDLE);
    queue_ack(seq, now, nullptr);
  } else if (!strcmp(type, "POSE")) {
    int32_t v[SERVO_COUNT];
    if (!ints(l, 2, SERVO_COUNT, v)) return queue_ack(seq, now, R_FIELDS);
    int16_t dd[SERVO_COUNT];
    for (uint8_t i = 0; i < SERVO_COUNT; i++) dd[i] = (v[i] < -1800 || v[i] > 1800) ? 9999 : (int16_t)v[i];
    PGM_P why = pose_check(dd);
    if (why) return queue_ack(seq, now, why);
    hold(dd, POSE);
    queue_ack(seq, now, nullptr);
  } else {                            // GAIT
    int32_t v[10];
    if (!ints(l, 2, 10, v)) return queue_ack(seq, now, R_FIELDS);
    for (uint8_t i = 1; i < 10; i++)
      if (v[i] < -32000 || v[i] > 32000) return queue_ack(seq, now, R_FIELDS);
    GaitParams g = {v[0], (int16_t)v[1], (int16_t)v[2], (int16_t)v[3], (int16_t)v[4], (int16_t)v[5],
                    (int16_t)v[6], (int16_t)v[7], (int16_t)v[8], (int16_t)v[9]};
    PGM_P why = gait_check(g);
    if (why) return queue_ack(seq, now, why);
    if (state == RUN) {               // at the next cycle boundary, phase-continuous
      clock_.update(now);
      pending = g;
      pending_at = clock_.next_boundary();
      has_pending = true;
      queue_ack(seq, pending_at, nullptr);
    } else {
      clock_.start(g, now);
      state = RUN;
      has_pending = false;
      queue_ack(seq, now, nullptr);
    }
  }
}

// --- the loop -----------------------------------------------------------------------------------
// The servo targets: the gait's angles now (or the held pose), to the pulse driver.
static void fins_now(Now t, int16_t dd[SERVO_COUNT]) {
  if (state == RUN) {
    clock_.update(t.ms);
    clock_.joint_angles(t.ms, t.us, dd);
  } else {
    for (uint8_t i = 0; i < SERVO_COUNT; i++) dd[i] = pose[i];
  }
  servos_set(dd);
}

static uint32_t next_imu = 0, next_fin = 0, next_sta = 0;

void setup() {
  Serial.begin(BAUD);
  servos_begin();
  sensors_begin();
  uint32_t now = clock_now().ms;
  next_imu = now;
  next_fin = now;
  next_sta = now;
  last_host_ms = now;
}

void loop() {
  Now t = clock_now();
  uint32_t now = t.ms;
  InLine line;
  while (Serial.available()) {
    if (reader.feed((uint8_t)Serial.read(), line)) handle(line, now);
  }
  if (has_pending && (int32_t)(now - pending_at) >= 0) {
    clock_.start(pending, pending_at);
    has_pending = false;
  }
  if (state == RUN && now - last_host_ms > FAILSAFE_MS) {
    hold(NEUTRAL, FAILSAFE);
  }
  int16_t dd[SERVO_COUNT];
  fins_now(t, dd);

  if ((int32_t)(now - next_imu) >= 0) {
    next_imu += IMU_PERIOD_MS;
    if ((int32_t)(now - next_imu) > 5 * IMU_PERIOD_MS) next_imu = now + IMU_PERIOD_MS;   // after a stall
    if (want_imu) imu_overruns++;     // the last one never left: this newer sample replaces it
    read_accel(imu_a);
    fins_now(clock_now(), dd);        // the reads take most of a millisecond: keep the servos current
    read_gyro(imu_g);
    imu_t = now;
    imu_phase = state == RUN ? clock_.phase_pm(now) : -1;
    want_imu = true;
  }
  if (state == RUN && (int32_t)(now - next_fin) >= 0) {
    next_fin += FIN_PERIOD_MS;
    if ((int32_t)(now - next_fin) > 5 * FIN_PERIOD_MS) next_fin = now + FIN_PERIOD_MS;
    fin_t = now;
    fin_cycle = clock_.cycle();
    for (uint8_t i = 0; i < SERVO_COUNT; i++) fin_dd[i] = dd[i];
    want_fin = true;
  } else if (state != RUN) {
    next_fin = now;
  }
  if ((int32_t)(now - next_sta) >= 0) {
    next_sta += STA_PERIOD_MS;
    sta_t = now;
    want_sta = true;
  }
  fins_now(clock_now(), dd);          // again: reading the sensors took most of a millisecond
  pump_output();
}
