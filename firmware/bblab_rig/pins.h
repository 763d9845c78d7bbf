/* pins.h - the ONE pinout header of the reference sketch (Arduino Uno + motor shield).
 *
 * Plain C preprocessor numbers, no Arduino headers, so a C harness (simavr) can include it
 * too. Pick the shield with -DBBLAB_SHIELD=BBLAB_SHIELD_ARDUMOTO (or edit the default).
 *
 * Arduino Motor Shield R3 (default), channel A drives the beam motor:
 *   D3  PWM A    (OC2B: Timer2, phase-correct, 490 Hz; analogWrite)
 *   D12 DIR A    (high for u < 0)
 *   D9  BRAKE A  (held LOW: brake released; PWM 0 lets the motor coast)
 *   A0  SNS A    current sense (A1 SNS B): taken by the shield, so NOT the tilt sensor
 *   D8/D11/D13 are BRAKE B / PWM B / DIR B, also taken.
 * SparkFun Ardumoto, channel A:
 *   D3  PWM A, D2 DIR A (no brake pin); D4/D11 are channel B.
 * Both shields:
 *   D7  PING))) signal (trigger and echo on one wire): PD7, pin-change interrupt PCINT23.
 *       Free on both shields (D8, the other input-capture-free choice, is BRAKE B on the R3).
 *   A2  SCA100T-D02 tilt output (ADC channel 2): free on both; on the R3 shield it is the
 *       white TinkerKit IN2 connector (signal, 5 V, GND).
 *   D6  timing probe: high for the duration of each control step (scope or simavr).
 *   D0/D1 USB serial.
 * Timer1 is taken over as a free-running 0.5 µs clock to time the PING echo, so
 * analogWrite() on D9/D10, Servo and tone() are not available.
 *
 * Uno port map, for harnesses: D0..D7 = PD0..PD7, D8..D13 = PB0..PB5, A0..A5 = PC0..PC5.
 */
#ifndef BBLAB_PINS_H
#define BBLAB_PINS_H

#define BBLAB_SHIELD_R3 1
#define BBLAB_SHIELD_ARDUMOTO 2

#ifndef BBLAB_SHIELD
#define BBLAB_SHIELD BBLAB_SHIELD_R3
#endif

#if BBLAB_SHIELD == BBLAB_SHIELD_R3
#define BBLAB_PIN_PWM 3          /* PD3, OC2B */
#define BBLAB_PWM_PORT 'D'
#define BBLAB_PWM_BIT 3
#define BBLAB_PIN_DIR 12         /* PB4 */
#define BBLAB_DIR_PORT 'B'
#define BBLAB_DIR_BIT 4
#define BBLAB_PIN_BRAKE 9        /* PB1, held low */
#elif BBLAB_SHIELD == BBLAB_SHIELD_ARDUMOTO
#define BBLAB_PIN_PWM 3          /* PD3, OC2B */
#define BBLAB_PWM_PORT 'D'
#define BBLAB_PWM_BIT 3
#define BBLAB_PIN_DIR 2          /* PD2 */
#define BBLAB_DIR_PORT 'D'
#define BBLAB_DIR_BIT 2
#define BBLAB_PIN_BRAKE (-1)     /* none */
#else
#error "BBLAB_SHIELD must be BBLAB_SHIELD_R3 or BBLAB_SHIELD_ARDUMOTO"
#endif

#define BBLAB_PIN_PING 7         /* PD7, PCINT23 */
#define BBLAB_PING_PORT 'D'
#define BBLAB_PING_BIT 7
#define BBLAB_TILT_ADC 2         /* A2, ADC channel 2 */
#define BBLAB_PIN_PROBE 6        /* PD6 */
#define BBLAB_PROBE_PORT 'D'
#define BBLAB_PROBE_BIT 6

#define BBLAB_BAUD 115200

#endif /* BBLAB_PINS_H */
