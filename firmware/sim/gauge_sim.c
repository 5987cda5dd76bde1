/* The strain-gauge ADC (firmware/gauge) in simavr, its A0 input driven by a known waveform.
 *
 * The bridge voltage is v_b(t) = offset + amplitude sin(2 pi f t) [uV]; the amplifier output on
 * A0 is ref + gain v_b(t) [mV], clipped to 0..5 V. Each conversion samples it at the datasheet's
 * sample-and-hold instant, 1.5 ADC clocks after the conversion starts, and returns the
 * datasheet's code floor(1024 V / Vref). (simavr scales by 1023 / Vref; the harness feeds the
 * input that gives the datasheet's code.) t is the simulated time since reset.
 *
 *   gauge_sim build/gauge/gauge.elf [--link PATH] [--duration S] [--no-realtime] [--wait-open]
 *       [--offset-uv U] [--amplitude-uv A] [--frequency-hz F] [--gain G] [--ref-mv R]
 *
 * Prints "pty <path>", then "wave ..." with the parameters, and "stopped ..." at the end.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <avr_adc.h>

#include "simcommon.h"

#define ADC_CLOCK_DIV 128      /* the firmware's prescaler */
#define SAMPLE_HOLD_CLOCKS 1.5 /* datasheet: S/H 1.5 ADC clocks after the start */

static struct {
	double offset_uv, amplitude_uv, frequency_hz, gain, ref_mv;
	avr_t *avr;
	avr_irq_t *adc0;
	unsigned long conversions;
} wave = {0.0, 2000.0, 7.0, 500.0, 2500.0, NULL, NULL, 0};

static int gauge_option(int argc, char **argv, int i) {
	if (i + 1 >= argc)
		return 0;
	const char *a = argv[i];
	double *target = !strcmp(a, "--offset-uv") ? &wave.offset_uv :
			!strcmp(a, "--amplitude-uv") ? &wave.amplitude_uv :
			!strcmp(a, "--frequency-hz") ? &wave.frequency_hz :
			!strcmp(a, "--gain") ? &wave.gain :
			!strcmp(a, "--ref-mv") ? &wave.ref_mv : NULL;
	if (!target)
		return 0;
	*target = sim_number(a, argv[i + 1]);
	return 2;
}

static double amplifier_mv(double t_s) {
	double bridge_uv = wave.offset_uv +
			wave.amplitude_uv * sin(2.0 * M_PI * wave.frequency_hz * t_s);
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
	avr_t *avr = sim_start(&options);
	wave.avr = avr;
	wave.adc0 = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER),
			adc_trigger_hook, NULL);
	printf("wave offset_uv=%.6f amplitude_uv=%.6f frequency_hz=%.6f gain=%.6f ref_mv=%.6f\n",
			wave.offset_uv, wave.amplitude_uv, wave.frequency_hz, wave.gain, wave.ref_mv);
	fflush(stdout);
	int code = sim_run(avr, &options);
	printf("conversions %lu\n", wave.conversions);
	return code;
}
