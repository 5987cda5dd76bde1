/* The motor controller (firmware/motor) in simavr, closing the loop through a simulated DC gear
 * motor and quadrature encoder on its pins.
 *
 * The harness reads the H-bridge inputs: the duty of the PWM pin D9 (PB1, see pwm_duty) and the
 * direction pin D8 (PB0, high = positive), once per 20 us model step. The crank follows a
 * first-order motor: tau dw/dt = w_nl u_eff - w, with u = +-duty and u_eff = u less a Coulomb
 * friction f (in duty units; the crank sticks while |u| <= f at rest); the angle integrates w.
 * The encoder (counts_per_rev counts per crank turn, x4) drives D2 (A, PD2) and D3 (B, PD3)
 * with one Gray step at a time, A leading B for positive rotation.
 *
 *   motor_sim build/motor/motor.elf [--link PATH] [--duration S] [--no-realtime]
 *       [--wait-open] [--tau-s T] [--no-load-rad-s W] [--friction F] [--counts-per-rev N]
 *       [--trace-ms M]
 *
 * Prints "pty <path>", "motor ..." with the parameters, every M ms of simulated time
 * "shaft <t_us> <angle_rad> <speed_rad_s> <duty> <encoder_counts>", and "stopped ..." at the end.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <avr_ioport.h>
#include <sim_cycle_timers.h>

#include "simcommon.h"

#define STEP_CYCLES 320  /* model step: 20 us */

static struct {
	double tau_s, no_load_rad_s, friction, counts_per_rev, trace_ms;
	avr_t *avr;
	avr_irq_t *pin_a, *pin_b;
	int dir_level;
	avr_cycle_count_t last_step;
	double angle, speed, duty;
	long encoder;  /* the count the encoder lines show */
	avr_cycle_count_t next_trace;
} m = {0.06, 11.0, 0.03, 4096.0, 10.0, NULL, NULL, NULL, 0, 0, 0.0, 0.0, 0.0, 0, 0};

static int motor_option(int argc, char **argv, int i) {
	if (i + 1 >= argc)
		return 0;
	const char *a = argv[i];
	double *target = !strcmp(a, "--tau-s") ? &m.tau_s :
			!strcmp(a, "--no-load-rad-s") ? &m.no_load_rad_s :
			!strcmp(a, "--friction") ? &m.friction :
			!strcmp(a, "--counts-per-rev") ? &m.counts_per_rev :
			!strcmp(a, "--trace-ms") ? &m.trace_ms : NULL;
	if (!target)
		return 0;
	*target = sim_number(a, argv[i + 1]);
	return 2;
}

/* Duty on D9 now: Timer1 in fast PWM with TOP = ICR1 (mode 14) and OC1A non-inverting gives
 * OCR1A / (ICR1 + 1) while COM1A1 connects the pin, else the pin shows its PORTB1 level.
 * (simavr 1.6 generates no OC1A edges in the ICR1-topped PWM modes, so the harness reads the
 * timer registers the waveform comes from.) */
static double pwm_duty(avr_t *avr) {
	const uint8_t *d = avr->data;
	if (!(d[0x80] & 0x80))  /* TCCR1A.COM1A1 */
		return (d[0x25] >> 1) & 1 ? 1.0 : 0.0;  /* PORTB1 */
	double top = (double)(d[0x86] | (d[0x87] << 8));  /* ICR1 */
	double ocr = (double)(d[0x88] | (d[0x89] << 8));  /* OCR1A */
	double duty = ocr / (top + 1.0);
	return duty > 1.0 ? 1.0 : duty;
}

static void dir_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)param;
	m.dir_level = value & 1;
}

static void show_encoder(long count) {
	static const uint8_t GRAY[4] = {0x0, 0x1, 0x3, 0x2};  /* bit 0 = A, bit 1 = B */
	uint8_t old = GRAY[m.encoder & 3], now = GRAY[count & 3];
	m.encoder = count;
	if ((old ^ now) & 1)
		avr_raise_irq(m.pin_a, now & 1);
	if ((old ^ now) & 2)
		avr_raise_irq(m.pin_b, (now >> 1) & 1);
}

static avr_cycle_count_t motor_step(struct avr_t *avr, avr_cycle_count_t when, void *param) {
	(void)param;
	avr_cycle_count_t now = avr->cycle;
	double span = (double)(now - m.last_step);
	m.duty = pwm_duty(avr);
	m.last_step = now;
	double dt = span / (double)avr->frequency;

	double u = m.dir_level ? m.duty : -m.duty;
	double drive;
	if (m.speed == 0.0 && fabs(u) <= m.friction) {
		drive = 0.0;  /* static friction holds the crank */
	} else {
		double direction = m.speed != 0.0 ? (m.speed > 0 ? 1.0 : -1.0) : (u > 0 ? 1.0 : -1.0);
		drive = u - m.friction * direction;
	}
	double target = m.no_load_rad_s * drive;
	double decay = exp(-dt / m.tau_s);
	double speed = target + (m.speed - target) * decay;
	if (m.speed != 0.0 && speed * m.speed < 0.0 && fabs(u) <= m.friction)
		speed = 0.0;  /* friction stops the crank, it does not reverse it */
	m.angle += 0.5 * (m.speed + speed) * dt;
	m.speed = speed;

	long count = (long)floor(m.angle * m.counts_per_rev / (2.0 * M_PI));
	if (count > m.encoder)
		show_encoder(m.encoder + 1);
	else if (count < m.encoder)
		show_encoder(m.encoder - 1);

	if (now >= m.next_trace) {
		printf("shaft %.1f %.9f %.6f %.4f %ld\n", sim_us(avr, now), m.angle, m.speed, u,
				m.encoder);
		m.next_trace = now + (avr_cycle_count_t)(m.trace_ms * 1e-3 * (double)avr->frequency);
	}
	return when + STEP_CYCLES;
}

int main(int argc, char **argv) {
	sim_options_t options;
	if (sim_parse(argc, argv, &options, motor_option) < 0)
		return 2;
	if (!(m.tau_s > 0 && m.counts_per_rev >= 1 && m.trace_ms > 0 && m.friction >= 0)) {
		fprintf(stderr, "--tau-s, --counts-per-rev and --trace-ms must be > 0, --friction >= 0\n");
		return 2;
	}
	avr_t *avr = sim_start(&options);
	m.avr = avr;
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 0), dir_hook, NULL);
	m.pin_a = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2);
	m.pin_b = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 3);
	avr_raise_irq(m.pin_a, 0);
	avr_raise_irq(m.pin_b, 0);
	avr_cycle_timer_register(avr, STEP_CYCLES, motor_step, NULL);
	printf("motor tau_s=%.6f no_load_rad_s=%.6f friction=%.6f counts_per_rev=%.0f\n", m.tau_s,
			m.no_load_rad_s, m.friction, m.counts_per_rev);
	fflush(stdout);
	return sim_run(avr, &options);
}
