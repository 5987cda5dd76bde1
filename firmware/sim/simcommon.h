/* Shared part of the simulator harnesses: an ATmega328P at 16 MHz in simavr running one ELF,
 * its UART0 bridged to a pseudo-terminal, paced to at most real time.
 *
 * The pty bridge is single-threaded (serviced between instruction batches): bytes the AVR
 * sends go to the pty master while a process holds the slave open and are dropped (counted)
 * while none does, as a USB serial bridge does with nobody listening; bytes the host writes
 * enter the UART's receive FIFO as fast as its XON/XOFF signals allow (the UART then delivers
 * them at its baud rate). Standard output carries one line per event, the first one being
 * "pty <slave path>".
 *
 * Pacing: the simulated clock runs at most at real time; when the machine cannot keep up and
 * the simulation falls more than 20 ms behind, the lag is given up (the device clock runs slow
 * meanwhile, never fast to catch up) and counted: "stopped ... slipped_s=<s>" at the end.
 */
#ifndef ROBOCHLAM_SIMCOMMON_H
#define ROBOCHLAM_SIMCOMMON_H

#include <stdint.h>
#include <stdio.h>

#include <sim_avr.h>

#define SIM_MCU "atmega328p"
#define SIM_F_CPU 16000000UL
#define SIM_VCC_MV 5000

typedef struct sim_options {
	const char *elf;        /* firmware */
	const char *link;       /* symlink to create to the pty slave (NULL: none) */
	double duration_s;      /* stop after this much simulated time (0: until a signal) */
	int realtime;           /* pace to at most real time */
	int wait_open;          /* hold the AVR in reset until a process opens the pty */
	void (*service)(avr_t *avr);  /* called with the pty service (NULL: none); set after
	                                 sim_parse */
} sim_options_t;

/* Parses the common options (--link, --duration, --no-realtime, --wait-open) and the ELF path;
 * returns the index of the first argument it did not recognise or -1 on error. Device options
 * are handled by the caller through `device_option` (returns the number of argv entries it
 * consumed, 0 if unknown). */
int sim_parse(int argc, char **argv, sim_options_t *options,
		int (*device_option)(int argc, char **argv, int i));

/* Loads the firmware and opens the pty; exits with a message on failure. */
avr_t *sim_start(const sim_options_t *options);

/* Runs until the duration is reached or SIGINT/SIGTERM; returns the exit code. */
int sim_run(avr_t *avr, const sim_options_t *options);

/* Simulated time [us] of a cycle count. */
static inline double sim_us(avr_t *avr, avr_cycle_count_t cycle) {
	return (double)cycle * 1e6 / (double)avr->frequency;
}

/* Parses a finite double or exits with a message naming the option. */
double sim_number(const char *option, const char *text);

#endif
