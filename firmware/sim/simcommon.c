/* Shared part of the simulator harnesses (see simcommon.h). */
#define _GNU_SOURCE
#include "simcommon.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_uart.h>
#include <sim_elf.h>

#define SERVICE_US 500          /* pty service period [simulated us] */
#define OUT_RING (1u << 16)     /* AVR -> host bytes waiting for the pty */
#define SLIP_S 0.02             /* largest lag behind real time kept [s] */

static volatile sig_atomic_t stop_requested;

static struct {
	int master;
	char slave[128];
	int host_open;
	uint8_t out[OUT_RING];
	uint32_t out_head, out_tail;
	uint64_t sent, dropped;
	uint8_t in[256];
	ssize_t in_len, in_pos;
	int xon;
	avr_irq_t *uart_input;
} pty;

static void on_signal(int sig) {
	(void)sig;
	stop_requested = 1;
}

double sim_number(const char *option, const char *text) {
	char *end = NULL;
	double value = strtod(text, &end);
	if (end == text || *end != 0 || !isfinite(value)) {
		fprintf(stderr, "%s needs a finite number, got '%s'\n", option, text);
		exit(2);
	}
	return value;
}

int sim_parse(int argc, char **argv, sim_options_t *o,
		int (*device_option)(int argc, char **argv, int i)) {
	memset(o, 0, sizeof(*o));
	o->realtime = 1;
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		if (!strcmp(a, "--link") && i + 1 < argc) {
			o->link = argv[++i];
		} else if (!strcmp(a, "--duration") && i + 1 < argc) {
			o->duration_s = sim_number(a, argv[++i]);
		} else if (!strcmp(a, "--no-realtime")) {
			o->realtime = 0;
		} else if (!strcmp(a, "--wait-open")) {
			o->wait_open = 1;
		} else if (a[0] == '-') {
			int used = device_option ? device_option(argc, argv, i) : 0;
			if (used <= 0) {
				fprintf(stderr, "unknown option '%s'\n", a);
				return -1;
			}
			i += used - 1;
		} else if (!o->elf) {
			o->elf = a;
		} else {
			fprintf(stderr, "unexpected argument '%s'\n", a);
			return -1;
		}
	}
	if (!o->elf) {
		fprintf(stderr, "no firmware ELF given\n");
		return -1;
	}
	return 0;
}

static void uart_output_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)param;
	if (!pty.host_open || pty.out_head - pty.out_tail >= OUT_RING) {
		pty.dropped++;
		return;
	}
	pty.out[pty.out_head++ & (OUT_RING - 1)] = (uint8_t)value;
}

static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)value;
	(void)param;
	pty.xon = 1;
}

static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
	(void)irq;
	(void)param;
	if (value)
		pty.xon = 0;
}

static void open_pty(const sim_options_t *o) {
	pty.master = posix_openpt(O_RDWR | O_NOCTTY);
	if (pty.master < 0 || grantpt(pty.master) || unlockpt(pty.master) ||
			ptsname_r(pty.master, pty.slave, sizeof(pty.slave))) {
		fprintf(stderr, "cannot open a pty: %s\n", strerror(errno));
		exit(1);
	}
	/* Raw line discipline (the termios belong to the slave and outlive this open). */
	int slave = open(pty.slave, O_RDWR | O_NOCTTY);
	if (slave < 0) {
		fprintf(stderr, "cannot open %s: %s\n", pty.slave, strerror(errno));
		exit(1);
	}
	struct termios tio;
	tcgetattr(slave, &tio);
	cfmakeraw(&tio);
	tcsetattr(slave, TCSANOW, &tio);
	close(slave);
	fcntl(pty.master, F_SETFL, fcntl(pty.master, F_GETFL) | O_NONBLOCK);
	if (o->link) {
		char tmp[4096];
		snprintf(tmp, sizeof(tmp), "%s.new", o->link);
		unlink(tmp);
		if (symlink(pty.slave, tmp) || rename(tmp, o->link)) {
			fprintf(stderr, "cannot link %s to %s: %s\n", o->link, pty.slave, strerror(errno));
			exit(1);
		}
	}
}

/* True while some process holds the slave open (the master then does not report a hang-up). */
static int host_is_open(void) {
	struct pollfd p = {.fd = pty.master, .events = POLLIN};
	if (poll(&p, 1, 0) < 0)
		return 0;
	return !(p.revents & POLLHUP);
}

static void service_pty(void) {
	pty.host_open = host_is_open();
	if (!pty.host_open) {
		pty.out_tail = pty.out_head;
		pty.in_len = pty.in_pos = 0;
		return;
	}
	while (pty.out_tail != pty.out_head) {
		uint32_t start = pty.out_tail & (OUT_RING - 1);
		uint32_t n = pty.out_head - pty.out_tail;
		if (n > OUT_RING - start)
			n = OUT_RING - start;
		ssize_t w = write(pty.master, pty.out + start, n);
		if (w <= 0)
			break;  /* the host is not reading: keep the bytes for the next service */
		pty.out_tail += (uint32_t)w;
		pty.sent += (uint64_t)w;
	}
	if (pty.in_pos >= pty.in_len) {
		ssize_t r = read(pty.master, pty.in, sizeof(pty.in));
		pty.in_len = r > 0 ? r : 0;
		pty.in_pos = 0;
	}
	while (pty.xon && pty.in_pos < pty.in_len)
		avr_raise_irq(pty.uart_input, pty.in[pty.in_pos++]);
}

avr_t *sim_start(const sim_options_t *o) {
	elf_firmware_t fw;
	memset(&fw, 0, sizeof(fw));
	if (elf_read_firmware(o->elf, &fw)) {
		fprintf(stderr, "cannot read firmware %s\n", o->elf);
		exit(1);
	}
	snprintf(fw.mmcu, sizeof(fw.mmcu), "%s", SIM_MCU);
	fw.frequency = SIM_F_CPU;
	avr_t *avr = avr_make_mcu_by_name(SIM_MCU);
	if (!avr) {
		fprintf(stderr, "simavr does not know %s\n", SIM_MCU);
		exit(1);
	}
	avr_init(avr);
	avr->log = LOG_ERROR;
	avr_load_firmware(avr, &fw);
	avr->frequency = SIM_F_CPU;
	avr->vcc = avr->avcc = avr->aref = SIM_VCC_MV;

	uint32_t flags = 0;  /* no console echo of the UART, no sleeping in status polls */
	avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
			uart_output_hook, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
			uart_xon_hook, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
			uart_xoff_hook, NULL);
	pty.uart_input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);

	setvbuf(stdout, NULL, _IOLBF, 0);
	open_pty(o);
	printf("pty %s\n", pty.slave);
	fflush(stdout);

	struct sigaction sa;
	memset(&sa, 0, sizeof(sa));
	sa.sa_handler = on_signal;
	sigaction(SIGINT, &sa, NULL);
	sigaction(SIGTERM, &sa, NULL);
	signal(SIGPIPE, SIG_IGN);
	return avr;
}

static double wall_s(void) {
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int sim_run(avr_t *avr, const sim_options_t *o) {
	if (o->wait_open) {  /* the AVR stays in reset until the host opens the port */
		while (!stop_requested && !host_is_open())
			usleep(2000);
		printf("host opened the port\n");
		fflush(stdout);
	}
	pty.host_open = host_is_open();
	const avr_cycle_count_t service = (avr_cycle_count_t)SERVICE_US * (avr->frequency / 1000000);
	const avr_cycle_count_t end = o->duration_s > 0 ?
			(avr_cycle_count_t)(o->duration_s * (double)avr->frequency) : 0;
	double wall0 = wall_s();
	double slipped = 0.0;  /* wall time given up while behind [s] */
	int code = 0;
	while (!stop_requested) {
		avr_cycle_count_t next = avr->cycle + service;
		while (avr->cycle < next) {
			int state = avr_run(avr);
			if (state == cpu_Done || state == cpu_Crashed) {
				fprintf(stderr, "the AVR stopped (state %d) at %.6f s\n", state,
						sim_us(avr, avr->cycle) * 1e-6);
				stop_requested = 1;
				code = 1;
				break;
			}
		}
		service_pty();
		if (o->service)
			o->service(avr);
		if (end && avr->cycle >= end)
			break;
		if (o->realtime) {
			double ahead = sim_us(avr, avr->cycle) * 1e-6 - (wall_s() - wall0 - slipped);
			if (ahead > 0.002) {
				struct timespec ts = {0, (long)((ahead < 0.1 ? ahead : 0.1) * 1e9)};
				nanosleep(&ts, NULL);
			} else if (ahead < -SLIP_S) {
				/* Behind (the host is short of CPU): give the lag up rather than run faster
				 * than real time to catch up. A crystal never runs fast; a device clock that
				 * did would move the host's clock mapping (smallest receive - device offset)
				 * back in time. */
				slipped -= ahead;
			}
		}
	}
	double sim_s = sim_us(avr, avr->cycle) * 1e-6, wall = wall_s() - wall0;
	printf("stopped sim_s=%.6f wall_s=%.3f speed=%.3f slipped_s=%.3f sent=%llu dropped=%llu\n",
			sim_s, wall, wall > 0 ? sim_s / wall : 0.0, slipped, (unsigned long long)pty.sent,
			(unsigned long long)pty.dropped);
	fflush(stdout);
	if (o->link)
		unlink(o->link);
	close(pty.master);
	return code;
}
