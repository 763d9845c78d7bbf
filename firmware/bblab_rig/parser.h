// parser.h - host command lines: line assembly, number syntax, command parsing, reply text
// (PROTOCOL.md "Link", "Commands", "Replies"). No state beyond the line being assembled:
// applying a command, and the refusals that depend on the rig's state, live in rig_core.h.
#ifndef BBLAB_PARSER_H
#define BBLAB_PARSER_H

#include <stdint.h>

#include "number.h"
#include "protocol.h"

namespace bbrig {

// ---------------------------------------------------------------------------------------
// Line assembly: bytes in, complete lines out. A '\r' right before '\n' is dropped; any
// other byte is part of the line. Lines over kMaxLine characters are reported too long.
class LineReader {
 public:
  LineReader() : len_(0), overflow_(false) {}

  // Feed one byte. Returns true when it ended a line; then line()/length() hold it (valid
  // until the next push) and too_long() says whether it was over kMaxLine characters.
  bool push(uint8_t c) {
    if (c != '\n') {
      if (len_ < kMaxLine + 1) {
        buf_[len_++] = (char)c;   // room for 40 characters plus a '\r'
      } else {
        overflow_ = true;
      }
      return false;
    }
    too_long_ = overflow_;
    line_len_ = len_;
    if (line_len_ > 0 && buf_[line_len_ - 1] == '\r') --line_len_;
    if (line_len_ > kMaxLine) too_long_ = true;
    len_ = 0;
    overflow_ = false;
    return true;
  }

  const char* line() const { return buf_; }
  uint8_t length() const { return line_len_; }
  bool too_long() const { return too_long_; }
  void clear() { len_ = 0; overflow_ = false; }

 private:
  char buf_[kMaxLine + 1];
  uint8_t len_;
  uint8_t line_len_ = 0;
  bool overflow_;
  bool too_long_ = false;
};

// ---------------------------------------------------------------------------------------
// Commands.

enum CmdId : uint8_t {
  kCmdNone = 0,
  kCmdVer, kCmdK, kCmdNbar, kCmdRef, kCmdMode, kCmdVolt,
  kCmdLimV, kCmdLimTh, kCmdLimWdg, kCmdLimEcho,
  kCmdCalTilt, kCmdCalPing, kCmdFilt, kCmdTel,
  kCmdStart, kCmdStop, kCmdHb, kCmdStat,
  // v1.2: controller modes
  kCmdCtrl, kCmdEst, kCmdInt, kCmdKi, kCmdLimI, kCmdObsPhi, kCmdObsGam, kCmdObsL
};

// A parsed command. err != kOk means it is refused with that code (1..4 here; 5 is decided
// by the rig's state). f[] holds float arguments, i the integer one (for OBS the flat index
// of the entry: row*4+col of PHI, row of GAM, row*2+col of L), mode the chosen word
// (MODE: Mode; EST: Est; INT: 0 off, 1 on).
struct Command {
  uint8_t id;
  uint8_t err;
  float f[4];
  int32_t i;
  uint8_t mode;
};

// A word of the line: pointer and length (bytes may be anything, NUL included).
struct Word {
  const char* p;
  uint8_t n;
};

inline bool word_is(const Word& w, const char* lit) {
  uint8_t k = 0;
  for (; lit[k] != '\0'; ++k) {
    if (k >= w.n || w.p[k] != lit[k]) return false;
  }
  return k == w.n;
}

const uint8_t kMaxWords = 6;   // K + 4 numbers, plus one to detect "too many"

// Split at every ' ' (so empty words appear). Returns the word count, capped at kMaxWords.
inline uint8_t split_words(const char* s, uint8_t n, Word* w) {
  uint8_t count = 0;
  uint8_t start = 0;
  for (uint8_t i = 0; i <= n; ++i) {
    if (i == n || s[i] == ' ') {
      if (count < kMaxWords) {
        w[count].p = s + start;
        w[count].n = (uint8_t)(i - start);
      }
      if (count < kMaxWords) ++count;
      start = (uint8_t)(i + 1);
    }
  }
  return count;
}

// Ranges of the number arguments, checked on the number as written (number.h) and on the
// float the rig keeps (PROTOCOL.md "Numbers and ranges").
enum Range : uint8_t {
  kRangeGain,    // |v| <= 100000: K, NBAR, KI, OBS entries
  kRangeRef,     // |v| <= 0.5 m
  kRangeVolt,    // |v| <= 12 V
  kRangeFilt,    // 0 <= v < 1
  kRangeVlim,    // 0 < v <= 12 V: LIM V, LIM I
  kRangeThlim    // 0 < v <= 1.5 rad
};

inline bool in_range(const Number& x, uint8_t r) {
  switch (r) {
    case kRangeGain: return within_abs(x, 1, 5);
    case kRangeRef: return within_abs(x, 5, -1);
    case kRangeVolt: return within_abs(x, 12, 0);
    case kRangeFilt: return (!x.neg || is_zero(x)) && cmp_magnitude(x, 1, 0) < 0 && x.v < 1.0f;
    case kRangeVlim: return positive_upto(x, 12, 0);
    default: return positive_upto(x, 15, -1);
  }
}

namespace detail {

inline uint8_t int_arg(const Word& w, int32_t lo, int32_t hi, int32_t* out) {
  if (!parse_int(w.p, w.n, out)) return kErrBadArg;
  return (*out < lo || *out > hi) ? (uint8_t)kErrRange : (uint8_t)kOk;
}

// n number words into c->f[], then their range: syntax errors (2) before range errors (3).
inline void num_args(const Word* w, uint8_t n, uint8_t range, Command* c) {
  Number x[4];
  for (uint8_t k = 0; k < n; ++k) {
    if (!parse_number(w[k].p, w[k].n, &x[k])) {
      c->err = kErrBadArg;
      return;
    }
    c->f[k] = x[k].v;
  }
  for (uint8_t k = 0; k < n; ++k) {
    if (!in_range(x[k], range)) c->err = kErrRange;
  }
}

// The index of w among the n words of `names`, or n when it is none of them.
inline uint8_t choice(const Word& w, const char* const* names, uint8_t n) {
  uint8_t k = 0;
  while (k < n && !word_is(w, names[k])) ++k;
  return k;
}

}  // namespace detail

// Parse one line (terminator removed). Never fails to return: bad lines come back with err.
inline Command parse_command(const char* s, uint8_t n) {
  Command c;
  c.id = kCmdNone;
  c.err = kOk;
  c.f[0] = c.f[1] = c.f[2] = c.f[3] = 0.0f;
  c.i = 0;
  c.mode = 0;
  Word w[kMaxWords];
  uint8_t nw = split_words(s, n, w);
  const Word& kw = w[0];
  uint8_t nargs = (uint8_t)(nw - 1);

  // Keywords without arguments.
  struct Plain {
    const char* name;
    uint8_t id;
  };
  static const Plain kPlain[] = {{"VER", kCmdVer}, {"START", kCmdStart}, {"STOP", kCmdStop},
                                 {"HB", kCmdHb}, {"STAT", kCmdStat}, {"CTRL", kCmdCtrl}};
  for (uint8_t k = 0; k < sizeof(kPlain) / sizeof(kPlain[0]); ++k) {
    if (word_is(kw, kPlain[k].name)) {
      c.id = kPlain[k].id;
      if (nargs != 0) c.err = kErrBadArg;
      return c;
    }
  }

  if (word_is(kw, "K")) {
    c.id = kCmdK;
    if (nargs != 4) {
      c.err = kErrBadArg;
    } else {
      detail::num_args(w + 1, 4, kRangeGain, &c);
    }
    return c;
  }

  // One-number keywords.
  struct One {
    const char* name;
    uint8_t id;
    uint8_t range;
  };
  static const One kOne[] = {{"NBAR", kCmdNbar, kRangeGain}, {"REF", kCmdRef, kRangeRef},
                             {"VOLT", kCmdVolt, kRangeVolt}, {"FILT", kCmdFilt, kRangeFilt},
                             {"KI", kCmdKi, kRangeGain}};
  for (uint8_t k = 0; k < sizeof(kOne) / sizeof(kOne[0]); ++k) {
    if (word_is(kw, kOne[k].name)) {
      c.id = kOne[k].id;
      if (nargs != 1) {
        c.err = kErrBadArg;
      } else {
        detail::num_args(w + 1, 1, kOne[k].range, &c);
      }
      return c;
    }
  }
  if (word_is(kw, "TEL")) {
    c.id = kCmdTel;
    c.err = (nargs != 1) ? (uint8_t)kErrBadArg : detail::int_arg(w[1], 0, 100, &c.i);
    return c;
  }

  // One-word choices: MODE IDLE|CL|OL, EST FD|OBS, INT OFF|ON.
  static const char* const kModes[] = {"IDLE", "CL", "OL"};
  static const char* const kEsts[] = {"FD", "OBS"};
  static const char* const kInts[] = {"OFF", "ON"};
  struct Choice {
    const char* name;
    uint8_t id;
    const char* const* words;
    uint8_t n;
  };
  static const Choice kChoice[] = {{"MODE", kCmdMode, kModes, 3}, {"EST", kCmdEst, kEsts, 2},
                                   {"INT", kCmdInt, kInts, 2}};
  for (uint8_t k = 0; k < sizeof(kChoice) / sizeof(kChoice[0]); ++k) {
    if (word_is(kw, kChoice[k].name)) {
      c.id = kChoice[k].id;
      c.mode = (nargs == 1) ? detail::choice(w[1], kChoice[k].words, kChoice[k].n)
                            : kChoice[k].n;
      if (c.mode >= kChoice[k].n) c.err = kErrBadArg;
      return c;
    }
  }

  // Two-word keywords: LIM V|TH|I|WDG|ECHO x, CAL TILT|PING x.
  bool lim = word_is(kw, "LIM");
  if (lim || word_is(kw, "CAL")) {
    c.id = lim ? kCmdLimV : kCmdCalTilt;   // provisional, refined below
    if (nargs != 2) {
      c.err = kErrBadArg;
      return c;
    }
    const Word& sub = w[1];
    const Word& arg = w[2];
    if (lim && (word_is(sub, "V") || word_is(sub, "TH") || word_is(sub, "I"))) {
      c.id = word_is(sub, "V") ? kCmdLimV : word_is(sub, "TH") ? kCmdLimTh : kCmdLimI;
      detail::num_args(&arg, 1, c.id == kCmdLimTh ? kRangeThlim : kRangeVlim, &c);
      return c;
    }
    if (lim && word_is(sub, "WDG")) {
      c.id = kCmdLimWdg;
      c.err = detail::int_arg(arg, 20, 10000, &c.i);
      return c;
    }
    if (lim && word_is(sub, "ECHO")) {
      c.id = kCmdLimEcho;
      c.err = detail::int_arg(arg, 200, 18500, &c.i);
      return c;
    }
    if (!lim && word_is(sub, "TILT")) {
      c.id = kCmdCalTilt;
      c.err = detail::int_arg(arg, 0, 5000, &c.i);
      return c;
    }
    if (!lim && word_is(sub, "PING")) {
      c.id = kCmdCalPing;
      c.err = detail::int_arg(arg, 20, 3000, &c.i);
      return c;
    }
    c.err = kErrBadArg;
    return c;
  }

  // The observer's matrices, one entry a line: OBS PHI i j v, OBS GAM i v, OBS L i j v.
  if (word_is(kw, "OBS")) {
    c.id = kCmdObsPhi;   // provisional
    uint8_t nidx = 0;    // index words after the matrix name
    uint8_t cols = 1;
    if (nargs >= 1 && word_is(w[1], "PHI")) {
      nidx = 2;
      cols = 4;
    } else if (nargs >= 1 && word_is(w[1], "GAM")) {
      c.id = kCmdObsGam;
      nidx = 1;
    } else if (nargs >= 1 && word_is(w[1], "L")) {
      c.id = kCmdObsL;
      nidx = 2;
      cols = 2;
    }
    if (nidx == 0 || nargs != nidx + 2) {
      c.err = kErrBadArg;
      return c;
    }
    int32_t idx[2] = {0, 0};
    uint8_t ierr = kOk;
    for (uint8_t k = 0; k < nidx; ++k) {
      uint8_t e = detail::int_arg(w[2 + k], 0, k == 0 ? 3 : (int32_t)(cols - 1), &idx[k]);
      if (e == kErrBadArg) {
        c.err = kErrBadArg;
        return c;
      }
      if (e != kOk) ierr = e;
    }
    detail::num_args(&w[2 + nidx], 1, kRangeGain, &c);
    if (c.err == kOk) c.err = ierr;
    if (c.err == kOk) c.i = idx[0] * cols + idx[1];   // only in range: idx may be saturated
    return c;
  }

  c.err = kErrUnknown;
  return c;
}

// ---------------------------------------------------------------------------------------
// Reply text.

// Append the decimal digits of v at p; returns the new end.
inline char* put_u32(char* p, uint32_t v) {
  char tmp[10];
  uint8_t k = 0;
  do {
    tmp[k++] = (char)('0' + (uint8_t)(v % 10u));
    v /= 10u;
  } while (v != 0);
  while (k > 0) *p++ = tmp[--k];
  return p;
}

inline char* put_str(char* p, const char* s) {
  while (*s) *p++ = *s++;
  return p;
}

// "ERR <code> <text>" for codes 1..4 (code 5 carries its own text).
inline const char* err_text(uint8_t code) {
  switch (code) {
    case kErrUnknown: return "ERR 1 unknown command";
    case kErrBadArg: return "ERR 2 bad argument";
    case kErrRange: return "ERR 3 out of range";
    case kErrTooLong: return "ERR 4 line too long";
    default: return "ERR 5 refused";
  }
}

}  // namespace bbrig

#endif  // BBLAB_PARSER_H
