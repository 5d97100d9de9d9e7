// Host-side test of the firmware's frame builder against the golden vectors shared with
// vehicle-hal. Run from the repository root (one line):
//   g++ -std=c++11 -Wall -Wextra -Werror -I examples/firmware/encoder_board
//       examples/firmware/encoder_board/test/frame_test.cpp -o /tmp/frame_test
//   /tmp/frame_test vehicle-hal/tests/golden/encoder_frames.txt
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "encoder_frame.h"

int main(int argc, char **argv) {
  const char *path = argc > 1 ? argv[1] : "vehicle-hal/tests/golden/encoder_frames.txt";
  FILE *f = std::fopen(path, "r");
  if (!f) {
    std::fprintf(stderr, "cannot open %s\n", path);
    return 2;
  }
  if (enc_crc16((const uint8_t *)"123456789", 9) != 0x29B1) {
    std::fprintf(stderr, "CRC check value mismatch\n");
    return 1;
  }
  char line[256];
  int rows = 0, failures = 0;
  while (std::fgets(line, sizeof line, f)) {
    if (line[0] == '#' || line[0] == '\n') continue;
    unsigned seq;
    unsigned long t;
    long l, r;
    char hex[64];
    if (std::sscanf(line, "%u %lu %ld %ld %63s", &seq, &t, &l, &r, hex) != 5) {
      std::fprintf(stderr, "bad line: %s", line);
      return 2;
    }
    uint8_t frame[ENC_FRAME_LEN];
    enc_build_frame(frame, (uint8_t)seq, (uint32_t)t, (int32_t)l, (int32_t)r);
    char got[2 * ENC_FRAME_LEN + 1];
    for (int i = 0; i < ENC_FRAME_LEN; i++) std::snprintf(got + 2 * i, 3, "%02x", frame[i]);
    rows++;
    if (std::strcmp(got, hex) != 0) {
      std::fprintf(stderr, "row %d: got %s want %s\n", rows, got, hex);
      failures++;
    }
  }
  std::fclose(f);
  std::printf("%d golden frames, %d mismatches\n", rows, failures);
  return failures == 0 && rows > 0 ? 0 : 1;
}
