/*
 * fil_harness.c - firmware-in-the-loop: run the rig's compiled Uno sketch in simavr, in
 * lockstep with a plant model that drives it over stdin/stdout.
 *
 *   fil_harness [options] bblab_rig.elf
 *
 * The AVR (ATmega328P, 16 MHz, VCC = AVCC = AREF = 5000 mV) runs the unmodified .elf.
 * Its UART0 is bridged to a pseudo-terminal with libsimavrparts' uart_pty; the harness
 * prints the pty it got ("PTY /dev/pts/N") and a host (bblab.rig.Rig) talks to the sketch
 * there, byte for byte as to a real Uno. The plant talks to the harness on stdin/stdout in
 * short text lines (firmware/fil/README.md has the full reference):
 *
 *   S <tilt_mV> <echo_us> <n_us>  set the sensor inputs (the echo to the cycle: µs with a
 *                                 fraction, as a real echo has), advance the AVR n_us µs
 *                                 -> P <duty> <dir> <cycle> <rx> <tx> <trig> <avg> <rise> <unread>
 *                                      <pending> <resets> <hosts>
 *   W <hex>                       queue host bytes on the simulated wire   -> OK
 *   Q                             counters and timing measurements        -> Q k=v ...
 *   B                             the host link now: bytes it has not read, bytes it wrote
 *                                 that wait for the wire, resets, hosts    -> B <unread> <pending> <resets> <hosts>
 *   Z                             zero the timing measurements             -> OK
 *   X                             exit                                     -> BYE
 *
 * Inputs: the tilt sensor's output (mV) goes to the ADC channel of --tilt; the PING))) is
 * simulated on --ping: when the sketch ends its trigger pulse, the harness waits the
 * datasheet's hold-off (750 µs) and then drives an echo pulse of the width last given by S
 * (0 = no echo). Outputs: the motor PWM duty is read from the timer registers (simavr 1.6
 * raises no PWM event for Arduino's phase-correct Timer2 on pins 3 and 11): the COMx1 bit
 * of TCCRxA selects OCRx, otherwise the pin's PORT bit gives 0 or 255. The direction is
 * the --dir pin's PORT bit.
 *
 * With --sim-tag KIND the harness tells the host that this board is simulated (protocol
 * v1.1, firmware/PROTOCOL.md): it appends " sim=KIND" to every READY and VER line the
 * sketch sends, on the host-facing stream (the pty and the --tap bytes); the firmware itself
 * is unchanged and says nothing of it.
 *
 * The motor voltage is the PWM averaged over the step: <avg> is the signed duty (-255..255)
 * weighted by the cycles each value was on the pins, so a duty the sketch writes mid-step
 * acts from that cycle on, not from the step's start or end.
 *
 * The pty is wired here, not with uart_pty_connect(), which would also point the fixed
 * /tmp/simavr-uart0 link at it: one name for every run on the machine. --link PATH makes a
 * link of the run's own, removed at exit.
 *
 * Determinism: nothing in the AVR depends on the wall clock. Host bytes, from the pty or
 * from W, enter a queue and go onto the simulated wire one byte per 10 bit times (the
 * configured baud) from a cycle timer on the simulation thread; the pty thread never
 * touches the AVR. A run driven only by S and W is bit-for-bit repeatable.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <getopt.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <fcntl.h>
#include <sys/inotify.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_extint.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_cycle_timers.h"
#include "sim_elf.h"
#include "sim_irq.h"
#include "uart_pty.h"

#define HARNESS_VERSION "1"

/* Default pins: the reference sketch's own header (firmware/bblab_rig/pins.h, found with
 * -I../bblab_rig), so harness and sketch agree; the command-line options override them. */
#if defined(__has_include)
#if __has_include("pins.h")
#include "pins.h"
#endif
#endif
#ifndef BBLAB_PIN_PWM
#define BBLAB_PIN_PWM 3
#define BBLAB_PIN_DIR 12
#define BBLAB_PIN_BRAKE 9
#define BBLAB_PIN_PING 7
#define BBLAB_TILT_ADC 2
#define BBLAB_PIN_PROBE 6
#define BBLAB_BAUD 115200
#endif

/* ---- configuration ------------------------------------------------------------------ */

static struct {
	const char *elf;
	const char *mcu;
	uint32_t freq;          /* Hz */
	int tilt_ch;            /* ADC channel of the tilt sensor (A2 -> 2) */
	int ping_pin;           /* Arduino digital pin of the PING))) SIG line */
	int pwm_pin;            /* Arduino pin of the motor PWM */
	int dir_pin;            /* Arduino pin of the motor direction */
	int brake_pin;          /* Arduino pin of the motor brake (-1: none); high = motor off */
	int probe_pin;          /* Arduino pin the sketch holds high during a control step (-1) */
	uint32_t holdoff_us;    /* PING trigger end -> echo start, µs */
	uint32_t baud;          /* simulated wire speed, for pacing host bytes */
	const char *step_symbol;/* function whose every call is timed (NULL: none) */
	int tap;                /* echo AVR TX bytes as "X <hex>" lines before each reply */
	int no_pty;             /* no uart_pty (tests of the harness alone) */
	int profile;            /* histogram of cycles per instruction address inside the probe */
	int no_reset_on_open;   /* do not reset the AVR when a host opens the pty */
	const char *sim_tag;    /* append " sim=<tag>" to READY/VER lines for the host (NULL) */
	const char *link;       /* make this symlink to the pty (NULL: none), removed at exit */
} cfg = {
	.mcu = "atmega328p", .freq = 16000000, .tilt_ch = BBLAB_TILT_ADC, .ping_pin = BBLAB_PIN_PING,
	.pwm_pin = BBLAB_PIN_PWM, .dir_pin = BBLAB_PIN_DIR, .brake_pin = BBLAB_PIN_BRAKE,
	.probe_pin = BBLAB_PIN_PROBE, .holdoff_us = 750, .baud = BBLAB_BAUD,
};

static avr_t *avr;
/* Cycles since the harness started, across resets (simavr may restart avr->cycle at 0). */
static avr_cycle_count_t cycle_base;
#define NOW() (cycle_base + avr->cycle)
static avr_cycle_count_t sim_target;   /* where the steps so far should have brought NOW() */
static FILE *out;                /* the protocol channel (the original stdout) */

static void die(const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	fprintf(stderr, "fil_harness: ");
	vfprintf(stderr, fmt, ap);
	fprintf(stderr, "\n");
	va_end(ap);
	if (out) {
		fprintf(out, "ERR fatal\n");
		fflush(out);
	}
	exit(1);
}

/* ---- Arduino Uno pin map (ATmega328P data-space addresses) -------------------------- */

typedef struct {
	char port;              /* 'B', 'C', 'D' */
	uint8_t bit;
	uint16_t r_pin, r_ddr, r_port;
} pin_t;

static int uno_pin(int n, pin_t *p)
{
	if (n >= 0 && n <= 7) {
		*p = (pin_t){'D', (uint8_t)n, 0x29, 0x2A, 0x2B};
	} else if (n >= 8 && n <= 13) {
		*p = (pin_t){'B', (uint8_t)(n - 8), 0x23, 0x24, 0x25};
	} else if (n >= 14 && n <= 19) {
		*p = (pin_t){'C', (uint8_t)(n - 14), 0x26, 0x27, 0x28};
	} else {
		return -1;
	}
	return 0;
}

/* PWM-capable pins: TCCRxA address, its COMx1 bit, OCRx (low byte) address. */
typedef struct {
	int pin;
	uint16_t r_tccra;
	uint8_t com1;
	uint16_t r_ocr;
} pwm_t;

static const pwm_t uno_pwm[] = {
	{3, 0xB0, 1 << 5, 0xB4},    /* OC2B: TCCR2A COM2B1, OCR2B */
	{11, 0xB0, 1 << 7, 0xB3},   /* OC2A: TCCR2A COM2A1, OCR2A */
	{5, 0x44, 1 << 5, 0x48},    /* OC0B: TCCR0A COM0B1, OCR0B */
	{6, 0x44, 1 << 7, 0x47},    /* OC0A: TCCR0A COM0A1, OCR0A */
	{9, 0x80, 1 << 7, 0x88},    /* OC1A: TCCR1A COM1A1, OCR1AL (8-bit PWM) */
	{10, 0x80, 1 << 5, 0x8A},   /* OC1B: TCCR1A COM1B1, OCR1BL */
};

static pin_t ping, pwm_p, dir_p, brake_p;
static const pwm_t *pwm_timer;   /* NULL: the PWM pin is driven as a digital pin */

static int port_bit(const pin_t *p) { return (avr->data[p->r_port] >> p->bit) & 1; }
static int read_duty(void);

/* The PWM as the motor sees it, averaged over each S step: the signed duty (DIR high:
 * negative) integrated over the cycles it was on the pins. */
static struct {
	int now;                 /* signed duty on the pins since .since */
	avr_cycle_count_t since, start;
	int64_t acc;             /* duty x cycles since .start */
} pwm_avg;

static int signed_duty(void);

static int read_duty(void)
{
	if (cfg.brake_pin >= 0 && port_bit(&brake_p))
		return 0;
	if (pwm_timer && (avr->data[pwm_timer->r_tccra] & pwm_timer->com1))
		return avr->data[pwm_timer->r_ocr];
	if (!((avr->data[pwm_p.r_ddr] >> pwm_p.bit) & 1))
		return 0;   /* an input pin drives nothing */
	return port_bit(&pwm_p) ? 255 : 0;
}

/* ---- host bytes: queue filled by the pty thread and by W, drained on the sim thread -- */

#define RXQ_SIZE 65536
static struct {
	pthread_mutex_t lock;
	uint8_t buf[RXQ_SIZE];
	uint32_t head, count;
	uint64_t dropped;
} rxq = {.lock = PTHREAD_MUTEX_INITIALIZER};

static void rxq_push(uint8_t b)
{
	pthread_mutex_lock(&rxq.lock);
	if (rxq.count < RXQ_SIZE) {
		rxq.buf[(rxq.head + rxq.count) % RXQ_SIZE] = b;
		rxq.count++;
	} else {
		rxq.dropped++;
	}
	pthread_mutex_unlock(&rxq.lock);
}

static int rxq_pop(uint8_t *b)
{
	int ok = 0;
	pthread_mutex_lock(&rxq.lock);
	if (rxq.count) {
		*b = rxq.buf[rxq.head];
		rxq.head = (rxq.head + 1) % RXQ_SIZE;
		rxq.count--;
		ok = 1;
	}
	pthread_mutex_unlock(&rxq.lock);
	return ok;
}

static avr_irq_t *uart_in;       /* UART0 receive input */
static int uart_xon = 1;         /* the AVR's receive FIFO has room */
static avr_cycle_count_t byte_cycles;
static uint64_t rx_bytes, tx_bytes;
static avr_cycle_count_t last_rx_cycle;

/* --tap: the host bytes that reached the UART during this step ("I <hex>") */
#define RXTAP_MAX 4096
static uint8_t rxtap_buf[RXTAP_MAX];
static size_t rxtap_len;

static void pty_pull(void);

static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	(void)value;
	(void)param;
	uart_xon = 1;
}

static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	(void)param;
	if (value)
		uart_xon = 0;
}

/* The simulated wire: one host byte per 10 bit times, and only once the sketch has
 * enabled its receiver (bytes sent earlier wait, as if the host had waited for READY). */
static avr_cycle_count_t wire_timer(struct avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)param;
	int rxen = (a->data[0xC1] >> 4) & 1;   /* UCSR0B.RXEN0 */
	uint8_t b;
	pty_pull();
	if (rxen && uart_xon && rxq_pop(&b)) {
		avr_raise_irq(uart_in, b);
		rx_bytes++;
		last_rx_cycle = cycle_base + a->cycle;
		if (cfg.tap && rxtap_len < RXTAP_MAX)
			rxtap_buf[rxtap_len++] = b;
	}
	return when + byte_cycles;
}

/* ---- AVR -> host bytes: counted, optionally tapped, and timed against the trigger --- */

#define TAP_MAX 4096
static uint8_t tap_buf[TAP_MAX];
static size_t tap_len;
static uint8_t tx_prev = '\n';   /* the byte sent before this one */

/* ---- timing measurements ------------------------------------------------------------ */

typedef struct {
	uint64_t n, sum, max, last;
} stat_t;

static void stat_add(stat_t *s, uint64_t v)
{
	s->n++;
	s->sum += v;
	s->last = v;
	if (v > s->max)
		s->max = v;
}

static stat_t st_trig_tx;        /* PING trigger -> first byte of the next frame ('T') */
static stat_t st_sym;            /* cycles inside --step-symbol, per call */
static stat_t st_period;         /* cycles between successive PING triggers */
static stat_t st_probe;          /* cycles the probe pin is high (one control step) */
static avr_cycle_count_t z_cycle;/* cycle of the last Z */

static struct {
	uint32_t addr;          /* byte address of the function, 0: not profiling */
	int inside;
	uint16_t sp;
	avr_cycle_count_t start;
} prof;

static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param);

/* ---- the PING))) -------------------------------------------------------------------- */

static struct {
	double echo_us;         /* width of the next echo, µs (0: none) */
	int driving;            /* the harness is raising the pin (ignore our own edges) */
	int trig_high;          /* the sketch drives the trigger high */
	int busy;               /* an echo is scheduled or in progress */
	double cur_echo_us;
	avr_cycle_count_t trig_cycle;
	int awaiting_frame;
	uint64_t triggers, echoes, ignored;
	avr_irq_t *irq;
} pg;

static void ping_drive(int level)
{
	pg.driving = 1;
	avr_raise_irq(pg.irq, level);
	pg.driving = 0;
}

static avr_cycle_count_t echo_end(struct avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)a;
	(void)when;
	(void)param;
	ping_drive(0);
	pg.busy = 0;
	return 0;
}

static avr_cycle_count_t echo_start(struct avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)when;
	(void)param;
	if (!(pg.cur_echo_us > 0)) {    /* nothing in range: no pulse at all */
		pg.busy = 0;
		return 0;
	}
	ping_drive(1);
	pg.echoes++;
	/* to the cycle: the sketch's timer, not the harness, rounds the width */
	avr_cycle_count_t w = (avr_cycle_count_t)(pg.cur_echo_us * (cfg.freq / 1e6) + 0.5);
	avr_cycle_timer_register(a, w ? w : 1, echo_end, NULL);
	return 0;
}

/* Every level the sketch puts on the SIG pin (PORT write, pull-up, DDR change) arrives
 * here, filtered to changes. High then low is a trigger pulse; the PING fires on its end. */
static void ping_pin_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	(void)param;
	if (pg.driving)
		return;
	if (value && !pg.trig_high) {               /* trigger pulse starts */
		pg.trig_high = 1;
		if (pg.triggers)
			stat_add(&st_period, NOW() - pg.trig_cycle);
		pg.trig_cycle = NOW();
		pg.awaiting_frame = 1;
	} else if (!value && pg.trig_high) {        /* trigger pulse ends: the PING fires */
		pg.trig_high = 0;
		pg.triggers++;
		if (pg.busy) {
			pg.ignored++;                       /* still answering the previous one */
			return;
		}
		pg.busy = 1;
		pg.cur_echo_us = pg.echo_us;
		avr_cycle_timer_register_usec(avr, cfg.holdoff_us, echo_start, NULL);
	}
}

/* The timing probe: the sketch holds it high for the whole control step. */
static struct {
	int high;
	avr_cycle_count_t rise;
} probe;

/* --profile: cycles spent at each flash word while the probe is high (a control step). */
#define FLASH_WORDS 16384
static uint32_t *hist;
static elf_firmware_t fw;

static void probe_pin_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	(void)param;
	if (value && !probe.high) {
		probe.high = 1;
		probe.rise = NOW();
	} else if (!value && probe.high) {
		probe.high = 0;
		stat_add(&st_probe, NOW() - probe.rise);
	}
}

/* The host-facing stream with --sim-tag: the AVR's bytes, with " sim=<tag>" added at the end
 * of each READY/VER line, go to the tap and to the pty (while a host has it open) from here;
 * without --sim-tag the pty is wired to the UART directly and the tap gets the raw bytes. */
static int pty_attached;
static uint8_t line_head[6];     /* first bytes of the line the AVR is sending */
static size_t line_len;
static uart_pty_t pty;

/* Bytes for the pty wait here until uart_pty's 512-byte FIFO has room: its thread may be
 * starved on a loaded machine, and that FIFO drops what does not fit. 64 KB hold about 12 s
 * of telemetry, so a slow host loses nothing (the board's USB bridge would drop bytes). */
DEFINE_FIFO(uint8_t, uart_pty_fifo);
#define HOSTQ_SIZE 65536u
static uint8_t hostq[HOSTQ_SIZE];
static uint32_t hostq_head, hostq_count;
static uint64_t hostq_lost;

/* What the host has not read yet: the backlog, uart_pty's FIFO and the pty's kernel buffer
 * (the slave's input queue, counted on our own handle of it). The kernel hands bytes written
 * to the master on to the slave's queue later, from a worker thread: on a loaded machine they
 * can be in neither for a second or more, invisible to FIONREAD and to the host alike. So the
 * bytes sent since the host last read (an IN_ACCESS event on the pty's node: a read() that
 * returned bytes) count too: the host has not read those either, wherever they are. Bytes
 * the host threw away unread (tcflush, pyserial's reset_input_buffer) would count for ever:
 * after UNSEEN_S of wall time without a read, those not in FIONREAD are taken as gone. */
#define UNSEEN_S 5.0
static int slave_fd = -1;        /* our own handle on the slave, to flush what it holds */
static int read_watch;           /* IN_ACCESS is watched: since_read counts */
static uint32_t since_read;      /* bytes sent to the host since its last read */
static double since_mark;        /* wall time (s) since_read last started from 0 */
static int hosts;                /* hosts that have the pty open */

static double wall_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void host_read_seen(void)
{
	since_read = 0;
	since_mark = wall_s();
}

static uint32_t host_unread(void)
{
	if (cfg.no_pty)
		return 0;
	uint32_t n = hostq_count + (uint32_t)uart_pty_fifo_get_read_size(&pty.pty.in);
	int k = 0;
	if (slave_fd >= 0 && ioctl(slave_fd, FIONREAD, &k) == 0 && k > 0)
		n += (uint32_t)k;
	if (read_watch && since_read > n) {
		if (wall_s() - since_mark > UNSEEN_S)
			host_read_seen();
		else
			n = since_read;
	}
	return n;
}

/* Host bytes uart_pty's thread read from the pty wait in its FIFO (it would hand them on
 * only from the xon hook that uart_pty_connect registers); move them to our queue, on the
 * simulation thread, the FIFO's one reader. */
static void pty_pull(void)
{
	if (cfg.no_pty)
		return;
	while (!uart_pty_fifo_isempty(&pty.pty.out))
		rxq_push(uart_pty_fifo_read(&pty.pty.out));
}

/* Host bytes not on the wire yet: in our queue, and in uart_pty's FIFO. */
static uint32_t host_pending(void)
{
	pty_pull();
	pthread_mutex_lock(&rxq.lock);
	uint32_t n = rxq.count;
	pthread_mutex_unlock(&rxq.lock);
	return n;
}

static void host_drain(void)
{
	while (hostq_count && !uart_pty_fifo_isfull(&pty.pty.in)) {
		uint8_t b = hostq[hostq_head];
		hostq_head = (hostq_head + 1) % HOSTQ_SIZE;
		hostq_count--;
		avr_raise_irq(pty.irq + IRQ_UART_PTY_BYTE_IN, b);
	}
}

static void host_put(uint8_t b)
{
	if (cfg.tap && tap_len < TAP_MAX)
		tap_buf[tap_len++] = b;
	if (!pty_attached)
		return;
	if (hostq_count < HOSTQ_SIZE)
		hostq[(hostq_head + hostq_count++) % HOSTQ_SIZE] = b;
	else
		hostq_lost++;
	since_read++;
	host_drain();
}

static void host_tagged(uint8_t b)
{
	if (b == '\n') {
		int hello = (line_len >= 4 && memcmp(line_head, "VER ", 4) == 0) ||
		            (line_len >= 6 && memcmp(line_head, "READY ", 6) == 0);
		if (hello) {
			host_put(' ');
			for (const char *p = "sim="; *p; p++)
				host_put((uint8_t)*p);
			for (const char *p = cfg.sim_tag; *p; p++)
				host_put((uint8_t)*p);
		}
		line_len = 0;
	} else if (line_len < sizeof(line_head)) {
		line_head[line_len++] = b;
	} else {
		line_len = sizeof(line_head) + 1;   /* past the head: nothing more to look at */
	}
	host_put(b);
}

static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	(void)param;
	tx_bytes++;
	if (!cfg.sim_tag && hosts > 0)
		since_read++;            /* wired straight to uart_pty: counted here */
	if (cfg.sim_tag)
		host_tagged((uint8_t)value);
	else if (cfg.tap && tap_len < TAP_MAX)
		tap_buf[tap_len++] = (uint8_t)value;
	if (pg.awaiting_frame && value == 'T' && tx_prev == '\n') {   /* a frame starts a line */
		pg.awaiting_frame = 0;
		stat_add(&st_trig_tx, NOW() - pg.trig_cycle);
	}
	tx_prev = (uint8_t)value;
}

/* ---- running ------------------------------------------------------------------------ */

static void internal_reset(avr_cycle_count_t before);

static int signed_duty(void)
{
	int d = read_duty();
	return port_bit(&dir_p) ? -d : d;
}

static void pwm_track(void)
{
	int d = signed_duty();
	if (d != pwm_avg.now) {
		avr_cycle_count_t t = NOW();
		pwm_avg.acc += (int64_t)pwm_avg.now * (int64_t)(t - pwm_avg.since);
		pwm_avg.since = t;
		pwm_avg.now = d;
	}
}

static void run_until(avr_cycle_count_t target)
{
	while (NOW() < target) {
		avr_flashaddr_t pc = avr->pc;
		avr_cycle_count_t before = avr->cycle;
		int state = avr_run(avr);
		pwm_track();
		if (avr->pc == 0 && pc != 0) {          /* the AVR reset itself */
			internal_reset(cycle_base + before);
			continue;
		}
		if (hist && probe.high && pc / 2 < FLASH_WORDS)
			hist[pc / 2] += (uint32_t)(avr->cycle - before);
		if (state == cpu_Done || state == cpu_Crashed)
			die("the AVR stopped (state %d) at cycle %llu, pc 0x%04x", state,
			    (unsigned long long)NOW(), avr->pc);
		if (prof.addr) {
			uint16_t sp = (uint16_t)(avr->data[R_SPL] | (avr->data[R_SPH] << 8));
			if (!prof.inside) {
				if (avr->pc == prof.addr) {
					prof.inside = 1;
					prof.sp = sp;
					prof.start = NOW();
				}
			} else if (sp > prof.sp) {          /* returned */
				prof.inside = 0;
				stat_add(&st_sym, NOW() - prof.start);
			}
		}
	}
}

/* The sketch never sleeps, but if it does, advance simulated time only (simavr's default
 * would usleep() the wall clock). */
static void no_wall_sleep(avr_t *a, avr_cycle_count_t how_long)
{
	(void)a;
	(void)how_long;
}

static void find_step_symbol(elf_firmware_t *f)
{
	if (!cfg.step_symbol)
		return;
	const avr_symbol_t *hit = NULL;
	int nhit = 0;
	for (uint32_t i = 0; i < f->symbolcount; i++) {
		const avr_symbol_t *s = f->symbol[i];
		if (strcmp(s->symbol, cfg.step_symbol) == 0) {
			hit = s;
			nhit = 1;
			break;
		}
		if (strstr(s->symbol, cfg.step_symbol)) {
			if (!hit || s->addr != hit->addr)
				nhit++;
			hit = s;
		}
	}
	if (nhit == 1 && hit->addr < 0x10000) {
		prof.addr = hit->addr;
		fprintf(stderr, "fil_harness: timing %s at 0x%04x\n", hit->symbol, hit->addr);
	} else {
		fprintf(stderr, "fil_harness: step symbol '%s' %s; symbol timing off\n",
		        cfg.step_symbol, nhit ? "is ambiguous" : "not found");
	}
}

/* What a reset of the AVR (and its IO modules) undoes; run after load and every reset. */
static void after_reset(void)
{
	/* INT0/INT1 (pins 2, 3): without this simavr re-raises a low-level interrupt on every
	 * instruction while the pin is low, about 3x slower. */
	avr_extint_set_strict_lvl_trig(avr, 0, 0);
	avr_extint_set_strict_lvl_trig(avr, 1, 0);
	/* no console echo of the UART, and no usleep() when the sketch polls it */
	uint32_t flags = 0;
	avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
	flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
	avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
	avr_cycle_timer_cancel(avr, wire_timer, NULL);
	avr_cycle_timer_register(avr, byte_cycles, wire_timer, NULL);
}

/* Reset the board, as the Uno's DTR auto-reset does when a host opens the port: host bytes
 * in flight are lost, the PING goes quiet, and the sketch boots and prints READY again. */
static uint64_t resets;

/* Harness state that a reset of the board ends: the PING and probe edges in flight, the
 * host bytes on the wire. */
static void forget_board_state(void)
{
	avr_cycle_timer_cancel(avr, echo_start, NULL);
	avr_cycle_timer_cancel(avr, echo_end, NULL);
	if (pg.irq->value)
		ping_drive(0);
	pg.busy = pg.trig_high = pg.awaiting_frame = 0;
	probe.high = 0;
	prof.inside = 0;
	pthread_mutex_lock(&rxq.lock);
	rxq.count = 0;
	pthread_mutex_unlock(&rxq.lock);
	uart_xon = 1;
	tx_prev = '\n';
	line_len = 0;
}

static void board_reset(void)
{
	avr_cycle_count_t before = NOW();
	forget_board_state();
	avr_reset(avr);
	if (avr->cycle < before - cycle_base)   /* this simavr restarts its cycle count */
		cycle_base = before - avr->cycle;
	after_reset();
	resets++;
}

/* The sketch reset itself (AVR watchdog, or a jump to 0): simavr ran avr_reset() inside
 * avr_run(). Keep time monotonic and redo what a reset undoes. */
static void internal_reset(avr_cycle_count_t before)
{
	if (cycle_base + avr->cycle < before)
		cycle_base = before - avr->cycle;
	forget_board_state();
	after_reset();
	resets++;
}

/* The host side of the pty. A host opening /dev/pts/N shows up as an IN_OPEN event on the
 * node, its close as IN_CLOSE_*. While no host has it open, the AVR's output is dropped (as
 * a USB serial port with nobody listening drops it), so a host never reads a stale READY;
 * when the first host opens it, the AVR is reset, as the Uno's DTR auto-reset does. */
static int open_watch = -1;
static avr_irq_t *uart_out_irq;

static void host_attach(int attach)
{
	hostq_count = 0;         /* a host that (re)opens the port gets no stale bytes */
	host_read_seen();
	if (attach) {
		tcflush(slave_fd, TCIFLUSH);
		if (cfg.sim_tag)
			pty_attached = 1;
		else
			avr_connect_irq(uart_out_irq, pty.irq + IRQ_UART_PTY_BYTE_IN);
		if (!cfg.no_reset_on_open)
			board_reset();
	} else if (cfg.sim_tag) {
		pty_attached = 0;
	} else {
		avr_unconnect_irq(uart_out_irq, pty.irq + IRQ_UART_PTY_BYTE_IN);
	}
}

static void check_host_open(void)
{
	if (open_watch < 0)
		return;
	char buf[4096] __attribute__((aligned(__alignof__(struct inotify_event))));
	ssize_t n;
	while ((n = read(open_watch, buf, sizeof(buf))) > 0) {
		for (char *p = buf; p < buf + n;) {
			struct inotify_event *ev = (struct inotify_event *)p;
			if (ev->mask & IN_ACCESS)
				host_read_seen();   /* a host read: what it left is in FIONREAD */
			if (ev->mask & IN_OPEN) {
				if (hosts++ == 0)
					host_attach(1);
			}
			if (ev->mask & (IN_CLOSE_WRITE | IN_CLOSE_NOWRITE)) {
				if (hosts > 0 && --hosts == 0)
					host_attach(0);
			}
			p += sizeof(*ev) + ev->len;
		}
	}
}

static void setup(void)
{
	elf_firmware_t f;
	memset(&f, 0, sizeof(f));
	if (cfg.profile && !(hist = calloc(FLASH_WORDS, sizeof(*hist))))
		die("out of memory");
	if (elf_read_firmware(cfg.elf, &f) != 0)
		die("cannot read the firmware %s", cfg.elf);
	if (!f.mmcu[0])
		snprintf(f.mmcu, sizeof(f.mmcu), "%s", cfg.mcu);
	if (strcmp(f.mmcu, cfg.mcu) != 0)
		die("the firmware is for %s, not %s", f.mmcu, cfg.mcu);
	f.frequency = cfg.freq;
	f.vcc = f.avcc = f.aref = 5000;   /* mV, set before loading */

	avr = avr_make_mcu_by_name(f.mmcu);
	if (!avr)
		die("simavr does not know the MCU %s", f.mmcu);
	avr_init(avr);
	avr->frequency = cfg.freq;
	avr->vcc = avr->avcc = avr->aref = 5000;
	avr->sleep = no_wall_sleep;
	avr->log = 1;
	avr_load_firmware(avr, &f);
	if (avr->frequency != cfg.freq || avr->avcc != 5000 || avr->aref != 5000)
		die("clock or reference voltages not applied");


	find_step_symbol(&f);
	fw = f;   /* keep the symbol table for H */

	/* pins */
	if (uno_pin(cfg.ping_pin, &ping) || uno_pin(cfg.pwm_pin, &pwm_p) || uno_pin(cfg.dir_pin, &dir_p))
		die("a pin number is outside 0..19");
	if (cfg.brake_pin >= 0 && uno_pin(cfg.brake_pin, &brake_p))
		die("the brake pin is outside 0..19");
	pwm_timer = NULL;
	for (size_t i = 0; i < sizeof(uno_pwm) / sizeof(uno_pwm[0]); i++)
		if (uno_pwm[i].pin == cfg.pwm_pin)
			pwm_timer = &uno_pwm[i];
	pg.irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(ping.port), ping.bit);
	if (!pg.irq)
		die("no IRQ for the PING pin");
	avr_irq_register_notify(pg.irq, ping_pin_hook, NULL);
	if (cfg.probe_pin >= 0) {
		pin_t pp;
		if (uno_pin(cfg.probe_pin, &pp))
			die("the probe pin is outside 0..19");
		avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(pp.port), pp.bit),
		                        probe_pin_hook, NULL);
	}

	/* UART0 */
	uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
	avr_irq_t *uart_out = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT);
	avr_irq_t *xon = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON);
	avr_irq_t *xoff = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF);
	if (!uart_in || !uart_out || !xon || !xoff)
		die("no UART0 IRQs");
	avr_irq_register_notify(uart_out, uart_out_hook, NULL);
	avr_irq_register_notify(xon, uart_xon_hook, NULL);
	avr_irq_register_notify(xoff, uart_xoff_hook, NULL);
	byte_cycles = (avr_cycle_count_t)((uint64_t)cfg.freq * 10u / cfg.baud);
	after_reset();

	if (!cfg.no_pty) {
		uart_pty_init(avr, &pty);
		if (!pty.port[0].s)
			die("uart_pty could not open a pty");
		/* no uart_pty_connect(): host bytes wait in uart_pty's FIFO until pty_pull() moves
		 * them to the queue and the paced wire (its xon stays 0, so it raises none itself);
		 * the AVR's bytes reach the pty when a host has it open (host_attach). */
		const char *name = pty.port[0].slavename;
		if (cfg.link) {
			struct stat st;
			if (lstat(cfg.link, &st) == 0 && S_ISLNK(st.st_mode))
				unlink(cfg.link);
			if (symlink(name, cfg.link) != 0)
				die("cannot make the link %s to %s: %s", cfg.link, name, strerror(errno));
		}
		slave_fd = open(name, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
		open_watch = inotify_init1(IN_NONBLOCK | IN_CLOEXEC);
		if (slave_fd < 0 || open_watch < 0 ||
		    inotify_add_watch(open_watch, name, IN_OPEN | IN_CLOSE_WRITE | IN_CLOSE_NOWRITE |
		                      IN_ACCESS) < 0) {
			fprintf(stderr, "fil_harness: cannot watch %s (%s); the AVR is not reset when a "
			        "host opens it\n", name, strerror(errno));
			if (open_watch >= 0)
				close(open_watch);
			open_watch = -1;
		} else {
			read_watch = 1;
		}
		uart_out_irq = uart_out;
		if (open_watch < 0) {   /* without inotify: always attached, as uart_pty does */
			if (cfg.sim_tag)
				pty_attached = 1;   /* the pty gets its bytes from host_tagged() */
			else
				avr_connect_irq(uart_out, pty.irq + IRQ_UART_PTY_BYTE_IN);
		}
	}
}

/* ---- the line protocol -------------------------------------------------------------- */

static void reply_tap(void)
{
	if (!cfg.tap)
		return;
	if (tap_len) {
		fputs("X ", out);
		for (size_t i = 0; i < tap_len; i++)
			fprintf(out, "%02X", tap_buf[i]);
		fputc('\n', out);
		tap_len = 0;
	}
	if (rxtap_len) {
		fputs("I ", out);
		for (size_t i = 0; i < rxtap_len; i++)
			fprintf(out, "%02X", rxtap_buf[i]);
		fputc('\n', out);
		rxtap_len = 0;
	}
}

static int hexval(int c)
{
	if (c >= '0' && c <= '9') return c - '0';
	if (c >= 'a' && c <= 'f') return c - 'a' + 10;
	if (c >= 'A' && c <= 'F') return c - 'A' + 10;
	return -1;
}

/* The ATmega328P's ADC gives floor(V * 1024 / VREF) (datasheet, "ADC Conversion Result");
 * simavr 1.6 computes floor(mV * 1023 / VREF) from an integer mV. Hand simavr the smallest
 * integer mV that makes its formula return the datasheet's code, so the sketch reads what
 * the real chip would. (VREF = AVCC = 5000 mV: analogReference(DEFAULT).) */
static uint32_t adc_input_mv(double mv)
{
	const double vref = 5000.0;
	double code = mv * 1024.0 / vref;
	uint32_t a = code <= 0 ? 0 : code >= 1023 ? 1023 : (uint32_t)code;
	return (uint32_t)((a * 5000u + 1022u) / 1023u);   /* ceil(a * VREF / 1023) */
}

static void cmd_step(const char *args)
{
	double mv, echo;
	long n_us;
	char extra;
	if (sscanf(args, "%lf %lf %ld %c", &mv, &echo, &n_us, &extra) != 3 || !(mv >= 0 && mv <= 5500) ||
	    !(echo >= 0 && echo <= 65535) || n_us < 1 || n_us > 1000000) {
		fprintf(out, "ERR S wants <tilt_mV 0..5500> <echo_us 0..65535> <n_us 1..1000000>\n");
		return;
	}
	avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + cfg.tilt_ch),
	              adc_input_mv(mv));
	pg.echo_us = echo;
	check_host_open();
	/* the ideal timeline: an instruction that overshoots one step is not added to the next */
	sim_target += (avr_cycle_count_t)n_us * (cfg.freq / 1000000u);
	pwm_avg.start = pwm_avg.since = NOW();
	pwm_avg.now = signed_duty();
	pwm_avg.acc = 0;
	run_until(sim_target);
	avr_cycle_count_t t_end = NOW();
	pwm_avg.acc += (int64_t)pwm_avg.now * (int64_t)(t_end - pwm_avg.since);
	double avg = t_end > pwm_avg.start ? (double)pwm_avg.acc / (double)(t_end - pwm_avg.start)
	                                   : (double)pwm_avg.now;
	if (cfg.sim_tag && pty_attached)
		host_drain();
	reply_tap();
	fprintf(out, "P %d %d %llu %llu %llu %llu %.4f %llu %u %u %llu %d\n", read_duty(),
	        port_bit(&dir_p), (unsigned long long)t_end, (unsigned long long)rx_bytes,
	        (unsigned long long)tx_bytes, (unsigned long long)pg.triggers, avg,
	        (unsigned long long)probe.rise, host_unread(), host_pending(),
	        (unsigned long long)resets, hosts);
}

static void cmd_write(const char *args)
{
	size_t n = strlen(args);
	if (n % 2) {
		fprintf(out, "ERR W wants an even number of hex digits\n");
		return;
	}
	for (size_t i = 0; i < n; i += 2) {
		if (hexval(args[i]) < 0 || hexval(args[i + 1]) < 0) {
			fprintf(out, "ERR W wants hex digits\n");
			return;
		}
	}
	for (size_t i = 0; i < n; i += 2)
		rxq_push((uint8_t)(hexval(args[i]) * 16 + hexval(args[i + 1])));
	fprintf(out, "OK\n");
}

static void put_stat(const char *name, const stat_t *s)
{
	fprintf(out, " %s_n=%llu %s_max=%llu %s_sum=%llu %s_last=%llu", name,
	        (unsigned long long)s->n, name, (unsigned long long)s->max, name,
	        (unsigned long long)s->sum, name, (unsigned long long)s->last);
}

static void cmd_query(void)
{
	pthread_mutex_lock(&rxq.lock);
	uint32_t queued = rxq.count;
	uint64_t dropped = rxq.dropped;
	pthread_mutex_unlock(&rxq.lock);
	fprintf(out, "Q cycle=%llu freq=%u since_z=%llu rx=%llu tx=%llu queued=%u dropped=%llu "
	        "last_rx_cycle=%llu triggers=%llu echoes=%llu ignored=%llu sym=%u resets=%llu hosts=%d "
	        "hostq=%u hostq_lost=%llu",
	        (unsigned long long)NOW(), cfg.freq, (unsigned long long)(NOW() - z_cycle),
	        (unsigned long long)rx_bytes, (unsigned long long)tx_bytes, queued,
	        (unsigned long long)dropped, (unsigned long long)last_rx_cycle,
	        (unsigned long long)pg.triggers, (unsigned long long)pg.echoes,
	        (unsigned long long)pg.ignored, prof.addr, (unsigned long long)resets, hosts,
	        hostq_count, (unsigned long long)hostq_lost);
	put_stat("trigtx", &st_trig_tx);
	put_stat("step", &st_sym);
	put_stat("period", &st_period);
	put_stat("probe", &st_probe);
	fputc('\n', out);
}

/* H: the profile, cycles per firmware symbol (the nearest symbol at or below each address),
 * largest first: "H <total> <name>=<cycles> ...". */
static void cmd_hist(void)
{
	if (!hist) {
		fprintf(out, "ERR H needs --profile\n");
		return;
	}
	uint32_t n = fw.symbolcount;
	uint64_t *per = calloc(n + 1, sizeof(*per));   /* [n]: no symbol */
	uint64_t total = 0;
	for (uint32_t w = 0; w < FLASH_WORDS; w++) {
		if (!hist[w])
			continue;
		uint32_t addr = w * 2, best = n, best_addr = 0;
		for (uint32_t i = 0; i < n; i++) {
			uint32_t a = fw.symbol[i]->addr;
			if (a <= addr && a < 0x10000 && (best == n || a >= best_addr)) {
				best = i;
				best_addr = a;
			}
		}
		per[best] += hist[w];
		total += hist[w];
	}
	fprintf(out, "H %llu", (unsigned long long)total);
	for (int shown = 0; shown < 40; shown++) {   /* largest first, at most 40 entries */
		uint32_t top = n + 1;
		for (uint32_t i = 0; i <= n; i++)
			if (per[i] && (top > n || per[i] > per[top]))
				top = i;
		if (top > n)
			break;
		fprintf(out, " %s=%llu", top < n ? fw.symbol[top]->symbol : "?",
		        (unsigned long long)per[top]);
		per[top] = 0;
	}
	fputc('\n', out);
	free(per);
}

static void usage(void)
{
	fprintf(stderr,
	        "usage: fil_harness [--tilt CH] [--ping PIN] [--pwm PIN] [--dir PIN] [--brake PIN] [--probe PIN]\n"
	        "                   [--holdoff US] [--baud B] [--step-symbol NAME] [--tap] [--no-pty] [--profile]\n"
	        "                   [--no-reset-on-open] [--sim-tag KIND] [--link PATH]\n"
	        "                   [--freq HZ] [--mcu NAME] firmware.elf\n"
	        "Pins are Arduino Uno numbers (A0..A5 = 14..19), -1 = none; CH is the analog channel (A2 = 2).\n"
	        "Defaults: firmware/bblab_rig/pins.h.\n"
	        "Protocol on stdin/stdout: see firmware/fil/README.md.\n");
}

static long int_opt(const char *name, const char *v, long lo, long hi)
{
	char *end;
	errno = 0;
	long x = strtol(v, &end, 10);
	if (errno || *end || x < lo || x > hi)
		die("--%s = %s is out of range; allowed: integer %ld..%ld", name, v, lo, hi);
	return x;
}

int main(int argc, char **argv)
{
	static const struct option opts[] = {
		{"tilt", required_argument, 0, 't'},   {"ping", required_argument, 0, 'p'},
		{"pwm", required_argument, 0, 'w'},    {"dir", required_argument, 0, 'd'},
		{"brake", required_argument, 0, 'b'},  {"holdoff", required_argument, 0, 'o'},
		{"probe", required_argument, 0, 'P'},
		{"baud", required_argument, 0, 'B'},   {"step-symbol", required_argument, 0, 's'},
		{"tap", no_argument, 0, 'x'},          {"no-pty", no_argument, 0, 'n'},
		{"profile", no_argument, 0, 'R'},      {"no-reset-on-open", no_argument, 0, 'N'},
		{"freq", required_argument, 0, 'f'},   {"mcu", required_argument, 0, 'm'},
		{"sim-tag", required_argument, 0, 'S'},   {"link", required_argument, 0, 'L'},
		{"help", no_argument, 0, 'h'},         {0, 0, 0, 0},
	};
	int c;
	while ((c = getopt_long(argc, argv, "h", opts, NULL)) != -1) {
		switch (c) {
		case 't': cfg.tilt_ch = (int)int_opt("tilt", optarg, 0, 7); break;
		case 'p': cfg.ping_pin = (int)int_opt("ping", optarg, 0, 19); break;
		case 'w': cfg.pwm_pin = (int)int_opt("pwm", optarg, 0, 19); break;
		case 'd': cfg.dir_pin = (int)int_opt("dir", optarg, 0, 19); break;
		case 'b': cfg.brake_pin = (int)int_opt("brake", optarg, -1, 19); break;
		case 'P': cfg.probe_pin = (int)int_opt("probe", optarg, -1, 19); break;
		case 'o': cfg.holdoff_us = (uint32_t)int_opt("holdoff", optarg, 0, 100000); break;
		case 'B': cfg.baud = (uint32_t)int_opt("baud", optarg, 300, 2000000); break;
		case 's': cfg.step_symbol = optarg; break;
		case 'x': cfg.tap = 1; break;
		case 'R': cfg.profile = 1; break;
		case 'N': cfg.no_reset_on_open = 1; break;
		case 'n': cfg.no_pty = 1; break;
		case 'f': cfg.freq = (uint32_t)int_opt("freq", optarg, 1000000, 32000000); break;
		case 'm': cfg.mcu = optarg; break;
		case 'S':
			cfg.sim_tag = optarg;
			if (!*optarg || strlen(optarg) > 8 || strspn(optarg, "abcdefghijklmnopqrstuvwxyz0123456789") != strlen(optarg))
				die("--sim-tag = %s is not allowed; allowed: 1..8 lower-case letters or digits", optarg);
			break;
		case 'L': cfg.link = optarg; break;
		case 'h': usage(); return 0;
		default: usage(); return 2;
		}
	}
	if (optind != argc - 1) {
		usage();
		return 2;
	}
	if (cfg.freq % 1000000u)
		die("--freq must be a whole number of MHz");
	cfg.elf = argv[optind];

	/* Keep the real stdout for the protocol; everything simavr prints goes to stderr. */
	int proto_fd = dup(STDOUT_FILENO);
	if (proto_fd < 0 || dup2(STDERR_FILENO, STDOUT_FILENO) < 0)
		die("cannot set up stdout");
	out = fdopen(proto_fd, "w");
	if (!out)
		die("cannot open the protocol channel");
	setvbuf(stdout, NULL, _IOLBF, 0);

	setup();
	fprintf(out, "FIL %s mcu=%s freq=%u pty=%s\n", HARNESS_VERSION, cfg.mcu, cfg.freq,
	        cfg.no_pty ? "-" : pty.port[0].slavename);
	fflush(out);

	char line[8192];
	while (fgets(line, sizeof(line), stdin)) {
		size_t n = strlen(line);
		while (n && (line[n - 1] == '\n' || line[n - 1] == '\r'))
			line[--n] = '\0';
		if (n == 0)
			continue;
		const char *args = n > 1 ? line + 2 : "";
		if (strcmp(line, "HR") == 0) {   /* raw profile: cycles per instruction address */
			if (!hist) {
				fprintf(out, "ERR HR needs --profile\n");
			} else {
				fputs("HR", out);
				for (uint32_t w = 0; w < FLASH_WORDS; w++)
					if (hist[w])
						fprintf(out, " %x=%u", w * 2, hist[w]);
				fputc('\n', out);
			}
		} else if (n > 1 && line[1] != ' ') {
			fprintf(out, "ERR unknown command\n");
		} else if (line[0] == 'S') {
			cmd_step(args);
		} else if (line[0] == 'W') {
			cmd_write(args);
		} else if (line[0] == 'H') {
			cmd_hist();
		} else if (line[0] == 'Q') {
			cmd_query();
		} else if (line[0] == 'B') {
			check_host_open();
			if (cfg.sim_tag && pty_attached)
				host_drain();
			fprintf(out, "B %u %u %llu %d\n", host_unread(), host_pending(),
			        (unsigned long long)resets, hosts);
		} else if (line[0] == 'R') {
			board_reset();
			fprintf(out, "OK\n");
		} else if (line[0] == 'Z') {
			memset(&st_trig_tx, 0, sizeof(st_trig_tx));
			memset(&st_sym, 0, sizeof(st_sym));
			memset(&st_period, 0, sizeof(st_period));
			memset(&st_probe, 0, sizeof(st_probe));
			if (hist)
				memset(hist, 0, FLASH_WORDS * sizeof(*hist));
			z_cycle = NOW();
			fprintf(out, "OK\n");
		} else if (line[0] == 'X') {
			fprintf(out, "BYE\n");
			fflush(out);
			break;
		} else {
			fprintf(out, "ERR unknown command\n");
		}
		fflush(out);
	}
	if (cfg.link)         /* first: uart_pty_stop() signals its thread, which may end us */
		unlink(cfg.link);
	if (!cfg.no_pty)
		uart_pty_stop(&pty);
	return 0;
}
