// Cycles and instructions per single-ray call: Bunny, 4,096 calls per batch of one kind of ray
// (benches/callcost_rays.h; benches/callcost_embree.cpp makes the same calls into Embree).
//
//   kind 0: rays that miss the scene's box     kind 1: rays into the image middle
//   kind 2: incoherent rays (random points of the box, random directions), kdr_intersect1
//   kind 3: the same rays, kdr_occluded1
//
// Build against the release library (cargo build --release) and run, from the repository:
//   cc -O2 -I include benches/callcost.c target/release/libkdray.a -lpthread -ldl -lm -o callcost
//   ./callcost "$KDRAY_SCENES/bunny.obj" KIND 4096 40    # TSC cycles per call, min of 40 batches
// Instructions, repeatably (a noisy machine's timings are not):
//   valgrind --tool=callgrind --collect-atstart=no --toggle-collect=run_calls
//     ./callcost "$KDRAY_SCENES/bunny.obj" KIND 4096      (one command)
// x86-64 only (the TSC).
#include "kdray.h"
#include "callcost_rays.h"
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
static void check(KdrStatus s, const char *what) {
  if (s != KDR_OK) { fprintf(stderr, "%s: %d\n", what, (int)s); exit(1); }
}
float sink;
__attribute__((noinline)) void run_calls(const KdrScene *s, int kind, int n) {
  for (int i = 0; i < n; ++i) {
    float o[3], d[3];
    callcost_ray(kind, i, o, d);
    KdrRay r = {{o[0], o[1], o[2]}, 0.0f, {d[0], d[1], d[2]}, INFINITY};
    KdrHit h;
    if (kind == 3) {
      int32_t occ;
      check(kdr_occluded1(s, &r, &occ, KDR_TRACE_DEFAULT), "occluded1");
      sink += occ;
    } else {
      check(kdr_intersect1(s, &r, &h, KDR_TRACE_DEFAULT), "intersect1");
      sink += h.u;
    }
  }
}
static void run_void(void *s, int kind, int n) { run_calls((const KdrScene *)s, kind, n); }
int main(int argc, char **argv) {
  if (argc < 2) {
    fprintf(stderr, "usage: %s BUNNY.OBJ [KIND 0-3] [CALLS] [BATCHES]\n", argv[0]);
    return 2;
  }
  int kind = argc > 2 ? atoi(argv[2]) : 0, n = argc > 3 ? atoi(argv[3]) : 4096;
  KdrScene *s;
  check(kdr_scene_create(&s), "create");
  uint32_t id;
  if (kdr_scene_add_obj(s, argv[1], &id) != KDR_OK) {
    fprintf(stderr, "callcost: cannot load %s (the scenes are in $KDRAY_SCENES): %s\n", argv[1],
            kdr_last_error_message());
    return 1;
  }
  KdrBuildOptions o;
  check(kdr_build_options_init(&o), "init");
  check(kdr_scene_build(s, &o), "build");
  run_calls(s, kind, 64);
  if (argc > 4) {
    callcost_time(run_void, s, kind, n, atoi(argv[4]));
  } else {
    run_calls(s, kind, n);
  }
  printf("%f\n", sink);
  kdr_scene_destroy(s);
}
