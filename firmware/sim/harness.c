/*
 * fintwin firmware in the loop: the ATmega328P firmware, unchanged, in simavr.
 *
 *   harness FIRMWARE.elf [--no-gyro] [--free-run]
 *
 * - UART0 is bridged to a pseudo-terminal; its path is printed first: "PTY /dev/pts/N".
 * - The CPU starts only on "go" on stdin (output sent before the host opens the port is lost).
 * - Time runs at real time (simulated cycles against the wall clock) unless --free-run.
 * - ADC inputs and the gyro's registers (an L3G4200D at 0x69, simavr's i2c_eeprom part as
 *   its register file) are set from stdin:
 *       adc CH MILLIVOLTS        (CH 0-7)
 *       gyro X Y Z               (raw counts, 8.75 mdps each)
 *       quit
 * - Each 50 Hz servo frame is reported as "SERVO SIM_MS W1 W2 W3 W4 W5 W6": the simulated time
 *   (ms since reset, the firmware's millis()) at which the frame's first pulse rose, and the
 *   pulse widths in microseconds from the pins' edges (L1 L2 L3 R1 R2 R3 on PD2..PD7; each
 *   pulse begins as the one before it ends).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "avr_twi.h"
#include "i2c_eeprom.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "uart_pty.h"

#define F_CPU 16000000UL
#define SERVOS 6
#define FIRST_PIN 2
#define GYRO_I2C_ADDR (0x69 << 1)

static avr_t *avr;
static uart_pty_t uart;
static i2c_eeprom_t gyro;
static uint64_t rise[SERVOS];
static uint32_t width_us[SERVOS];

static void pin_changed(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  int i = (int)(intptr_t)param;
  if (value) {
    rise[i] = avr->cycle;
    return;
  }
  if (!rise[i]) return;
  width_us[i] = (uint32_t)((avr->cycle - rise[i] + F_CPU / 2000000) / (F_CPU / 1000000));
  if (i == SERVOS - 1) {
    printf("SERVO %.3f", (double)rise[0] * 1000.0 / F_CPU);   /* when the frame's first pulse rose */
    for (int k = 0; k < SERVOS; k++) printf(" %u", width_us[k]);
    printf("\n");
    fflush(stdout);
  }
}

static void set_gyro(int x, int y, int z) {
  int16_t v[3] = {(int16_t)x, (int16_t)y, (int16_t)z};
  for (int k = 0; k < 3; k++) {
    /* the firmware reads OUT_X_L with the auto-increment bit: register 0x28 | 0x80 */
    gyro.ee[0xA8 + 2 * k] = (uint8_t)(v[k] & 0xFF);
    gyro.ee[0xA8 + 2 * k + 1] = (uint8_t)((uint16_t)v[k] >> 8);
  }
}

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* One stdin line; returns 1 on "go", -1 on "quit" or end of input, 0 otherwise. */
static int command(char *line) {
  int ch, mv, x, y, z;
  if (!strncmp(line, "go", 2)) return 1;
  if (!strncmp(line, "quit", 4)) return -1;
  if (sscanf(line, "adc %d %d", &ch, &mv) == 2 && ch >= 0 && ch < 8) {
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + ch), (uint32_t)mv);
  } else if (sscanf(line, "gyro %d %d %d", &x, &y, &z) == 3) {
    set_gyro(x, y, z);
  } else {
    fprintf(stderr, "harness: unknown command: %s", line);
  }
  return 0;
}

static int poll_stdin(int timeout_ms) {
  static char buf[256];
  static size_t len = 0;
  struct pollfd p = {0, POLLIN, 0};
  int result = 0;
  while (poll(&p, 1, timeout_ms) > 0) {
    ssize_t n = read(0, buf + len, sizeof(buf) - 1 - len);
    if (n <= 0) return -1;
    len += (size_t)n;
    buf[len] = 0;
    char *nl;
    while ((nl = strchr(buf, '\n'))) {
      *nl = 0;
      char line[sizeof buf + 2];
      snprintf(line, sizeof line, "%s\n", buf);
      int r = command(line);
      if (r) result = r;
      memmove(buf, nl + 1, len - (size_t)(nl + 1 - buf) + 1);
      len -= (size_t)(nl + 1 - buf);
    }
    if (result) return result;
    timeout_ms = 0;
  }
  return result;
}

int main(int argc, char **argv) {
  if (argc < 2) {
    fprintf(stderr, "usage: %s FIRMWARE.elf [--no-gyro] [--free-run]\n", argv[0]);
    return 2;
  }
  int with_gyro = 1, real_time = 1;
  for (int i = 2; i < argc; i++) {
    if (!strcmp(argv[i], "--no-gyro")) with_gyro = 0;
    else if (!strcmp(argv[i], "--free-run")) real_time = 0;
  }
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(argv[1], &fw)) {
    fprintf(stderr, "harness: cannot read %s\n", argv[1]);
    return 1;
  }
  avr = avr_make_mcu_by_name("atmega328p");
  if (!avr) {
    fprintf(stderr, "harness: simavr has no atmega328p\n");
    return 1;
  }
  avr_init(avr);
  avr_load_firmware(avr, &fw);
  avr->frequency = F_CPU;            /* Arduino ELFs carry no MCU or frequency */
  avr->vcc = 5000;
  avr->avcc = 5000;
  avr->aref = 3300;                  /* AREF tied to the ADXL335's 3.3 V supply */

  for (int i = 0; i < SERVOS; i++)
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), FIRST_PIN + i), pin_changed,
                            (void *)(intptr_t)i);
  if (with_gyro) {
    uint8_t regs[256];
    memset(regs, 0, sizeof regs);
    regs[0x0F] = 0xD3;               /* WHO_AM_I */
    i2c_eeprom_init(avr, &gyro, GYRO_I2C_ADDR, 0x01, regs, sizeof regs);
    i2c_eeprom_attach(avr, &gyro, AVR_IOCTL_TWI_GETIRQ(0));
  }
  /* the accelerometer at rest and level: 1.65 V on x and y, 1.98 V (+1 g) on z; a 7.4 V battery */
  int adc_mv[8] = {1650, 1650, 1980, 2467, 0, 0, 0, 0};
  for (int ch = 0; ch < 8; ch++)
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + ch), (uint32_t)adc_mv[ch]);

  uart_pty_init(avr, &uart);
  uart_pty_connect(&uart, '0');
  printf("PTY %s\n", uart.port[0].slavename);
  fflush(stdout);

  for (;;) {                          /* wait for the host to open the port */
    int r = poll_stdin(100);
    if (r < 0) _exit(0);
    if (r == 1) break;
  }
  double wall0 = now_s();
  uint64_t cycle0 = avr->cycle;
  for (;;) {
    for (int k = 0; k < 2000; k++) {
      int state = avr_run(avr);
      if (state == cpu_Done || state == cpu_Crashed) {
        fprintf(stderr, "harness: the CPU stopped (%d)\n", state);
        _exit(1);
      }
    }
    if (poll_stdin(0) < 0) _exit(0);
    if (real_time) {
      double ahead = (double)(avr->cycle - cycle0) / F_CPU - (now_s() - wall0);
      if (ahead > 0.001) {
        struct timespec ts = {0, (long)(ahead * 1e9)};
        nanosleep(&ts, NULL);
      }
    }
  }
}
