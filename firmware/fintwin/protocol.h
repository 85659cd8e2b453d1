// The wire protocol (docs/protocol.md): $TYPE,field,...*HH\r\n, at most 96 bytes.
#pragma once
#include <stdint.h>
#include <avr/pgmspace.h>

#define LINE_MAX 96
#define MAX_FIELDS 12

// A line being built for sending, checksum kept as it grows.
struct OutLine {
  char buf[LINE_MAX + 1];
  uint8_t len;
  uint8_t sum;
  void begin(const char *type);
  void field(int32_t v);
  void fieldu(uint32_t v);
  void text(const char *s);
  void text_P(PGM_P s);                 // a string kept in flash
  void ftext(const char *s);            // a text field: a comma, then the text
  void ftext_P(PGM_P s);
  void finish();
 private:
  void put(char ch);
  void digits(uint32_t v);
};

// A received line, split into fields (field 0 is the type).
struct InLine {
  char *field[MAX_FIELDS + 1];
  uint8_t count;
};

// Feeds bytes; returns true when a complete, valid line (checksum good) is ready in `out`.
// Counts lines it drops in `bad_lines`.
class LineReader {
 public:
  bool feed(uint8_t c, InLine &out);
  uint32_t bad_lines = 0;
 private:
  char buf_[LINE_MAX + 1];
  uint8_t len_ = 0;
  bool started_ = false;
  bool overflow_ = false;
  bool parse(InLine &out);
};

bool parse_int(const char *s, int32_t &v);
