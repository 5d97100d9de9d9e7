/*
 * evkit encoder board firmware (Arduino Uno, ATmega328P).
 *
 * Reads the two rear-wheel quadrature encoders and streams protocol 2 every 5 ms: sequence
 * number, board time in microseconds and the two cumulative signed counts. It computes nothing
 * else: odometry lives on the host (wheel-odom), see NOTES item 8.
 *
 * Wiring: left encoder A -> D2 (INT0), B -> D4; right encoder A -> D3 (INT1), B -> D5.
 * Decoding is x1 (rising edge of A, direction from B): 100 counts per wheel revolution with the
 * vehicle's 100-pulse encoders. Flip LEFT_SIGN / RIGHT_SIGN so that forward motion counts up.
 *
 * Serial: 115200 baud 8N1 over USB. 20 bytes every 5 ms = 4000 B/s (35 % of the line).
 * The Uno resets when the host opens the port (DTR); the host driver detects the restart
 * (board time goes back) and keeps its totals continuous.
 *
 * Not built by CI. Build with the Arduino IDE or `arduino-cli compile -b arduino:avr:uno`.
 * The frame format is checked on the host by test/frame_test.cpp against the golden vectors
 * shared with vehicle-hal (vehicle-hal/tests/golden/encoder_frames.txt).
 */
#include "encoder_frame.h"

static const uint8_t LEFT_A = 2, LEFT_B = 4, RIGHT_A = 3, RIGHT_B = 5;
static const int8_t LEFT_SIGN = 1, RIGHT_SIGN = -1; /* the right encoder is mirrored */
static const uint32_t PERIOD_US = 5000;

static volatile int32_t left_count = 0;
static volatile int32_t right_count = 0;
static uint32_t next_us;
static uint8_t seq = 0;

static void on_left() {
  /* Wrapping arithmetic on purpose: the host unwraps 32-bit counts. */
  left_count = (int32_t)((uint32_t)left_count + (uint32_t)(digitalRead(LEFT_B) ? -LEFT_SIGN : LEFT_SIGN));
}

static void on_right() {
  right_count = (int32_t)((uint32_t)right_count + (uint32_t)(digitalRead(RIGHT_B) ? -RIGHT_SIGN : RIGHT_SIGN));
}

void setup() {
  pinMode(LEFT_A, INPUT_PULLUP);
  pinMode(LEFT_B, INPUT_PULLUP);
  pinMode(RIGHT_A, INPUT_PULLUP);
  pinMode(RIGHT_B, INPUT_PULLUP);
  attachInterrupt(digitalPinToInterrupt(LEFT_A), on_left, RISING);
  attachInterrupt(digitalPinToInterrupt(RIGHT_A), on_right, RISING);
  Serial.begin(115200);
  next_us = micros() + PERIOD_US;
}

void loop() {
  uint32_t now = micros();
  if ((int32_t)(now - next_us) < 0) {
    return;
  }
  next_us += PERIOD_US;
  noInterrupts();
  int32_t l = left_count;
  int32_t r = right_count;
  interrupts();
  uint8_t frame[ENC_FRAME_LEN];
  enc_build_frame(frame, seq++, now, l, r);
  Serial.write(frame, ENC_FRAME_LEN);
}
