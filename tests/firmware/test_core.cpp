// test_core.cpp - host unit tests of the firmware core (firmware/bblab_rig/*.h).
//
// Built and run by tests/test_firmware_core.py with
//   g++ -std=c++17 -Wall -Wextra -Werror -fsanitize=address,undefined -I firmware/bblab_rig
// Expected values come from PROTOCOL.md and hand computation, not from the code under test.
// Exit status 0 and "all N checks passed" on success; each failure prints file:line.
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "rig_core.h"

using namespace bbrig;

static int g_checks = 0;
static int g_failures = 0;

#define CHECK(cond)                                                  \
  do {                                                               \
    ++g_checks;                                                      \
    if (!(cond)) {                                                   \
      ++g_failures;                                                  \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
    }                                                                \
  } while (0)

static bool num(const char* s, float* out) { return parse_number(s, (uint8_t)strlen(s), out); }

// Feed a line (terminator added) and return the reply (without '\n').
static const char* send(Core& c, const char* line, uint32_t now = 0) {
  static char reply[256];
  size_t n = strlen(line);
  for (size_t i = 0; i < n; ++i) c.rx((uint8_t)line[i], now);
  c.rx('\n', now);
  size_t k = 0;
  TxQueue<kTxQueue>& q = c.tx();
  while (!q.empty()) {
    const char* p;
    uint8_t m = q.front(&p);
    memcpy(reply + k, p, m);
    k += m;
    q.pop(m);
  }
  if (k && reply[k - 1] == '\n') --k;
  reply[k] = '\0';
  return reply;
}

static void test_crc() {
  const char* s = "123456789";
  CHECK(crc8((const uint8_t*)s, 9) == 0xF4);   // CRC-8/SMBUS check value
  CHECK(crc8((const uint8_t*)"", 0) == 0x00);
  CHECK(crc8_update(0, 0x80) == 0x89);         // worked by hand, bit by bit
  for (unsigned crc = 0; crc < 256; ++crc) {   // the nibble table equals the bitwise CRC
    for (unsigned b = 0; b < 256; ++b) {
      if (crc8_update((uint8_t)crc, (uint8_t)b) != crc8_update_bitwise((uint8_t)crc, (uint8_t)b)) {
        CHECK(false);
        crc = b = 256;
      }
    }
  }
}

static void test_hex_and_rounding() {
  char b[9] = {0};
  put_hex(b, 0xBEEFu, 4);
  CHECK(memcmp(b, "BEEF", 4) == 0);
  put_hex(b, 0xFFFF8300u, 8);
  CHECK(memcmp(b, "FFFF8300", 8) == 0);
  CHECK(round_i16(2.5f) == 3);
  CHECK(round_i16(-2.5f) == -3);
  CHECK(round_i16(2.4999998f) == 2);
  CHECK(round_i16(0.49999997f) == 0);          // the classic v + 0.5 trap
  CHECK(round_i16(-0.49999997f) == 0);
  CHECK(round_i16(40000.0f) == 32767);
  CHECK(round_i16(-40000.0f) == -32768);
  CHECK(round_i16(NAN) == 0);
  CHECK(round_i16(INFINITY) == 32767 && round_i16(-INFINITY) == -32768);
  CHECK(round_i16(32767.49f) == 32767 && round_i16(-32767.5f) == -32768);
  CHECK(round_i16(-32768.4f) == -32768 && round_i16(-32768.6f) == -32768);
  CHECK(round_i16(32767.5f) == 32767);
  CHECK(wire_u(-12.0f) == -12000);
  CHECK(wire_thd(-0.005f) == -5);
}

static void test_numbers() {
  float v = 0;
  CHECK(num("12", &v) && v == 12.0f);
  CHECK(num("-0.0075", &v) && fabsf(v + 0.0075f) <= 1e-9f);
  CHECK(num("+0.5", &v) && v == 0.5f);
  CHECK(num("-0", &v) && v == 0.0f);
  CHECK(num("000013.9198", &v) && fabsf(v - 13.9198f) <= 2e-6f);
  CHECK(num("0.000000000000000000000000000000001", &v) && fabsf(v - 1e-33f) <= 1e-39f);
  CHECK(num("123456789012345678901234567890", &v) && fabsf(v / 1.2345679e29f - 1.0f) < 1e-6f);
  CHECK(num("3.14159265358979", &v) && fabsf(v - 3.14159265f) <= 4e-7f);
  const char* bad[] = {"", "-", "+", ".5", "5.", "1.5e-3", "1e3", "0x10", " 1", "1 ", "1..2",
                       "--1", "1-", "inf", "nan", "1,5", "١"};
  for (const char* s : bad) CHECK(!num(s, &v));
  int32_t i = 0;
  CHECK(parse_int("250", 3, &i) && i == 250);
  CHECK(parse_int("-7", 2, &i) && i == -7);
  CHECK(parse_int("99999999999999999999", 20, &i) && i == INT32_MAX);
  CHECK(!parse_int("2.5", 3, &i));
  CHECK(!parse_int("", 0, &i));
  CHECK(!parse_int("-", 1, &i));
  // the number as written, against a bound m * 10^e: digits beyond the 9th count
  Number x;
  CHECK(parse_number("12.0000000000000000001", 22, &x) && x.v == 12.0f && x.cut);
  CHECK(cmp_magnitude(x, 12, 0) == 1);        // above 12, though the float is 12
  CHECK(parse_number("12.000000000000", 15, &x) && !x.cut && cmp_magnitude(x, 12, 0) == 0);
  CHECK(parse_number("12.0000001", 10, &x) && x.v == 12.0f && cmp_magnitude(x, 12, 0) == 1);
  CHECK(parse_number("11.99999999", 11, &x) && x.v == 12.0f && cmp_magnitude(x, 12, 0) == -1);
  CHECK(parse_number("0.5", 3, &x) && cmp_magnitude(x, 5, -1) == 0);
  CHECK(parse_number("-0.50000000001", 14, &x) && x.neg && cmp_magnitude(x, 5, -1) == 1);
  CHECK(parse_number("99999999999", 11, &x) && cmp_magnitude(x, 1, 5) == 1);
  CHECK(parse_number("100000", 6, &x) && cmp_magnitude(x, 1, 5) == 0);
  CHECK(parse_number("0", 1, &x) && cmp_magnitude(x, 0, 0) == 0 && cmp_magnitude(x, 1, 0) == -1);
  CHECK(parse_number("0.00000000000000000000000000000000000001", 40, &x) &&
        cmp_magnitude(x, 1, 5) == -1 && cmp_magnitude(x, 0, 0) == 1);
  CHECK(parse_number("123456789012345678901234567890", 30, &x) && cmp_magnitude(x, 12, 0) == 1);
  // ranges: inclusive bounds as written; FILT's exclusive 1 also on the kept float
  CHECK(parse_number("0.999999999", 11, &x) && x.v == 1.0f && !in_range(x, kRangeFilt));
  CHECK(parse_number("0.99999", 7, &x) && in_range(x, kRangeFilt));
  CHECK(parse_number("-0", 2, &x) && in_range(x, kRangeFilt) && !in_range(x, kRangeVlim));
}

static void test_float_bits() {
  CHECK(abs_le(1.0f, 1.0f) && abs_le(-1.0f, 1.0f) && !abs_le(1.0000001f, 1.0f));
  CHECK(abs_le(-0.0f, 0.0f) && !abs_le(NAN, 12.0f) && !abs_le(-INFINITY, 12.0f));
  CHECK(sign_bit(-0.0f) && !sign_bit(0.0f) && sign_bit(-3.0f));
  // round_i16 on the bits against lroundf: every float of the exponents where rounding
  // happens (0.5 <= |v| < 2^16), every 3rd bit pattern, and the edges whole
  long bad = 0;
  for (uint32_t e = 120; e <= 143; ++e) {
    for (uint32_t m = 0; m < (1u << 23); m += (e >= 125 && e <= 127) || e >= 140 ? 1 : 3) {
      for (uint32_t sgn = 0; sgn < 2; ++sgn) {
        uint32_t b = (sgn << 31) | (e << 23) | m;
        float v;
        memcpy(&v, &b, 4);
        long r = lroundf(v);
        int16_t want = r > 32767 ? (int16_t)32767 : r < -32768 ? (int16_t)-32768 : (int16_t)r;
        if (round_i16(v) != want) ++bad;
      }
    }
  }
  CHECK(bad == 0);
}

static void test_observer() {
  // Phi = I + T on the position rows, Gam = (0, 0, 0, 2), L picks half of each error:
  // worked by hand below.
  ObserverGains g;
  g.clear();
  CHECK(!g.loaded());
  for (uint8_t i = 0; i < 4; ++i) g.set_phi((uint8_t)(4 * i + i), 1.0f);
  g.set_phi(1, 0.01f);
  g.set_phi(11, 0.01f);
  g.set_gam(3, 2.0f);
  g.set_l(0, 0.5f);    // L[0][0]
  g.set_l(2, 10.0f);   // L[1][0]
  g.set_l(5, 0.5f);    // L[2][1]
  g.set_l(7, 10.0f);   // L[3][1]
  CHECK(g.loaded() && g.phi_one == 0x8421u && (g.phi_zero & 0x0802u) == 0 && g.gam_zero == 0x7u);
  g.set_phi(1, 0.0f);
  CHECK((g.phi_zero & 0x2u) != 0);
  g.set_phi(1, 0.01f);
  Estimator e;
  e.observe(0.1f, 0.02f, g);                 // fresh: x^ = (x, 0, th, 0)
  CHECK(e.x == 0.1f && e.xd == 0.0f && e.th == 0.02f && e.thd == 0.0f);
  e.applied(1.0f);
  // predicted (0.1, 0, 0.02, 2); measured (0.104, 0.02): errors 0.004, 0
  e.observe(0.104f, 0.02f, g);
  CHECK(fabsf(e.x - 0.102f) < 1e-6f && fabsf(e.xd - 0.04f) < 1e-6f);
  CHECK(e.th == 0.02f && e.thd == 2.0f);
  // predict() ahead of observe() gives the same as observe() alone
  Estimator a = e, b = e;
  a.applied(-1.0f);
  b.applied(-1.0f);
  a.predict(g);
  a.observe(0.11f, 0.03f, g);
  b.observe(0.11f, 0.03f, g);
  CHECK(a.x == b.x && a.xd == b.xd && a.th == b.th && a.thd == b.thd);
}

static void test_integral() {
  CHECK(integrate(0.0f, 0.02f, 0.05f, 0.0f, 3.0f) == 0.02f * 0.05f);
  CHECK(integrate(2.99f, 10.0f, 0.05f, 0.0f, 3.0f) == 3.0f);     // clamped at LIM I
  CHECK(integrate(-2.99f, 10.0f, -0.05f, 0.0f, 3.0f) == -3.0f);
  // bumpless start: the first driven step is the plain law; the term grows after it
  Core c;
  StepOut o;
  const char* lines[] = {"K 10 0 0 0", "NBAR 10", "REF 0.05", "KI 20", "INT ON", "MODE CL",
                         "START"};
  for (const char* l : lines) CHECK(strcmp(send(c, l, 0), "OK") == 0);
  c.step(10000, 491, 2903, &o);
  float plain = 10.0f * 0.05f - 10.0f * echo_to_x(2903, 0.5f);
  CHECK(o.u == plain && c.integral_term() != 0.0f);
  float ui = c.integral_term();
  CHECK(fabsf(ui - 20.0f * 0.01f * (0.05f - echo_to_x(2903, 0.5f))) < 1e-7f);
  c.step(20000, 491, 2903, &o);
  CHECK(o.u == plain + ui);
  CHECK(strcmp(send(c, "CTRL", 20000), "CTRL est=FD int=ON ui=20") == 0);   // 2 x 0.010 V
  CHECK(strcmp(send(c, "INT OFF", 20000), "ERR 5 armed") == 0);
  CHECK(strcmp(send(c, "KI 0", 20000), "OK") == 0);                 // the term is kept
  c.step(30000, 491, 2903, &o);
  CHECK(c.integral_term() == 2 * ui || fabsf(c.integral_term() - 2 * ui) < 1e-9f);
  CHECK(strcmp(send(c, "STOP", 30000), "OK") == 0);
  CHECK(strcmp(send(c, "CTRL", 30000), "CTRL est=FD int=ON ui=0") == 0);
  CHECK(strcmp(send(c, "EST OBS", 30000), "OK") == 0);
  CHECK(strcmp(send(c, "MODE CL", 30000), "OK") == 0);
  CHECK(strcmp(send(c, "START", 30000), "ERR 5 no observer") == 0);
}

static void test_line_reader() {
  LineReader r;
  const char* s = "VER\r\n";
  bool done = false;
  for (size_t k = 0; k < strlen(s); ++k) done = r.push((uint8_t)s[k]);
  CHECK(done && r.length() == 3 && !r.too_long() && memcmp(r.line(), "VER", 3) == 0);
  // exactly 40 characters + \r\n is fine; 41 is too long, also with \r
  for (int k = 0; k < 40; ++k) r.push('A');
  r.push('\r');
  CHECK(r.push('\n') && !r.too_long() && r.length() == 40);
  for (int k = 0; k < 41; ++k) r.push('A');
  CHECK(r.push('\n') && r.too_long());
  for (int k = 0; k < 41; ++k) r.push('A');
  r.push('\r');
  CHECK(r.push('\n') && r.too_long());
  for (int k = 0; k < 1000; ++k) r.push('B');
  CHECK(r.push('\n') && r.too_long());
  CHECK(r.push('\n') && !r.too_long() && r.length() == 0);   // recovered
  // a \r in the middle stays part of the line
  r.push('A');
  r.push('\r');
  r.push('B');
  CHECK(r.push('\n') && r.length() == 3);
}

static void test_txqueue() {
  TxQueue<8> q;
  CHECK(q.push("abcdef", 6) && q.size() == 6);
  CHECK(!q.push("xyz", 3) && q.size() == 6);  // all or nothing
  q.pop(4);
  CHECK(q.push("ghij", 4) && q.size() == 6);   // wraps
  const char* p;
  uint8_t n = q.front(&p);
  CHECK(n == 4 && memcmp(p, "efgh", 4) == 0);
  q.pop(n);
  n = q.front(&p);
  CHECK(n == 2 && memcmp(p, "ij", 2) == 0);
  q.pop(n);
  CHECK(q.empty());
  // room in one piece at the back: an empty queue starts over at the front
  CHECK(q.tail_run(8) != nullptr);
  CHECK(q.push("abcde", 5));
  q.pop(3);
  CHECK(q.tail_run(4) == nullptr && q.tail_run(3) != nullptr);   // 3 to the end, 3 wrapped
  char* t = q.tail_run(3);
  memcpy(t, "xyz", 3);
  q.commit(3);
  n = q.front(&p);
  CHECK(q.size() == 5 && n == 5 && memcmp(p, "dexyz", 5) == 0);
}

static void test_pwm() {
  CHECK(pwm_duty(0.0f) == 0);
  CHECK(pwm_duty(12.0f) == 255);
  CHECK(pwm_duty(-12.0f) == 255);
  CHECK(pwm_duty(20.0f) == 255);
  CHECK(pwm_duty(1.5f) == 32);         // 31.875
  CHECK(pwm_duty(-0.75f) == 16);       // 15.9375
  CHECK(pwm_duty(2.0f / 21.25f) == 2); // exactly 2.0
  CHECK(pwm_duty(NAN) == 0);
  CHECK(pwm_reverse(-0.1f) && !pwm_reverse(0.0f) && !pwm_reverse(0.1f));
}

static void test_conversions() {
  // 1742 µs * 0.172212 mm/µs = 299.993 mm from the PING -> x = -200.007 mm
  CHECK(fabsf(echo_to_x(1742, 0.5f) - (-0.2000067f)) < 2e-6f);
  // 2400 mV is level: adc 491 -> 2399.80 mV -> asin(-0.0000978)
  CHECK(fabsf(tilt_angle(491, 2400.0f) + 9.775e-5f) < 1e-7f);
  CHECK(fabsf(tilt_angle(1023, 2400.0f) - 1.5707964f) < 1e-6f);   // clamped at +1 g
  CHECK(fabsf(tilt_angle(0, 2400.0f) + 1.5707964f) < 1e-6f);
  // 2 V/g: +0.5 g = 3400 mV -> 30 degrees
  CHECK(fabsf(tilt_angle(696, 2400.0f) - asinf((696.0f * 5000.0f / 1023.0f - 2400.0f) / 2000.0f)) < 1e-6f);
}

static void test_estimator() {
  Estimator e;
  e.update(0.1f, 0.01f, 0.5f, 50.0f);
  CHECK(e.xd == 0.0f && e.thd == 0.0f);
  e.update(0.11f, 0.012f, 0.5f, 50.0f);        // (0.01 m / 0.01 s) * 0.5 = 0.5 m/s
  CHECK(fabsf(e.xd - 0.5f) < 1e-5f && fabsf(e.thd - 0.1f) < 1e-5f);
  e.update(0.11f, 0.012f, 0.5f, 50.0f);        // 0.5*0.5 + 0.5*0
  CHECK(fabsf(e.xd - 0.25f) < 1e-5f);
  e.restart();
  e.update(0.3f, 0.0f, 0.5f, 50.0f);
  CHECK(e.xd == 0.0f);
}

static void test_safety_order() {
  SafetyInputs in;
  in.since_rx_us = 0;
  in.wdg_ms = 250;
  in.echo_us = 1742;
  in.echo_max_us = 6000;
  in.th_meas = 0.0f;
  in.th_lim = 1.0f;
  in.u = 0.0f;
  in.v_lim = 12.0f;
  CHECK(check_safety(in) == 0);
  in.u = 12.5f;
  CHECK(check_safety(in) == kFlagVlim);
  in.th_meas = -1.01f;
  CHECK(check_safety(in) == kFlagAngle);
  in.echo_us = 0;
  CHECK(check_safety(in) == kFlagBall);
  in.since_rx_us = 250001;
  CHECK(check_safety(in) == kFlagWdg);
  in.since_rx_us = 250000;                // exactly the timeout is not "more than"
  in.echo_us = 115;
  in.th_meas = 1.0f;
  in.u = NAN;
  CHECK(check_safety(in) == kFlagVlim);   // NaN never counts as within the limit
  in.u = 12.0f;
  CHECK(check_safety(in) == 0);
  in.echo_us = 114;
  CHECK(check_safety(in) == kFlagBall);
  in.echo_us = 6001;
  CHECK(check_safety(in) == kFlagBall);
}

static void test_scheduler() {
  Core c;
  CHECK(c.due(5000));                     // first call starts the schedule
  CHECK(!c.due(14999));
  CHECK(c.due(15000));
  c.step_done(800);
  CHECK(c.due(25000 + 10000));            // exactly one period late: not an overrun
  CHECK(c.stats().ovr == 0);
  CHECK(c.due(35000));                    // keeps the grid: the missed slot runs at once
  CHECK(!c.due(44999) && c.due(45000));
  CHECK(c.due(55000 + 10001));            // more than one period late
  CHECK(c.stats().ovr == 1 && (c.flags() & kFlagOvr));
  c.step_done(10001);                     // same step also ran over: still one overrun
  CHECK(c.stats().ovr == 1 && c.stats().maxus == 10001);
  CHECK(!c.due(75000) && c.due(75001));   // rescheduled from the late start
  c.step_done(10500);
  CHECK(c.stats().ovr == 2);
  // wrap-around of micros()
  Core w;
  CHECK(w.due(0xFFFFF000u));
  CHECK(!w.due(0xFFFFFFFFu));
  CHECK(w.due(0xFFFFF000u + 10000u));     // = 0x00001710 after the wrap
  CHECK(w.stats().ovr == 0);
}

static void test_telemetry_seq_and_skips() {
  Core c;
  CHECK(strcmp(send(c, "TEL 2"), "OK") == 0);
  StepOut o;
  c.step(0, 491, 1742, &o);
  CHECK(!o.has_frame && !o.frame_queued);
  c.step(10000, 491, 1742, &o);
  CHECK(o.has_frame && o.frame_queued && memcmp(o.frame, "T0000", 5) == 0);
  CHECK(o.frame[kFrameLen - 1] == '\n' && c.tx().size() == kFrameLen);
  // the queue is too full for another whole frame: it is skipped, but seq still advances
  char junk[kTxQueue] = {0};
  CHECK(c.tx().push(junk, (uint8_t)(kTxQueue - kFrameLen - kFrameLen + 1)));
  c.step(20000, 491, 1742, &o);
  c.step(30000, 491, 1742, &o);
  CHECK(o.has_frame && !o.frame_queued && memcmp(o.frame, "T0001", 5) == 0);
  CHECK(c.tx().size() == kTxQueue - kFrameLen + 1);   // unchanged: nothing partial went in
  c.tx().clear();
  c.step(40000, 491, 1742, &o);
  c.step(50000, 491, 1742, &o);
  CHECK(o.frame_queued && memcmp(o.frame, "T0002", 5) == 0);
  char frame[kFrameLen];
  memcpy(frame, o.frame, kFrameLen);   // o.frame is in the queue: valid until it is written
  c.tx().clear();
  CHECK(strcmp(send(c, "STAT"), "STAT ovr=0 maxus=0 rxerr=0 frames=2") == 0);
  // the frame carries its own CRC
  CHECK(frame[kFrameLen - 4] == '*');
  char hex[3] = {frame[kFrameLen - 3], frame[kFrameLen - 2], 0};
  unsigned crc = 0;
  sscanf(hex, "%2X", &crc);
  CHECK(crc == crc8((const uint8_t*)frame, kFrameLen - 4));
}

static void test_stat_widths() {
  Core c;
  // the longest reply must fit kMaxReply: STAT with four 10-digit counters is 71 + '\n'
  char buf[kMaxReply + 8];
  char* p = put_str(buf, "STAT ovr=");
  p = put_u32(p, 4294967295u);
  p = put_str(p, " maxus=");
  p = put_u32(p, 4294967295u);
  p = put_str(p, " rxerr=");
  p = put_u32(p, 4294967295u);
  p = put_str(p, " frames=");
  p = put_u32(p, 4294967295u);
  CHECK(p - buf + 1 == kMaxReply);
  CHECK(kFrameLen <= 63);   // HardwareSerial's 64-byte ring holds at most 63
}

static void test_arming_and_faults() {
  Core c;
  StepOut o;
  CHECK(strcmp(send(c, "MODE OL", 0), "OK") == 0);
  CHECK(strcmp(send(c, "VOLT -1.5", 0), "OK") == 0);
  CHECK(strcmp(send(c, "START", 0), "OK") == 0);
  c.step(10000, 491, 1742, &o);
  CHECK(o.duty == 32 && o.reverse && o.u == -1.5f && (o.flags & kFlagArmed) && (o.flags & kFlagOl));
  CHECK(strcmp(send(c, "VOLT 13", 15000), "ERR 3 out of range") == 0);   // |VOLT| <= 12
  CHECK(strcmp(send(c, "LIM V 1", 15000), "OK") == 0);                   // under |VOLT|
  c.step(20000, 491, 1742, &o);
  CHECK(o.duty == 0 && o.u == 0.0f && o.fault == kFlagVlim && !(o.flags & kFlagArmed));
  CHECK((o.flags & kFlagOl) && (o.flags & kFaultMask) == kFlagVlim);
  c.step(30000, 491, 0, &o);               // latched, and no new fault while disarmed
  CHECK(o.duty == 0 && o.fault == 0 && (o.flags & kFaultMask) == kFlagVlim);
  CHECK(strcmp(send(c, "VOLT 1", 35000), "OK") == 0);
  CHECK(strcmp(send(c, "START", 35000), "OK") == 0);   // START clears faults and re-arms
  CHECK(c.faults() == 0 && c.armed());
  CHECK(strcmp(send(c, "STOP", 36000), "OK") == 0);
  CHECK(!c.armed() && c.settings().mode == kModeIdle);
}

int main() {
  test_crc();
  test_hex_and_rounding();
  test_numbers();
  test_float_bits();
  test_observer();
  test_integral();
  test_line_reader();
  test_txqueue();
  test_pwm();
  test_conversions();
  test_estimator();
  test_safety_order();
  test_scheduler();
  test_telemetry_seq_and_skips();
  test_stat_widths();
  test_arming_and_faults();
  if (g_failures) {
    fprintf(stderr, "%d of %d checks failed\n", g_failures, g_checks);
    return 1;
  }
  printf("all %d checks passed\n", g_checks);
  return 0;
}
