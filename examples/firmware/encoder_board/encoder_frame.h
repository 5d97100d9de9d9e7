/*
 * Protocol 2 (encoder board -> computer) frame builder, shared by the Arduino sketch and the
 * host-side test (test/frame_test.cpp). Plain C, no Arduino headers. See docs/protocols.md.
 *
 *   offset size field
 *   0      2    sync 0xA5 0x5A
 *   2      1    version 1
 *   3      1    payload length 12
 *   4      1    type 0x10 (encoder counts)
 *   5      1    sequence number
 *   6      4    board time, us since reset (uint32 LE)
 *   10     4    left cumulative count (int32 LE)
 *   14     4    right cumulative count (int32 LE)
 *   18     2    CRC-16/CCITT-FALSE of bytes 2..17 (LE)
 */
#ifndef EVKIT_ENCODER_FRAME_H
#define EVKIT_ENCODER_FRAME_H

#include <stdint.h>

#define ENC_FRAME_LEN 20
#define ENC_PROTOCOL_VERSION 1
#define ENC_TYPE_COUNTS 0x10

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final XOR. */
static inline uint16_t enc_crc16(const uint8_t *p, uint8_t n) {
  uint16_t crc = 0xFFFF;
  while (n--) {
    crc ^= (uint16_t)(*p++) << 8;
    for (uint8_t i = 0; i < 8; i++) {
      crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
  }
  return crc;
}

static inline void enc_put_u32(uint8_t *p, uint32_t v) {
  p[0] = (uint8_t)v;
  p[1] = (uint8_t)(v >> 8);
  p[2] = (uint8_t)(v >> 16);
  p[3] = (uint8_t)(v >> 24);
}

/* Writes one frame into out[ENC_FRAME_LEN]; returns ENC_FRAME_LEN. */
static inline uint8_t enc_build_frame(uint8_t *out, uint8_t seq, uint32_t board_time_us,
                                      int32_t left, int32_t right) {
  out[0] = 0xA5;
  out[1] = 0x5A;
  out[2] = ENC_PROTOCOL_VERSION;
  out[3] = 12;
  out[4] = ENC_TYPE_COUNTS;
  out[5] = seq;
  enc_put_u32(out + 6, board_time_us);
  enc_put_u32(out + 10, (uint32_t)left);
  enc_put_u32(out + 14, (uint32_t)right);
  uint16_t crc = enc_crc16(out + 2, 16);
  out[18] = (uint8_t)crc;
  out[19] = (uint8_t)(crc >> 8);
  return ENC_FRAME_LEN;
}

#endif
