// What benches/callcost.c and benches/callcost_embree.cpp share: ray `i` of a batch of one kind,
// and the timing of batches.
//
//   kind 0: rays that miss the scene's box     kind 1: rays into the image middle
//   kind 2: incoherent rays (random points of the box, random directions)
//   kind 3: the same rays as 2 (the drivers trace them for occlusion)
#ifndef CALLCOST_RAYS_H
#define CALLCOST_RAYS_H
#include <stdint.h>
#include <stdio.h>
#include <x86intrin.h>

static inline void callcost_ray(int kind, int i, float o[3], float d[3]) {
  float x = (i % 64) / 64.0f - 0.5f, y = (i / 64 % 64) / 64.0f - 0.5f;
  // Bunny's box is about [-0.095, 0.061] x [0.033, 0.187] x [-0.062, 0.059].
  o[0] = -0.02f; o[1] = 0.11f; o[2] = 0.5f;
  d[0] = x * 0.05f; d[1] = y * 0.05f; d[2] = -1.0f;
  if (kind == 0) { d[0] = -d[0]; d[1] = -d[1]; d[2] = 1.0f; }
  if (kind >= 2) {
    // Incoherent: random origins in Bunny's box, random directions.
    static uint32_t seed = 1;
    float q[6];
    for (int k = 0; k < 6; ++k) { seed = seed * 1664525u + 1013904223u; q[k] = (seed >> 8) / 16777216.0f; }
    o[0] = -0.095f + 0.156f * q[0]; o[1] = 0.033f + 0.154f * q[1]; o[2] = -0.062f + 0.121f * q[2];
    d[0] = q[3] - 0.5f; d[1] = q[4] - 0.5f; d[2] = q[5] - 0.5f;
  }
}

// TSC cycles per call of `run(scene, kind, n)` (n calls): the minimum and mean of `batches`.
static inline void callcost_time(void (*run)(void *, int, int), void *scene, int kind, int n,
                                 int batches) {
  double best = 1e300, sum = 0;
  for (int b = 0; b < batches; ++b) {
    unsigned long long c0 = __rdtsc();
    run(scene, kind, n);
    double c = (double)(__rdtsc() - c0) / n;
    if (c < best) best = c;
    sum += c;
  }
  printf("kind %d: min %.1f mean %.1f cycles/call\n", kind, best, sum / batches);
}
#endif
