// robochlam motor controller: Arduino Uno (ATmega328P, 16 MHz).
//
// A DC gear motor through an H-bridge in PWM + direction mode (e.g. DRV8874 PH/EN, Cytron
// MD10C), a quadrature encoder on the crank, and the motor-controller protocol version 2 of
// docs/serial_protocols.md at 115200 baud (one command, one reply; the watchdog of
// WATCHDOG.md):
//
//     ID?            -> ID robochlam-motor 2
//     SPEED <rad/s>  -> OK                  |w| <= MAX_SPEED_RAD_S, else ERR limit <max>
//     SPEED?         -> SPEED <rad/s>       the speed the controller holds
//     STOP           -> OK                  speed 0 at once, the bridge off (duty 0)
//     ANGLE?         -> ANGLE <counts> <t_us>
//     HB             -> OK                  feeds the watchdog
//     WATCHDOG <ms>  -> OK                  0 (off) or 50..60000
//     WATCHDOG?      -> WATCHDOG <ms> <tripped>
//
// Pins: D9 (OC1A) PWM 20 kHz to the bridge's EN/PWM input, D8 direction (PH/DIR: high =
// positive speed), D2 (INT0) encoder A, D3 (INT1) encoder B (both edges of both channels:
// x4 decoding).
//
// Speed loop: Timer2 ticks at 1 kHz (CTC, 16 MHz / 128 / 125); every CONTROL_DIVIDER ticks a PI
// step runs inside that interrupt with interrupts re-enabled, so the encoder and the UART are
// never held off. The proportional part acts on the encoder speed (low-pass filtered), the
// integral part on the integral of the speed error, which is the difference between the
// reference angle (the integral of the reference speed) and the encoder angle: it is exact in
// encoder counts, so no quantisation accumulates. A feed-forward term w / NO_LOAD_SPEED gives
// most of the duty. Anti-windup: when the duty saturates, the reference angle is pulled back
// so that the integral term is exactly what saturation leaves (clamping).
// Limits: |SPEED| <= MAX_SPEED_RAD_S (refused beyond), the reference speed ramps at most
// MAX_ACCEL_RAD_S2 on a SPEED change, the duty is clamped to +-MAX_DUTY. STOP and the watchdog
// switch the bridge off (duty 0, no braking, no holding): the crank coasts to rest on its
// friction, and the bridge stays off until a SPEED with a non-zero speed. So does the end of
// a ramp down to SPEED 0. (Holding the stop
// position with the PI loop would drive the motor against the coasting and then hold a duty
// below the friction for ever: a controller told to stop must not drive.)
//
// Clock: t_us of ANGLE? is micros() (Timer0, 4 us resolution) extended to 64 bits, so it never
// wraps.

#include <avr/interrupt.h>
#include <avr/io.h>
#include <ctype.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <util/atomic.h>

// ---- configuration (match counts_per_rev to the host's actuator.counts_per_rev) ----
static const long BAUD = 115200;
static const char *const DEVICE_NAME = "robochlam-motor";
static const uint8_t PROTOCOL_VERSION = 2;
static const float COUNTS_PER_REV = 4096.0f;  // 4 x encoder lines x gear ratio (16 x 64 : 1)
static const float MAX_SPEED_RAD_S = 10.0f;
static const float MAX_ACCEL_RAD_S2 = 40.0f;
static const float NO_LOAD_SPEED_RAD_S = 12.0f;  // crank speed at full duty (feed-forward)
static const float MAX_DUTY = 1.0f;
static const float KP = 0.08f;   // duty per rad/s of speed error
static const float KI = 1.6f;    // duty per rad of integrated speed error (angle error)
static const float SPEED_FILTER = 0.2f;  // first-order low-pass of the measured speed per step
static const uint8_t CONTROL_DIVIDER = 5;  // 1 kHz / 5 = 200 Hz speed loop
static const float DT_S = CONTROL_DIVIDER * 1e-3f;
static const uint16_t PWM_TOP = 799;  // 16 MHz / 800 = 20 kHz, fast PWM mode 14 (TOP = ICR1)
static const uint16_t WATCHDOG_DEFAULT_MS = 500;
static const uint16_t WATCHDOG_MIN_MS = 50;
static const uint16_t WATCHDOG_MAX_MS = 60000;
static const uint8_t MAX_PAYLOAD = 128;

static const uint8_t PIN_DIR_BIT = PB0;  // D8
static const uint8_t PIN_PWM_BIT = PB1;  // D9 = OC1A

static const float TWO_PI_F = 6.28318530718f;
static const float RAD_PER_COUNT = TWO_PI_F / COUNTS_PER_REV;

// ---- encoder (x4 quadrature decoding in INT0/INT1) ----
static volatile int32_t encoder_counts;
static volatile uint16_t encoder_errors;  // impossible transitions (both channels changed)
static volatile uint8_t encoder_state;    // bit 0 = A (PD2), bit 1 = B (PD3)

// Step for (old << 2) | new: +1 for A leading B (00 -> 01 -> 11 -> 10 -> 00), -1 backwards,
// 0 no change, 2 impossible.
static const int8_t QDEC[16] = {0, 1, -1, 2, -1, 0, 2, 1, 1, 2, 0, -1, 2, -1, 1, 0};

static inline void encoder_update(void) {
  uint8_t now = (PIND >> 2) & 0x03;
  int8_t step = QDEC[(encoder_state << 2) | now];
  encoder_state = now;
  if (step == 2) {
    encoder_errors++;
  } else {
    encoder_counts += step;
  }
}

ISR(INT0_vect) { encoder_update(); }
ISR(INT1_vect) { encoder_update(); }

// ---- clock: micros() extended to 64 bits ----
static uint32_t clock_last, clock_high;

static uint64_t clock_us(void) {  // call with interrupts disabled
  uint32_t now = micros();
  if (now < clock_last) clock_high++;
  clock_last = now;
  return ((uint64_t)clock_high << 32) | now;
}

// ---- controller state (shared between the main loop and the timer interrupt) ----
static volatile float target_speed;   // commanded [rad/s]
static volatile uint8_t hard_stop;    // STOP / watchdog: set the reference to 0 at once
static volatile uint32_t tick_ms;
static volatile uint32_t last_feed_ms;
static volatile uint16_t watchdog_ms = WATCHDOG_DEFAULT_MS;
static volatile uint8_t watchdog_tripped;

// Owned by the control step.
static float reference_speed;  // ramped towards target_speed [rad/s]
static float angle_error_rad;  // integral of the speed error = reference angle - encoder angle
static float speed_filtered;   // [rad/s]
static uint8_t stopped;        // after STOP / the watchdog: bridge off until a non-zero target
static int32_t last_counts;
static uint8_t control_phase;
static volatile uint8_t in_control;

static void set_duty(float duty) {
  if (duty > MAX_DUTY) duty = MAX_DUTY;
  if (duty < -MAX_DUTY) duty = -MAX_DUTY;
  if (duty >= 0.0f) {
    PORTB |= _BV(PIN_DIR_BIT);
  } else {
    PORTB &= ~_BV(PIN_DIR_BIT);
    duty = -duty;
  }
  uint16_t compare = (uint16_t)(duty * (PWM_TOP + 1) + 0.5f);
  if (compare == 0) {
    // Fast PWM would still give a one-clock pulse at OCR1A = 0: disconnect the pin instead.
    TCCR1A &= ~_BV(COM1A1);
    PORTB &= ~_BV(PIN_PWM_BIT);
  } else {
    if (compare > PWM_TOP) compare = PWM_TOP + 1;  // > TOP: constantly high
    OCR1A = compare;
    TCCR1A |= _BV(COM1A1);
  }
}

static void control_step(void) {
  int32_t counts;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { counts = encoder_counts; }
  int32_t delta = counts - last_counts;
  last_counts = counts;
  float measured = (float)delta * (RAD_PER_COUNT / DT_S);
  speed_filtered += SPEED_FILTER * (measured - speed_filtered);

  float target = target_speed;
  if (hard_stop) {
    hard_stop = 0;
    stopped = 1;
  }
  if (stopped && target != 0.0f) stopped = 0;  // a SPEED after the stop: ramp from rest
  if (stopped) {
    reference_speed = 0.0f;
    angle_error_rad = 0.0f;
    set_duty(0.0f);
    return;
  }
  float step = MAX_ACCEL_RAD_S2 * DT_S;
  if (target > reference_speed + step) {
    reference_speed += step;
  } else if (target < reference_speed - step) {
    reference_speed -= step;
  } else {
    reference_speed = target;
  }
  angle_error_rad += reference_speed * DT_S - (float)delta * RAD_PER_COUNT;

  float feed_forward = reference_speed / NO_LOAD_SPEED_RAD_S;
  float proportional = KP * (reference_speed - speed_filtered);
  float duty = feed_forward + proportional + KI * angle_error_rad;
  if (duty > MAX_DUTY || duty < -MAX_DUTY) {  // anti-windup: clamp the integral state
    float limit = duty > 0.0f ? MAX_DUTY : -MAX_DUTY;
    angle_error_rad = (limit - feed_forward - proportional) / KI;
    duty = limit;
  }
  if (reference_speed == 0.0f && target == 0.0f) {
    // A SPEED 0 ramp has ended: the bridge off, as after STOP. (Holding the reference angle
    // left the crank some counts behind it and a duty of ~0.03 below the friction for ever.)
    stopped = 1;
    angle_error_rad = 0.0f;
    duty = 0.0f;
  }
  set_duty(duty);
}

// 1 kHz: timekeeping and the watchdog with interrupts off, then the control step with them on.
ISR(TIMER2_COMPA_vect, ISR_NOBLOCK) {
  uint8_t run_control = 0;
  ATOMIC_BLOCK(ATOMIC_FORCEON) {
    uint32_t now = ++tick_ms;
    clock_us();  // sees every 32-bit wrap of micros()
    uint16_t timeout = watchdog_ms;
    if (timeout != 0 && now - last_feed_ms > timeout) {
      if (!watchdog_tripped) {
        watchdog_tripped = 1;
        target_speed = 0.0f;
        hard_stop = 1;
      }
    }
    if (++control_phase >= CONTROL_DIVIDER && !in_control) {
      control_phase = 0;
      in_control = 1;
      run_control = 1;
    }
  }
  if (run_control) {
    control_step();
    in_control = 0;
  }
}

// ---- protocol ----
static char reply_buf[MAX_PAYLOAD + 8];
static char line_buf[MAX_PAYLOAD + 8];
static uint8_t line_len;
static uint8_t line_overflow;
static uint8_t line_bad_byte;

static void send_reply(const char *payload) {
  uint8_t x = 0;
  for (const char *p = payload; *p; p++) x ^= (uint8_t)*p;
  static const char DIGITS[] = "0123456789ABCDEF";
  Serial.print(payload);
  Serial.write('*');
  Serial.write(DIGITS[x >> 4]);
  Serial.write(DIGITS[x & 0x0F]);
  Serial.write('\n');
}

// reply_buf = prefix + text with '*' removed, cut to fit one payload.
static const char *reply_with(const char *prefix, const char *text) {
  uint8_t n = 0;
  for (const char *p = prefix; *p && n < MAX_PAYLOAD; p++) reply_buf[n++] = *p;
  for (const char *p = text; *p && n < MAX_PAYLOAD; p++) {
    if (*p != '*') reply_buf[n++] = *p;
  }
  reply_buf[n] = 0;
  return reply_buf;
}

static int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

static char *u64_to_text(uint64_t v, char *out) {  // decimal, one 64-bit division
  const uint32_t BILLION = 1000000000UL;
  uint32_t high = (uint32_t)(v / BILLION);
  uint32_t low = (uint32_t)(v - (uint64_t)high * BILLION);
  if (high == 0) {
    ultoa(low, out, 10);
    return out;
  }
  ultoa(high, out, 10);
  char *p = out + strlen(out);
  char digits[11];
  ultoa(low, digits, 10);
  for (uint8_t pad = (uint8_t)(9 - strlen(digits)); pad > 0; pad--) *p++ = '0';
  strcpy(p, digits);
  return out;
}

static void feed_watchdog(void) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { last_feed_ms = tick_ms; }
}

static const char *const COMMANDS[] = {"ID?", "SPEED", "SPEED?", "STOP",
                                       "ANGLE?", "HB", "WATCHDOG", "WATCHDOG?"};

static bool known_command(const char *word) {
  for (uint8_t i = 0; i < sizeof(COMMANDS) / sizeof(COMMANDS[0]); i++) {
    if (strcmp(word, COMMANDS[i]) == 0) return true;
  }
  return false;
}

// Splits payload in place into at most 3 words; returns the number of words (3 = too many).
static uint8_t split_words(char *payload, char *words[3]) {
  uint8_t n = 0;
  char *p = payload;
  while (*p) {
    while (*p == ' ') p++;
    if (!*p) break;
    if (n == 3) return 3;
    words[n++] = p;
    while (*p && *p != ' ') p++;
    if (*p) *p++ = 0;
  }
  return n;
}

static const char *handle_command(char *payload) {
  char *words[3] = {0, 0, 0};
  uint8_t n = split_words(payload, words);
  if (n == 0) return "ERR empty";
  const char *word = words[0];
  if (known_command(word)) feed_watchdog();
  char text[40];

  if (n == 1 && strcmp(word, "ID?") == 0) {
    ultoa(PROTOCOL_VERSION, text, 10);
    strcpy(reply_buf, "ID ");
    strcat(reply_buf, DEVICE_NAME);
    strcat(reply_buf, " ");
    strcat(reply_buf, text);
    return reply_buf;
  }
  if (n == 1 && (strcmp(word, "HB") == 0)) return "OK";
  if (n == 1 && strcmp(word, "STOP") == 0) {
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
      target_speed = 0.0f;
      hard_stop = 1;
    }
    return "OK";
  }
  if (n == 1 && strcmp(word, "SPEED?") == 0) {
    float held;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { held = target_speed; }
    dtostrf(held, 0, 6, text);
    return reply_with("SPEED ", text);
  }
  if (n == 1 && strcmp(word, "ANGLE?") == 0) {
    int32_t counts;
    uint64_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
      counts = encoder_counts;
      t = clock_us();
    }
    char digits[24];
    ltoa(counts, text, 10);
    strcpy(reply_buf, "ANGLE ");
    strcat(reply_buf, text);
    strcat(reply_buf, " ");
    strcat(reply_buf, u64_to_text(t, digits));
    return reply_buf;
  }
  if (n == 1 && strcmp(word, "WATCHDOG?") == 0) {
    uint16_t timeout;
    uint8_t tripped;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
      timeout = watchdog_ms;
      tripped = watchdog_tripped;
    }
    utoa(timeout, text, 10);
    strcpy(reply_buf, "WATCHDOG ");
    strcat(reply_buf, text);
    strcat(reply_buf, tripped ? " 1" : " 0");
    return reply_buf;
  }
  if (n == 2 && strcmp(word, "WATCHDOG") == 0) {
    const char *arg = words[1];
    uint8_t len = (uint8_t)strlen(arg);
    bool digits = len > 0 && len <= 5;
    for (uint8_t i = 0; digits && i < len; i++) digits = isdigit((unsigned char)arg[i]);
    uint32_t value = digits ? strtoul(arg, 0, 10) : 1;
    if (!digits || (value != 0 && (value < WATCHDOG_MIN_MS || value > WATCHDOG_MAX_MS))) {
      return reply_with("ERR bad-argument ", arg);
    }
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { watchdog_ms = (uint16_t)value; }
    return "OK";
  }
  if (n == 2 && strcmp(word, "SPEED") == 0) {
    const char *arg = words[1];
    char *end = 0;
    double value = strtod(arg, &end);
    if (end == arg || *end != 0 || !isfinite(value)) return reply_with("ERR bad-argument ", arg);
    if (fabs(value) > MAX_SPEED_RAD_S) {
      dtostrf(MAX_SPEED_RAD_S, 0, 6, text);
      return reply_with("ERR limit ", text);
    }
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
      target_speed = (float)value;
      watchdog_tripped = 0;
    }
    return "OK";
  }
  return reply_with("ERR unknown-command ", word);
}

// One complete line (without the newline): check the frame, then the command.
static void handle_line(void) {
  char *line = line_buf;
  uint8_t n = line_len;
  if (n > 0 && line[n - 1] == '\r') n--;
  line[n] = 0;
  if (line_overflow) {
    send_reply("ERR bad-frame line longer than 128 bytes");
    return;
  }
  for (uint8_t i = 0; i < n; i++) {
    if (line[i] < 0x20 || line[i] > 0x7E) line_bad_byte = 1;
  }
  if (line_bad_byte) {
    send_reply("ERR bad-frame line holds non-printable bytes");
    return;
  }
  char *star = strrchr(line, '*');
  if (star) {
    int high = hex_value(star[1]), low = high < 0 ? -1 : hex_value(star[2]);
    if (high < 0 || low < 0 || star[3] != 0) {
      send_reply("ERR bad-frame checksum must be two hex digits");
      return;
    }
    uint8_t x = 0;
    for (char *p = line; p < star; p++) x ^= (uint8_t)*p;
    if (x != (uint8_t)((high << 4) | low)) {
      send_reply("ERR bad-frame checksum mismatch");
      return;
    }
    *star = 0;
  }
  send_reply(handle_command(line));
}

void setup() {
  // Bridge outputs low (no drive) before anything else.
  PORTB &= ~(_BV(PIN_DIR_BIT) | _BV(PIN_PWM_BIT));
  DDRB |= _BV(PIN_DIR_BIT) | _BV(PIN_PWM_BIT);

  // Encoder inputs with pull-ups (open-collector Hall encoders), any-change interrupts.
  DDRD &= ~(_BV(PD2) | _BV(PD3));
  PORTD |= _BV(PD2) | _BV(PD3);
  encoder_state = (PIND >> 2) & 0x03;
  EICRA = _BV(ISC10) | _BV(ISC00);
  EIFR = _BV(INTF0) | _BV(INTF1);
  EIMSK = _BV(INT0) | _BV(INT1);

  // Timer1: fast PWM, TOP = ICR1 (mode 14), no prescaler: 20 kHz; OC1A connected on demand.
  TCCR1A = _BV(WGM11);
  TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS10);
  ICR1 = PWM_TOP;
  OCR1A = 0;

  // Timer2: CTC, prescaler 128, OCR2A = 124: 1 kHz control tick.
  TCCR2A = _BV(WGM21);
  TCCR2B = _BV(CS22) | _BV(CS20);
  OCR2A = 124;
  TIMSK2 = _BV(OCIE2A);

  Serial.begin(BAUD);
}

void loop() {
  while (Serial.available() > 0) {
    int c = Serial.read();
    if (c == '\n') {
      handle_line();
      line_len = 0;
      line_overflow = 0;
      line_bad_byte = 0;
      continue;
    }
    if (line_len >= MAX_PAYLOAD + 4) {  // payload + "*HH" + "\r"
      line_overflow = 1;
      continue;
    }
    line_buf[line_len++] = (char)c;
  }
}
