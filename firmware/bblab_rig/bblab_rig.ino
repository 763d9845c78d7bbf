// bblab_rig.ino - reference sketch for the ball-and-beam rig (Arduino Uno + motor shield).
//
// Wire protocol: firmware/PROTOCOL.md (version 1.2). Pinout: pins.h. All rig logic (parser,
// controller, safety, telemetry) is in rig_core.h, plain C++ that is also compiled and
// tested on the host (tests/firmware/). This file only does the hardware: UART, ADC, the
// PING timing, PWM, the 100 Hz schedule and the AVR watchdog.
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>

#include "pins.h"
#include "rig_core.h"

static bbrig::Core core;

// ---- PING))): one wire; a 5 µs trigger pulse, then an echo pulse 115 µs .. 18.5 ms wide.
// Timed without blocking: Timer1 runs free at 0.5 µs per tick and the pin-change interrupt
// stamps both edges. The echo of the trigger sent at step k is used at step k+1.
enum PingState : uint8_t { kPingIdle, kPingWaitRise, kPingWaitFall, kPingDone };
// The PING holds its line low for about 750 µs after a trigger before the echo starts; an
// edge earlier than this (the line settling after we release it) is not an echo.
static const uint16_t kPingHoldoffTicks = 2 * 200;   // 200 µs in 0.5 µs ticks
static volatile uint8_t ping_state = kPingIdle;
static volatile uint16_t ping_trigger_ticks;
static volatile uint16_t ping_rise_ticks;
static volatile uint16_t ping_width_ticks;
static volatile uint8_t* ping_in;    // PINx of the PING pin
static volatile uint8_t* ping_ddr;   // DDRx
static volatile uint8_t* ping_out;   // PORTx
static uint8_t ping_mask;
static volatile uint8_t* probe_out;
static uint8_t probe_mask;

#if BBLAB_PING_PORT == 'D'
ISR(PCINT2_vect)
#elif BBLAB_PING_PORT == 'B'
ISR(PCINT0_vect)
#else
ISR(PCINT1_vect)
#endif
{
  uint16_t t = TCNT1;
  if (*ping_in & ping_mask) {
    if (ping_state == kPingWaitRise && (uint16_t)(t - ping_trigger_ticks) >= kPingHoldoffTicks) {
      ping_rise_ticks = t;
      ping_state = kPingWaitFall;
    }
  } else if (ping_state == kPingWaitFall) {
    ping_width_ticks = (uint16_t)(t - ping_rise_ticks);
    ping_state = kPingDone;
  }
}

// The echo since the last trigger, µs (0 = none, or it has not ended yet).
static uint16_t ping_take() {
  uint8_t sreg = SREG;
  cli();
  uint8_t state = ping_state;
  uint16_t ticks = ping_width_ticks;
  ping_state = kPingIdle;
  SREG = sreg;
  if (state != kPingDone) return 0;
  return (uint16_t)((ticks >> 1) + (ticks & 1u));   // 0.5 µs ticks -> µs, rounded
}

// Send a trigger pulse, unless an echo is still high (then this period has no echo).
static void ping_trigger() {
  if (*ping_in & ping_mask) return;
  volatile uint8_t* msk = digitalPinToPCMSK(BBLAB_PIN_PING);
  uint8_t sreg = SREG;
  cli();
  *msk &= (uint8_t)~ping_mask;      // our own pulse must not count as an echo
  *ping_out |= ping_mask;
  *ping_ddr |= ping_mask;           // drive high
  delayMicroseconds(5);
  *ping_out &= (uint8_t)~ping_mask;
  *ping_ddr &= (uint8_t)~ping_mask; // release: input, no pull-up; the PING drives it now
  PCIFR = _BV(digitalPinToPCICRbit(BBLAB_PIN_PING));
  *msk |= ping_mask;
  ping_trigger_ticks = TCNT1;
  ping_state = kPingWaitRise;
  SREG = sreg;
}

// Whether an echo is being timed: from the trigger until the echo ends, at most
// kPingGateTicks (past LIM ECHO's 6 ms and the hold-off; a lost echo does not hold it).
// Meanwhile no byte goes to the UART: its interrupt, running when an echo edge arrives,
// delays the pin-change interrupt that stamps the edge (up to 8 us, 1.4 mm, measured in
// firmware in the loop). The frame goes out after the echo, well before the next trigger
// unless the spool is beyond about +0.4 m.
static const uint16_t kPingGateTicks = 2 * 7000;   // 7 ms in 0.5 us ticks
static bool ping_timing() {
  uint8_t state = ping_state;
  if (state != kPingWaitRise && state != kPingWaitFall) return false;
  uint8_t sreg = SREG;
  cli();
  uint16_t since = (uint16_t)(TCNT1 - ping_trigger_ticks);
  SREG = sreg;
  return since < kPingGateTicks;
}

static void ping_setup() {
  uint8_t port = digitalPinToPort(BBLAB_PIN_PING);
  ping_in = portInputRegister(port);
  ping_ddr = portModeRegister(port);
  ping_out = portOutputRegister(port);
  ping_mask = digitalPinToBitMask(BBLAB_PIN_PING);
  pinMode(BBLAB_PIN_PING, INPUT);
  TCCR1A = 0;                       // Timer1: normal mode, clk/8 = 0.5 µs per tick
  TCCR1B = _BV(CS11);
  TCCR1C = 0;
  TIMSK1 = 0;
  *digitalPinToPCMSK(BBLAB_PIN_PING) |= ping_mask;
  PCICR |= _BV(digitalPinToPCICRbit(BBLAB_PIN_PING));
}

// ---- tilt ADC: analogRead() split in two, so the control step computes while the ADC
// converts (13 ADC clocks at 16 MHz/128 = 104 µs) instead of waiting for it.
static void adc_start() {
  ADMUX = (uint8_t)((DEFAULT << 6) | (BBLAB_TILT_ADC & 0x07));   // AVcc reference, as analogRead
  ADCSRA |= _BV(ADSC);
}

static uint16_t adc_finish() {
  while (ADCSRA & _BV(ADSC)) {
  }
  uint8_t lo = ADCL;                // ADCL first: it locks ADCH until read
  uint8_t hi = ADCH;
  return (uint16_t)((hi << 8) | lo);
}

// ---- motor: PWM duty on PWM A, direction pin high for u < 0.
// Straight to the registers (digitalWrite and analogWrite take about 250 cycles a step): the
// direction pin through its cached port and mask; a PWM on D3 (OC2B, both shields) through
// OCR2B with the timer driving the pin, which in Timer2's phase-correct mode holds it low at
// 0 and high at 255, as analogWrite does. Another PWM pin goes through analogWrite.
static volatile uint8_t* dir_out;
static uint8_t dir_mask;

static void motor_apply(uint8_t duty, bool reverse) {
  if (reverse) {
    *dir_out |= dir_mask;
  } else {
    *dir_out &= (uint8_t)~dir_mask;
  }
#if BBLAB_PIN_PWM == 3
  OCR2B = duty;
#else
  analogWrite(BBLAB_PIN_PWM, duty);
#endif
}

static void motor_setup() {
  pinMode(BBLAB_PIN_PWM, OUTPUT);
  digitalWrite(BBLAB_PIN_PWM, LOW);
  pinMode(BBLAB_PIN_DIR, OUTPUT);
  digitalWrite(BBLAB_PIN_DIR, LOW);
  dir_out = portOutputRegister(digitalPinToPort(BBLAB_PIN_DIR));
  dir_mask = digitalPinToBitMask(BBLAB_PIN_DIR);
#if BBLAB_PIN_PWM == 3
  OCR2B = 0;
  TCCR2A |= _BV(COM2B1);            // non-inverting PWM on OC2B (init() set up Timer2)
#endif
#if BBLAB_PIN_BRAKE >= 0
  pinMode(BBLAB_PIN_BRAKE, OUTPUT);
  digitalWrite(BBLAB_PIN_BRAKE, LOW);
#endif
}

// ---- serial: replies and frames are queued in the core and copied to the UART's TX buffer
// only as far as it has room (Serial.availableForWrite()), so nothing here ever waits for
// the line. At most kDrainChunk bytes per loop pass (Serial.write takes about 6 µs a byte),
// so a copy delays the start of a control step by about 50 µs at most.
static const uint8_t kDrainChunk = 8;

static void drain_tx() {
  bbrig::TxQueue<bbrig::kTxQueue>& q = core.tx();
  if (q.empty()) return;
  int room = Serial.availableForWrite();
  if (room <= 0) return;
  const char* p;
  uint8_t n = q.front(&p);
  if (n > kDrainChunk) n = kDrainChunk;
  if (n > room) n = (uint8_t)room;
  Serial.write((const uint8_t*)p, n);
  q.pop(n);
}

void setup() {
  MCUSR &= (uint8_t)~_BV(WDRF);     // after a watchdog reset without a bootloader, the
  wdt_disable();                    // watchdog would otherwise stay on at 16 ms
  motor_setup();                    // motor off first
  pinMode(BBLAB_PIN_PROBE, OUTPUT);
  probe_out = portOutputRegister(digitalPinToPort(BBLAB_PIN_PROBE));
  probe_mask = digitalPinToBitMask(BBLAB_PIN_PROBE);
  *probe_out &= (uint8_t)~probe_mask;
  ping_setup();
  Serial.begin(BBLAB_BAUD);
  char banner[40];
  uint8_t n = bbrig::Core::ready_line(banner);
  Serial.write((const uint8_t*)banner, n);
  wdt_enable(WDTO_250MS);           // a hung loop resets the board, and a reset stops the motor
}

void loop() {
  wdt_reset();
  uint32_t now = micros();
  while (core.can_rx() && Serial.available() > 0) core.rx((uint8_t)Serial.read(), now);
  if (!ping_timing()) drain_tx();

  now = micros();
  if (!core.due(now)) return;
  *probe_out |= probe_mask;         // the control step: sense, compute, actuate, encode
  uint16_t echo = ping_take();
  adc_start();
  ping_trigger();
  core.prepare();                   // the observer's prediction while the ADC converts
  uint16_t adc = adc_finish();
  bbrig::StepOut out;
  core.control(now, adc, echo, &out);
  motor_apply(out.duty, out.reverse);
  core.step_done(micros() - now);
  *probe_out &= (uint8_t)~probe_mask;
  core.report(&out);                // the frame as text (about 1 600 cycles), after the
                                    // motor is driven and outside the timed step
}
