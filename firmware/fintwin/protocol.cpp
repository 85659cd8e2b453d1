#include "protocol.h"
#include <stdlib.h>
#include <string.h>

static char hex_digit(uint8_t v) { return v < 10 ? '0' + v : 'A' + v - 10; }

void OutLine::begin(const char *type) {
  buf[0] = '$';
  len = 1;
  sum = 0;
  text(type);
}

void OutLine::text(const char *s) {
  while (*s) put(*s++);
}

void OutLine::put(char ch) {
  if (len < LINE_MAX - 5) {             // room is kept for "*HH\r\n"
    buf[len++] = ch;
    sum ^= (uint8_t)ch;
  }
}

void OutLine::digits(uint32_t v) {
  char tmp[11];
  ultoa(v, tmp, 10);        // avr-libc's, in assembly: a software 32-bit "/ 10" per digit is ~40 us
  text(tmp);
}

void OutLine::fieldu(uint32_t v) {
  put(',');
  digits(v);
}

void OutLine::field(int32_t v) {
  put(',');
  if (v < 0) {
    put('-');
    digits((uint32_t)(-(v + 1)) + 1);   // -INT32_MIN without overflow
  } else {
    digits((uint32_t)v);
  }
}

void OutLine::ftext(const char *s) {
  put(',');
  text(s);
}

void OutLine::ftext_P(PGM_P s) {
  put(',');
  text_P(s);
}

void OutLine::text_P(PGM_P s) {
  for (char ch; (ch = pgm_read_byte(s)); s++) put(ch);
}

void OutLine::finish() {
  buf[len++] = '*';
  buf[len++] = hex_digit(sum >> 4);
  buf[len++] = hex_digit(sum & 15);
  buf[len++] = '\r';
  buf[len++] = '\n';
  buf[len] = 0;
}

bool parse_int(const char *s, int32_t &v) {
  bool neg = false;
  if (*s == '-') {
    neg = true;
    s++;
  }
  if (!*s) return false;
  int32_t x = 0;
  uint8_t digits = 0;
  while (*s) {
    if (*s < '0' || *s > '9' || ++digits > 10) return false;
    x = x * 10 + (*s - '0');
    s++;
  }
  v = neg ? -x : x;
  return true;
}

static int8_t hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

bool LineReader::feed(uint8_t c, InLine &out) {
  if (c == '$') {                       // a new line: one in progress lost its end
    if (started_) bad_lines++;
    started_ = true;
    overflow_ = false;
    len_ = 0;
    buf_[len_++] = '$';
    return false;
  }
  if (!started_) {
    if (c == '\n') return false;
    return false;                       // noise before a '$'
  }
  if (c == '\n') {
    started_ = false;
    if (overflow_) {
      bad_lines++;
      return false;
    }
    if (len_ && buf_[len_ - 1] == '\r') len_--;
    buf_[len_] = 0;
    if (!parse(out)) {
      bad_lines++;
      return false;
    }
    return true;
  }
  if (len_ >= LINE_MAX - 2) {
    overflow_ = true;
    return false;
  }
  buf_[len_++] = (char)c;
  return false;
}

bool LineReader::parse(InLine &out) {
  char *star = strrchr(buf_, '*');
  if (!star || strlen(star) != 3) return false;
  int8_t hi = hexval(star[1]), lo = hexval(star[2]);
  if (hi < 0 || lo < 0) return false;
  uint8_t sum = 0;
  for (char *p = buf_ + 1; p < star; p++) sum ^= (uint8_t)*p;
  if (sum != (uint8_t)((hi << 4) | lo)) return false;
  *star = 0;
  out.count = 0;
  char *p = buf_ + 1;
  out.field[out.count++] = p;
  while (*p) {
    if (*p == ',') {
      *p = 0;
      if (out.count >= MAX_FIELDS + 1) return false;
      out.field[out.count++] = p + 1;
    }
    p++;
  }
  return true;
}
