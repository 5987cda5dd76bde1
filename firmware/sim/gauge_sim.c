/* The strain-gauge ADC (firmware/gauge) in simavr, its A0 input driven by a known waveform or
 * by a bridge voltage from outside.
 *
 * The bridge voltage is v_b(t) = offset + amplitude sin(2 pi f t) [uV], or with --bridge-stdin
 * the last value read from standard input (one decimal number of microvolts per line, e.g. from
 * `robochlam rig-sim`'s physics coupling; the offset until the first line; a line that is not a
 * finite number is counted and ignored, and the value is held when the input closes). Gaussian
 * noise of --noise-uv [uV] (seeded by --seed) is added to v_b at each conversion. The amplifier
 * output on A0 is ref + gain v_b(t) [mV], clipped to 0..5 V. Each conversion samples it at the
 * datasheet's sample-and-hold instant, 1.5 ADC clocks after the conversion starts, and returns
 * the datasheet's code floor(1024 V / Vref). (simavr scales by 1023 / Vref; the harness feeds
 * the input that gives the datasheet's code.) t is the simulated time since reset.
 *
 *   gauge_sim build/gauge/gauge.elf [--link PATH] [--duration S] [--no-realtime] [--wait-open]
 *       [--offset-uv U] [--amplitude-uv A] [--frequency-hz F] [--gain G] [--ref-mv R]
 *       [--bridge-stdin] [--noise-uv N] [--seed K]
 *
 * Prints "pty <path>", then "wave ..." with the parameters, and at the end "stopped ...",
 * "conversions <n>" and "bridge lines=<n> bad=<n>".
 */
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <avr_adc.h>

#include <unistd.h>

#include "simcommon.h"

#define ADC_CLOCK_DIV 128      /* the firmware's prescaler */
#define SAMPLE_HOLD_CLOCKS 1.5 /* datasheet: S/H 1.5 ADC clocks after the start */

static struct {
	double offset_uv, amplitude_uv, frequency_hz, gain, ref_mv, noise_uv, seed;
	avr_t *avr;
	avr_irq_t *adc0;
	unsigned long conversions;
} wave = {0.0, 2000.0, 7.0, 500.0, 2500.0, 0.0, 0.0, NULL, NULL, 0};

/* The bridge voltage from standard input (--bridge-stdin). */
static struct {
	int enabled, closed;
	double uv;  /* the last value read */
	char line[64];
	size_t len;
	int overflow;
	unsigned long lines, bad;
} input;

static uint64_t rng_state;

/* Standard normal deviate (xorshift64* and Box-Muller): noise that depends on the seed only. */
static double gaussian(void) {
	double u[2];
	for (int k = 0; k < 2; k++) {
		rng_state ^= rng_state >> 12;
		rng_state ^= rng_state << 25;
		rng_state ^= rng_state >> 27;
		u[k] = ((double)((rng_state * 2685821657736338717ULL) >> 11) + 0.5) / 9007199254740992.0;
	}
	return sqrt(-2.0 * log(u[0])) * cos(2.0 * M_PI * u[1]);
}

static int gauge_option(int argc, char **argv, int i) {
	const char *a = argv[i];
	if (!strcmp(a, "--bridge-stdin")) {
		input.enabled = 1;
		return 1;
	}
	if (i + 1 >= argc)
		return 0;
	double *target = !strcmp(a, "--offset-uv") ? &wave.offset_uv :
			!strcmp(a, "--amplitude-uv") ? &wave.amplitude_uv :
			!strcmp(a, "--frequency-hz") ? &wave.frequency_hz :
			!strcmp(a, "--gain") ? &wave.gain :
			!strcmp(a, "--ref-mv") ? &wave.ref_mv :
			!strcmp(a, "--noise-uv") ? &wave.noise_uv :
			!strcmp(a, "--seed") ? &wave.seed : NULL;
	if (!target)
		return 0;
	*target = sim_number(a, argv[i + 1]);
	return 2;
}

static void input_line(void) {
	input.line[input.len] = 0;
	char *end = NULL;
	double value = strtod(input.line, &end);
	while (end && (*end == ' ' || *end == '\r'))
		end++;
	if (input.overflow || end == input.line || !end || *end != 0 || !isfinite(value)) {
		input.bad++;
	} else {
		input.uv = value;
		input.lines++;
	}
	input.len = 0;
	input.overflow = 0;
}

/* Every pty service (500 us of simulated time): take what standard input holds. */
static void read_bridge_input(avr_t *avr) {
	(void)avr;
	if (!input.enabled || input.closed)
		return;
	char buf[4096];
	for (;;) {
		ssize_t n = read(STDIN_FILENO, buf, sizeof(buf));
		if (n == 0) {
			input.closed = 1;
			printf("bridge input closed: holding %.3f uV\n", input.uv);
			fflush(stdout);
			return;
		}
		if (n < 0)
			return;  /* EAGAIN: nothing more now */
		for (ssize_t k = 0; k < n; k++) {
			if (buf[k] == '\n') {
				input_line();
			} else if (input.len + 1 < sizeof(input.line)) {
				input.line[input.len++] = buf[k];
			} else {
				input.overflow = 1;
			}
		}
	}
}

static double amplifier_mv(double t_s) {
	double bridge_uv = input.enabled ? input.uv : wave.offset_uv +
			wave.amplitude_uv * sin(2.0 * M_PI * wave.frequency_hz * t_s);
	if (wave.noise_uv > 0.0)
		bridge_uv += wave.noise_uv * gaussian();
	double v = wave.ref_mv + wave.gain * bridge_uv * 1e-3;
	return v < 0.0 ? 0.0 : v > SIM_VCC_MV ? SIM_VCC_MV : v;
}

/* A conversion starts: set A0 to the value it will hold. */
static void adc_trigger_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)value;
	(void)param;
	avr_t *avr = wave.avr;
	double t_s = (sim_us(avr, avr->cycle) +
			SAMPLE_HOLD_CLOCKS * ADC_CLOCK_DIV * 1e6 / (double)avr->frequency) * 1e-6;
	long code = (long)floor(amplifier_mv(t_s) * 1024.0 / SIM_VCC_MV);
	if (code > 1023)
		code = 1023;
	/* simavr returns floor(mV * 1023 / Vref): the smallest mV giving `code` */
	uint32_t mv = (uint32_t)ceil((double)code * SIM_VCC_MV / 1023.0);
	avr_raise_irq(wave.adc0, mv);
	wave.conversions++;
}

int main(int argc, char **argv) {
	sim_options_t options;
	if (sim_parse(argc, argv, &options, gauge_option) < 0)
		return 2;
	if (!(wave.noise_uv >= 0.0)) {
		fprintf(stderr, "--noise-uv must be >= 0\n");
		return 2;
	}
	rng_state = 0x9E3779B97F4A7C15ULL ^ (uint64_t)(int64_t)wave.seed;
	if (input.enabled) {
		input.uv = wave.offset_uv;
		fcntl(STDIN_FILENO, F_SETFL, fcntl(STDIN_FILENO, F_GETFL) | O_NONBLOCK);
		options.service = read_bridge_input;
	}
	avr_t *avr = sim_start(&options);
	wave.avr = avr;
	wave.adc0 = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER),
			adc_trigger_hook, NULL);
	printf("wave offset_uv=%.6f amplitude_uv=%.6f frequency_hz=%.6f gain=%.6f ref_mv=%.6f "
			"noise_uv=%.6f bridge=%s\n", wave.offset_uv, wave.amplitude_uv, wave.frequency_hz,
			wave.gain, wave.ref_mv, wave.noise_uv, input.enabled ? "stdin" : "sine");
	fflush(stdout);
	int code = sim_run(avr, &options);
	printf("conversions %lu\n", wave.conversions);
	printf("bridge lines=%lu bad=%lu\n", input.lines, input.bad);
	return code;
}
