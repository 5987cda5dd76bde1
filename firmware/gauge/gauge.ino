// robochlam strain-gauge ADC: Arduino Uno (ATmega328P, 16 MHz).
//
// Samples the bridge amplifier's output on A0 at 1 kHz and streams one line per sample,
// unprompted (docs/serial_protocols.md, "Strain-gauge ADC stream"):
//
//     <seq>,<t_us>,<microvolts>*<HH>\n
//
// Timing: Timer1 in CTC mode (16 MHz / 8 / 2000 = 1000 Hz exactly, crystal accuracy) starts a
// burst of OVERSAMPLE conversions every millisecond; each conversion restarts the next from the
// ADC interrupt. Nothing waits in a delay: sampling lives in the two interrupts, the main loop
// only formats lines into a transmit ring that the UART empties by its own interrupt.
//
// ADC: reference AVCC (the bridge is excited from the same 5 V: ratiometric), prescaler 128
// = 125 kHz ADC clock, inside the 50..200 kHz the datasheet asks for full 10-bit resolution
// (ATmega328P datasheet, 24.4); a conversion takes 13 ADC clocks = 104 us, so 8 conversions
// (832 us) fit in one period. Their sum (0..8184) is the sample: averaging 8 conversions
// divides white noise by sqrt(8) and, with about 1 LSB of noise on the input, adds 1.5 bits
// (Atmel AVR121). Microvolts = (sum + OVERSAMPLE / 2) * VREF_UV / (1024 * OVERSAMPLE), rounded
// (each code read as the middle of its bin).
//
// t_us is the device clock at the sample: the Timer1 tick (ms since the timer started, the
// first sample at tick 1) times 1000 plus the mean sample-and-hold instant of the burst
// (SAMPLE_CENTER_US after the tick). It wraps with the
// 32-bit millisecond counter (after 49.7 days), as seq does.
//
// Serial: 500000 baud 8N1 (16 MHz / 8 / 4: exact, 0 % error). 1000 lines/s of up to 37 bytes
// need 37 kB/s; 115200 baud carries only 11.5 kB/s, so the host must open the port at 500000
// (rig file: strain_gauge.baudrate: 500000; the Uno's USB bridge sets its UART from it). A line
// that finds no room in the ring is dropped whole, and seq still counts it: the host sees
// the gap, never a damaged or silently missing sample.

#include <avr/interrupt.h>
#include <avr/io.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#ifndef GAUGE_BAUD
#define GAUGE_BAUD 500000UL  // the tests also build a 115200-baud variant to show the drops
#endif
static const uint32_t BAUD = GAUGE_BAUD;
static const uint8_t OVERSAMPLE = 8;
static const uint32_t VREF_UV = 5000000UL;  // AVCC; measure yours and set it here
// Mean sample-and-hold instant of the burst after the tick: Timer1 interrupt latency (3 us) +
// S/H 1.5 ADC clocks (12 us) + 3.5 conversion spacings of 13 ADC clocks + the ADC interrupt
// latency (107 us): 392 us (measured in the simulator; interrupts of Timer0 and the UART shift
// single conversions by up to 3 us).
static const uint16_t SAMPLE_CENTER_US = 392;
static const uint8_t ADC_CHANNEL = 0;          // A0

// ---- transmit ring (UART data-register-empty interrupt drains it) ----
// 256 bytes with 8-bit indices: every index access is a single, atomic byte access.
static volatile uint8_t tx_buf[256];
static volatile uint8_t tx_head;  // written by the main loop only
static volatile uint8_t tx_tail;  // written by the interrupt only

static uint8_t tx_free(void) { return (uint8_t)(255 - (uint8_t)(tx_head - tx_tail)); }

static void tx_put(const char *data, uint8_t n) {  // caller checked tx_free() >= n
  uint8_t head = tx_head;
  for (uint8_t i = 0; i < n; i++) tx_buf[head++] = (uint8_t)data[i];
  tx_head = head;
  UCSR0B |= _BV(UDRIE0);
}

ISR(USART_UDRE_vect) {
  uint8_t tail = tx_tail;
  if (tail == tx_head) {
    UCSR0B &= ~_BV(UDRIE0);
    return;
  }
  UDR0 = tx_buf[tail];
  tx_tail = (uint8_t)(tail + 1);
}

// ---- samples: interrupts produce, the main loop consumes ----
struct Sample {
  uint32_t seq;
  uint32_t tick_ms;
  uint16_t sum;
};
static const uint8_t SAMPLE_SLOTS = 16;  // power of two: 16 ms of slack for the main loop
static volatile Sample samples[SAMPLE_SLOTS];
static volatile uint8_t sample_head, sample_tail;
static volatile uint32_t next_seq;
static volatile uint32_t tick_ms;
static volatile uint32_t burst_tick;
static volatile uint16_t adc_sum;
static volatile uint8_t adc_count;
static volatile uint8_t adc_busy;
static volatile uint32_t lost_samples;  // no slot, or a burst overran its period

ISR(TIMER1_COMPA_vect) {
  uint32_t tick = ++tick_ms;  // the device clock: ms since Timer1 started
  if (adc_busy) {  // the previous burst is not done (cannot happen at these settings)
    lost_samples++;
    next_seq++;
    return;
  }
  adc_busy = 1;
  adc_sum = 0;
  adc_count = 0;
  burst_tick = tick;
  ADCSRA |= _BV(ADSC);
}

ISR(ADC_vect) {
  uint16_t value = ADC;
  uint8_t count = adc_count + 1;
  if (count < OVERSAMPLE) ADCSRA |= _BV(ADSC);  // restart at once: back-to-back conversions
  adc_sum += value;
  adc_count = count;
  if (count < OVERSAMPLE) return;
  adc_busy = 0;
  uint32_t seq = next_seq++;
  uint8_t head = sample_head, next = (head + 1) & (SAMPLE_SLOTS - 1);
  if (next == sample_tail) {  // the main loop fell 16 samples behind: this one is lost
    lost_samples++;
    return;
  }
  samples[head].seq = seq;
  samples[head].tick_ms = burst_tick;
  samples[head].sum = adc_sum;
  sample_head = next;
}

// ---- formatting ----
static char hex_digit(uint8_t v) { return (char)(v < 10 ? '0' + v : 'A' + v - 10); }

// Appends "*HH\n" (XOR of payload[0..n)) and returns the new length.
static uint8_t add_checksum(char *line, uint8_t n) {
  uint8_t x = 0;
  for (uint8_t i = 0; i < n; i++) x ^= (uint8_t)line[i];
  line[n++] = '*';
  line[n++] = hex_digit(x >> 4);
  line[n++] = hex_digit(x & 0x0F);
  line[n++] = '\n';
  return n;
}

// Each code stands for the middle of its bin, (code + 1/2) LSB (the datasheet's transfer
// function floors): uV = (2 sum + N) * VREF_UV / (2048 N), rounded; with VREF_UV = 5e6 and N = 8
// that is (2 sum + 8) * 78125 / 256, at most 16376 * 78125 < 2^31.
static int32_t sum_to_microvolts(uint16_t sum) {
  const uint32_t num = VREF_UV / 64UL;                  // 78125
  const uint32_t den = 2048UL * OVERSAMPLE / 64UL;      // 256
  uint32_t twice = 2UL * sum + OVERSAMPLE;
  return (int32_t)((twice * num + den / 2) / den);
}

// "<seq>,<t_us>,<uV>" into line; returns its length (at most 10 + 1 + 13 + 1 + 8 = 33).
static uint8_t format_sample(char *line, uint32_t seq, uint32_t ms, int32_t microvolts) {
  char *p = line;
  ultoa(seq, p, 10);
  p += strlen(p);
  *p++ = ',';
  if (ms > 0) {  // t_us = ms * 1000 + SAMPLE_CENTER_US, printed without 64-bit arithmetic
    ultoa(ms, p, 10);
    p += strlen(p);
    uint16_t c = SAMPLE_CENTER_US;
    *p++ = (char)('0' + c / 100);
    *p++ = (char)('0' + (c / 10) % 10);
    *p++ = (char)('0' + c % 10);
  } else {
    utoa(SAMPLE_CENTER_US, p, 10);
    p += strlen(p);
  }
  *p++ = ',';
  ltoa(microvolts, p, 10);
  p += strlen(p);
  return (uint8_t)(p - line);
}

static void send_text(const char *text) {  // boot only: waits for room
  uint8_t n = (uint8_t)strlen(text);
  while (tx_free() < n) {
  }
  tx_put(text, n);
}

void setup() {
  // UART: 500000 baud (U2X: 16 MHz / (8 * (3 + 1))), 8N1, transmit only.
  UCSR0A = _BV(U2X0);
  UBRR0 = (uint16_t)(F_CPU / (8UL * BAUD) - 1);
  UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
  UCSR0B = _BV(TXEN0);

  // ADC: AVCC reference, channel A0, prescaler 128, interrupt on completion. One throw-away
  // conversion first (the first after enabling takes 25 ADC clocks instead of 13).
  ADMUX = _BV(REFS0) | (ADC_CHANNEL & 0x07);
  DIDR0 = _BV(ADC_CHANNEL);  // no digital input buffer on the analog pin
  ADCSRB = 0;
  ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
  ADCSRA |= _BV(ADSC);
  while (ADCSRA & _BV(ADSC)) {
  }
  ADCSRA |= _BV(ADIE);

  // Banner: no checksum, so the host counts it as one garbage line and skips it.
  send_text("# robochlam-gauge 1: 1000 Hz, 8x oversampling, AVCC 5.000 V, uV on A0\n");

  // Timer1: CTC (TOP = OCR1A), prescaler 8: 2 MHz / 2000 = 1 kHz.
  cli();
  TCCR1A = 0;
  TCCR1B = _BV(WGM12) | _BV(CS11);
  TCNT1 = 0;
  OCR1A = 1999;
  TIFR1 = _BV(OCF1A);
  TIMSK1 = _BV(OCIE1A);
  sei();
}

void loop() {
  if (sample_tail == sample_head) return;
  uint8_t tail = sample_tail;
  Sample s;
  s.seq = samples[tail].seq;
  s.tick_ms = samples[tail].tick_ms;
  s.sum = samples[tail].sum;
  sample_tail = (tail + 1) & (SAMPLE_SLOTS - 1);

  char line[48];
  uint8_t n = format_sample(line, s.seq, s.tick_ms, sum_to_microvolts(s.sum));
  n = add_checksum(line, n);
  if (tx_free() >= n) {
    tx_put(line, n);
  } else {
    lost_samples++;  // dropped whole; the next line's seq shows the gap
  }
}
