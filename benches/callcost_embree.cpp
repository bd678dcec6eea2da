// Embree's side of benches/callcost.c: the same rays (benches/callcost_rays.h), rtcIntersect1 and
// rtcOccluded1 on Bunny built at HIGH quality, so that instructions and cycles per call can be
// counted for both libraries the same way.
//
// Build (Debian's libembree-dev) and run, from the repository:
//   c++ -O2 -g benches/callcost_embree.cpp -lembree3 -o callcost_embree
//   ./callcost_embree "$KDRAY_SCENES/bunny.obj" KIND 4096 40    # TSC cycles per call, min of 40 batches
// Instructions (under valgrind, which hides AVX-512, Embree runs its AVX2 kernels, as kdray's
// dispatch picks its AVX2 entry points there):
//   valgrind --tool=callgrind --collect-atstart=no '--toggle-collect=*run_calls*'
//     ./callcost_embree "$KDRAY_SCENES/bunny.obj" KIND 4096      (one command)
// The OBJ reader takes vertices and triangles (`f a b c`, with or without `/t/n` parts), enough
// for bunny.obj. x86-64 only (the TSC).
#include <embree3/rtcore.h>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>
#include "callcost_rays.h"

float sink;

__attribute__((noinline)) void run_calls(RTCScene s, int kind, int n) {
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  for (int i = 0; i < n; ++i) {
    float o[3], d[3];
    callcost_ray(kind, i, o, d);
    RTCRayHit rh;
    rh.ray.org_x = o[0]; rh.ray.org_y = o[1]; rh.ray.org_z = o[2]; rh.ray.tnear = 0.0f;
    rh.ray.dir_x = d[0]; rh.ray.dir_y = d[1]; rh.ray.dir_z = d[2]; rh.ray.time = 0.0f;
    rh.ray.tfar = INFINITY; rh.ray.mask = ~0u; rh.ray.id = 0; rh.ray.flags = 0;
    if (kind == 3) {
      rtcOccluded1(s, &ctx, &rh.ray);
      sink += rh.ray.tfar;
    } else {
      rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
      rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
      rtcIntersect1(s, &ctx, &rh);
      sink += rh.hit.u;
    }
  }
}

static bool read_obj(const char *path, std::vector<float> &v, std::vector<unsigned> &tri) {
  FILE *f = std::fopen(path, "r");
  if (!f) return false;
  char line[1024];
  while (std::fgets(line, sizeof line, f)) {
    if (line[0] == 'v' && line[1] == ' ') {
      float x, y, z;
      if (std::sscanf(line + 2, "%f %f %f", &x, &y, &z) == 3) v.insert(v.end(), {x, y, z});
    } else if (line[0] == 'f' && line[1] == ' ') {
      unsigned a, b, c;
      if (std::sscanf(line + 2, "%u%*[^ ] %u%*[^ ] %u", &a, &b, &c) == 3 ||
          std::sscanf(line + 2, "%u %u %u", &a, &b, &c) == 3)
        tri.insert(tri.end(), {a - 1, b - 1, c - 1});
    }
  }
  std::fclose(f);
  return !tri.empty();
}

static void run_void(void *s, int kind, int n) { run_calls(static_cast<RTCScene>(s), kind, n); }

int main(int argc, char **argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s BUNNY.OBJ [KIND 0-3] [CALLS] [BATCHES]\n", argv[0]);
    return 2;
  }
  int kind = argc > 2 ? std::atoi(argv[2]) : 0, n = argc > 3 ? std::atoi(argv[3]) : 4096;
  std::vector<float> v;
  std::vector<unsigned> tri;
  if (!read_obj(argv[1], v, tri)) {
    std::fprintf(stderr, "callcost_embree: cannot read %s (the scenes are in $KDRAY_SCENES)\n", argv[1]);
    return 1;
  }
  RTCDevice dev = rtcNewDevice(nullptr);
  RTCScene s = rtcNewScene(dev);
  rtcSetSceneBuildQuality(s, RTC_BUILD_QUALITY_HIGH);
  RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
  rtcSetGeometryBuildQuality(g, RTC_BUILD_QUALITY_HIGH);
  std::memcpy(rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 12, v.size() / 3),
              v.data(), v.size() * 4);
  std::memcpy(rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 12, tri.size() / 3),
              tri.data(), tri.size() * 4);
  rtcCommitGeometry(g);
  rtcAttachGeometry(s, g);
  rtcReleaseGeometry(g);
  rtcCommitScene(s);
  run_calls(s, kind, 64);
  if (argc > 4) {
    callcost_time(run_void, s, kind, n, std::atoi(argv[4]));
  } else {
    run_calls(s, kind, n);
  }
  std::printf("%f\n", sink);
  rtcReleaseScene(s);
  rtcReleaseDevice(dev);
}
