// core_repl.cpp - drive the firmware core (firmware/bblab_rig/rig_core.h) from stdin.
//
// Host-only test tool: tests/test_firmware_core.py compiles it with g++ (ASan/UBSan) and talks
// to it through pipes. One directive per input line; every output line starts with a tag.
//
//   L <text>            feed <text> + '\n' at the current time      -> R <reply> per reply
//   X <hex>             feed raw bytes (hex pairs) at the current time -> R <reply> per reply
//   T <now_us>          set the board time used by L and X
//   S <now> <adc> <echo>  one control step                          -> S duty=.. rev=.. u=..
//                       flags=.. fault=.. x=.. xd=.. th=.. thd=.. ui=..  (+ F <frame> if sent)
//   P                   core.prepare() (the sketch's call while the ADC converts)
//   D <now_us>          scheduler: is a step due?                    -> D 0|1
//   E <duration_us>     the step took this long
//   C <hex>             CRC-8 of the bytes                           -> C <decimal>
//   F seq t adc echo xm thm x xd th thd u flags   encode a frame      -> F <frame bytes>
//   Q                   state                                        -> Q armed=.. faults=..
//   Z                   reset the core (power-on state)
//   # <text>            echo (synchronisation)                       -> # <text>
// A frame is printed as "F " followed by its 54 bytes (its own '\n' ends the line).
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rig_core.h"

using namespace bbrig;

static Core core;
static uint32_t now_us = 0;

static void drain_replies() {
  TxQueue<kTxQueue>& q = core.tx();
  while (!q.empty()) {
    const char* p;
    uint8_t n = q.front(&p);
    fwrite(p, 1, n, stdout);
    q.pop(n);
  }
}

// Replies go out whole lines at a time; prefix each with "R ".
static void feed(const uint8_t* b, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (!core.can_rx()) {
      fprintf(stderr, "reply queue full\n");
      exit(3);
    }
    if (core.rx(b[i], now_us)) {
      fputs("R ", stdout);
      drain_replies();
    }
  }
}

static int hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

static size_t parse_hex(const char* s, uint8_t* out, size_t cap) {
  size_t n = 0;
  while (s[0] && s[1] && n < cap) {
    int hi = hexval(s[0]), lo = hexval(s[1]);
    if (hi < 0 || lo < 0) break;
    out[n++] = (uint8_t)(hi * 16 + lo);
    s += 2;
  }
  return n;
}

int main() {
  static char line[1 << 16];
  static uint8_t bytes[1 << 15];
  while (fgets(line, sizeof line, stdin)) {
    size_t len = strlen(line);
    if (len && line[len - 1] == '\n') line[--len] = '\0';
    const char* arg = len > 2 ? line + 2 : "";
    switch (line[0]) {
      case 'L': {
        size_t n = strlen(arg);
        memcpy(bytes, arg, n);
        bytes[n++] = '\n';
        feed(bytes, n);
        break;
      }
      case 'X': feed(bytes, parse_hex(arg, bytes, sizeof bytes)); break;
      case 'T': now_us = (uint32_t)strtoul(arg, nullptr, 10); break;
      case 'S': {
        unsigned long t, adc, echo;
        if (sscanf(arg, "%lu %lu %lu", &t, &adc, &echo) != 3) return 2;
        StepOut o;
        core.step((uint32_t)t, (uint16_t)adc, (uint16_t)echo, &o);
        const Estimator& e = core.estimate();
        printf("S duty=%u rev=%d u=%.9g flags=%u fault=%u x=%.9g xd=%.9g th=%.9g thd=%.9g "
               "ui=%.9g\n",
               o.duty, o.reverse ? 1 : 0, (double)o.u, o.flags, o.fault, (double)e.x,
               (double)e.xd, (double)e.th, (double)e.thd, (double)core.integral_term());
        if (o.frame_queued) {   // the queue holds only this frame: replies went out already
          fputs("F ", stdout);
          drain_replies();
        }
        break;
      }
      case 'P': core.prepare(); break;
      case 'D': printf("D %d\n", core.due((uint32_t)strtoul(arg, nullptr, 10)) ? 1 : 0); break;
      case 'E': core.step_done((uint32_t)strtoul(arg, nullptr, 10)); break;
      case 'C': {
        size_t n = parse_hex(arg, bytes, sizeof bytes);
        printf("C %u\n", crc8(bytes, (uint16_t)n));
        break;
      }
      case 'F': {
        unsigned long v[12];
        if (sscanf(arg, "%lu %lu %lu %lu %ld %ld %ld %ld %ld %ld %ld %lu", &v[0], &v[1], &v[2],
                   &v[3], (long*)&v[4], (long*)&v[5], (long*)&v[6], (long*)&v[7], (long*)&v[8],
                   (long*)&v[9], (long*)&v[10], &v[11]) != 12)
          return 2;
        Frame f;
        f.seq = (uint16_t)v[0];
        f.t_us = (uint32_t)v[1];
        f.adc = (uint16_t)v[2];
        f.echo_us = (uint16_t)v[3];
        f.xm = (int16_t)(long)v[4];
        f.thm = (int16_t)(long)v[5];
        f.x = (int16_t)(long)v[6];
        f.xd = (int16_t)(long)v[7];
        f.th = (int16_t)(long)v[8];
        f.thd = (int16_t)(long)v[9];
        f.u = (int16_t)(long)v[10];
        f.flags = (uint8_t)v[11];
        char out[kFrameLen];
        uint8_t n = encode_frame(f, out);
        fputs("F ", stdout);
        fwrite(out, 1, n, stdout);
        break;
      }
      case 'Q': {
        const Settings& s = core.settings();
        const Stats& st = core.stats();
        printf("Q armed=%d faults=%u flags=%u mode=%u ovr=%lu maxus=%lu rxerr=%lu frames=%lu "
               "k=%.9g,%.9g,%.9g,%.9g nbar=%.9g ref=%.9g volt=%.9g vlim=%.9g thlim=%.9g "
               "alpha=%.9g wdg=%u echo=%u tilt=%u ping=%u tel=%u est=%u int=%d ki=%.9g "
               "ilim=%.9g\n",
               core.armed() ? 1 : 0, core.faults(), core.flags(), s.mode, (unsigned long)st.ovr,
               (unsigned long)st.maxus, (unsigned long)st.rxerr, (unsigned long)st.frames,
               (double)s.gains.k[0], (double)s.gains.k[1], (double)s.gains.k[2],
               (double)s.gains.k[3], (double)s.gains.nbar, (double)s.ref_m, (double)s.volt_v,
               (double)s.v_lim, (double)s.th_lim, (double)s.alpha, s.wdg_ms, s.echo_max_us,
               s.cal_tilt_mv, s.cal_ping_mm, s.tel_n, s.est, s.integral ? 1 : 0, (double)s.ki,
               (double)s.i_lim);
        break;
      }
      case 'Z': core.reset(); now_us = 0; break;
      case '#': printf("# %s\n", arg); break;
      default: fprintf(stderr, "bad directive: %s\n", line); return 2;
    }
    fflush(stdout);
  }
  return 0;
}
