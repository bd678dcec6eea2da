// Side-by-side benchmark: kdray (through its C API) against Intel Embree 3, in one process.
//
// Workload (issue 3): an NxN image (default 1024) of primary rays from a pinhole camera framing the
// scene, traced in 4x4 tiles, plus one shadow ray per hit toward a point light; T threads
// (default 2) take tiles from an atomic counter. Packets: kdr_intersect16 / kdr_occluded16 against
// rtcIntersect16 / rtcOccluded16. Single rays: kdr_intersect1 / kdr_occluded1 against
// rtcIntersect1 / rtcOccluded1. Contestants alternate within every round so machine drift hits all
// of them alike; figures are medians over the rounds with their min..max.
//
// Incoherent workloads (issue 14), on one thread and on T: random rays (origins in the scene's box,
// random directions) and one diffuse bounce per primary hit of the model inside a closed room,
// each traced with kdr_intersect1 / rtcIntersect1, kdr_intersect_stream / rtcIntersect1M and
// kdr_occluded1 / rtcOccluded1 over ray arrays made beforehand, the same rays for both.
//
// Both libraries get the very same triangles, in the same order, from one OBJ loader below that
// triangulates exactly as tobj does inside kdr_scene_add_obj (checked at run time), so prim ids
// can be compared pixel by pixel.
//
// Run through benches/embree.sh; `--help` lists the options.

#include <embree3/rtcore.h>
#include <kdray.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>
#include <time.h>
#include <vector>

#if defined(__SSE__) || defined(__x86_64__) || defined(_M_X64)
#include <pmmintrin.h>
#include <xmmintrin.h>
#include <x86intrin.h>
#define HAVE_FTZ_DAZ 1
#endif

namespace {

// ------------------------------------------------------------------------------------------------
// Small helpers

double now_seconds() {
  using clk = std::chrono::steady_clock;
  return std::chrono::duration<double>(clk::now().time_since_epoch()).count();
}

// Flush-to-zero and denormals-are-zero: Embree's tutorials run this way, and the issue asks for
// both libraries to be measured under the same floating-point mode.
void set_ftz_daz() {
#ifdef HAVE_FTZ_DAZ
  _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
  _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
#endif
}

[[noreturn]] void die(const std::string &msg) {
  std::fprintf(stderr, "embree-bench: %s\n", msg.c_str());
  std::exit(1);
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

struct Spread {
  double med = 0, lo = 0, hi = 0;
};

Spread spread_of(const std::vector<double> &v) {
  Spread s;
  if (v.empty()) return s;
  s.med = median(v);
  s.lo = *std::min_element(v.begin(), v.end());
  s.hi = *std::max_element(v.begin(), v.end());
  return s;
}

std::string fmt_spread(const Spread &s, int prec) {
  char buf[128];
  std::snprintf(buf, sizeof buf, "%.*f [%.*f..%.*f]", prec, s.med, prec, s.lo, prec, s.hi);
  return buf;
}

std::string basename_of(const std::string &p) {
  size_t k = p.find_last_of('/');
  return k == std::string::npos ? p : p.substr(k + 1);
}

struct V3 {
  float x, y, z;
};
V3 operator+(V3 a, V3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
V3 operator-(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
V3 operator*(V3 a, float s) { return {a.x * s, a.y * s, a.z * s}; }
float dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
V3 cross(V3 a, V3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
V3 normalize(V3 a) {
  float l = std::sqrt(dot(a, a));
  return l > 0 ? a * (1.0f / l) : a;
}
bool finite3(V3 a) { return std::isfinite(a.x) && std::isfinite(a.y) && std::isfinite(a.z); }

// ------------------------------------------------------------------------------------------------
// OBJ loading, the way tobj 4 does it with kdray's options (triangulate = true,
// single_index = false, points and lines kept): every 'f' or 'l' record becomes a fan
// (a,b,c), (a,c,d), ...; one index gives (a,a,a), two give (a,b,b) (degenerate, never hit, but
// they hold an id). Groups, objects and materials only split tobj's models, which kdray
// concatenates in file order, so the triangle order is the order of the records in the file.

struct Mesh {
  std::string path;
  std::vector<float> vertices;  // xyz, tightly packed
  std::vector<uint32_t> indices;  // 3 per triangle
  std::vector<V3> normals;  // unit geometric normal per triangle, for the shadow-ray offset
  V3 lo{0, 0, 0}, hi{0, 0, 0};
  size_t triangles() const { return indices.size() / 3; }
  V3 vertex(uint32_t i) const { return {vertices[3 * i], vertices[3 * i + 1], vertices[3 * i + 2]}; }
};

bool load_obj(const std::string &path, Mesh &mesh, std::string &err, bool &missing) {
  std::ifstream in(path);
  missing = false;
  if (!in) {
    missing = errno == ENOENT;
    err = "cannot open '" + path + "': " + std::strerror(errno);
    return false;
  }
  mesh = Mesh{};
  mesh.path = path;
  std::string line;
  std::vector<char *> tok;
  std::vector<long long> face;
  size_t lineno = 0;
  auto where = [&] { return path + ":" + std::to_string(lineno) + ": "; };
  while (std::getline(in, line)) {
    ++lineno;
    // Split in place at whitespace, as Rust's split_whitespace does for ASCII (tobj's tokenizer).
    tok.clear();
    for (char *p = line.data(), *e = p + line.size(); p < e;) {
      while (p < e && std::isspace((unsigned char)*p)) *p++ = '\0';
      if (p == e) break;
      tok.push_back(p);
      while (p < e && !std::isspace((unsigned char)*p)) ++p;
    }
    if (tok.empty()) continue;
    if (!std::strcmp(tok[0], "v")) {
      size_t n = tok.size() - 1;
      if (n < 3) {
        err = where() + "vertex with fewer than 3 coordinates";
        return false;
      }
      float c[3];
      for (int k = 0; k < 3; ++k) {
        char *end = nullptr;
        c[k] = std::strtof(tok[1 + k], &end);
        if (end == tok[1 + k] || *end) {
          err = where() + "bad vertex coordinate '" + tok[1 + k] + "'";
          return false;
        }
      }
      if (n == 4) {  // homogeneous w, which tobj divides out (in f32, as here)
        float w = std::strtof(tok[4], nullptr);
        if (w == 0.0f) {
          err = where() + "vertex w is zero";
          return false;
        }
        for (float &x : c) x /= w;
      }
      mesh.vertices.insert(mesh.vertices.end(), c, c + 3);
    } else if (!std::strcmp(tok[0], "f") || !std::strcmp(tok[0], "l")) {
      face.clear();
      long long npos = (long long)(mesh.vertices.size() / 3);
      for (size_t k = 1; k < tok.size(); ++k) {
        char *slash = std::strchr(tok[k], '/');
        if (slash) *slash = '\0';  // only the position index matters here
        char *end = nullptr;
        long long x = std::strtoll(tok[k], &end, 10);
        if (end == tok[k] || *end) {
          err = where() + "bad face index '" + tok[k] + "'";
          return false;
        }
        face.push_back(x < 0 ? npos + x : x - 1);
      }
      if (face.empty()) continue;
      auto tri = [&](long long a, long long b, long long c) {
        for (long long i : {a, b, c}) mesh.indices.push_back((uint32_t)i);
      };
      for (long long i : face) {
        if (i < 0 || i > 0xFFFFFFFEll) {
          err = where() + "face index out of range";
          return false;
        }
      }
      if (face.size() == 1) {
        tri(face[0], face[0], face[0]);
      } else if (face.size() == 2) {
        tri(face[0], face[1], face[1]);
      } else {
        for (size_t k = 2; k < face.size(); ++k) tri(face[0], face[k - 1], face[k]);
      }
    }
  }
  size_t nv = mesh.vertices.size() / 3;
  for (size_t t = 0; t < mesh.indices.size(); ++t) {
    if (mesh.indices[t] >= nv) {
      err = path + ": triangle " + std::to_string(t / 3) + " uses vertex " +
            std::to_string(mesh.indices[t]) + " of " + std::to_string(nv);
      return false;
    }
  }
  bool any = false;
  mesh.normals.resize(mesh.triangles());
  for (size_t t = 0; t < mesh.triangles(); ++t) {
    V3 v0 = mesh.vertex(mesh.indices[3 * t]), v1 = mesh.vertex(mesh.indices[3 * t + 1]),
       v2 = mesh.vertex(mesh.indices[3 * t + 2]);
    mesh.normals[t] = normalize(cross(v1 - v0, v2 - v0));
    for (V3 v : {v0, v1, v2}) {
      if (!finite3(v)) continue;
      if (!any) {
        mesh.lo = mesh.hi = v;
        any = true;
      }
      mesh.lo = {std::min(mesh.lo.x, v.x), std::min(mesh.lo.y, v.y), std::min(mesh.lo.z, v.z)};
      mesh.hi = {std::max(mesh.hi.x, v.x), std::max(mesh.hi.y, v.y), std::max(mesh.hi.z, v.z)};
    }
  }
  return true;
}

// ------------------------------------------------------------------------------------------------
// Camera, light, rays

struct View {
  int size = 1024;  // image is size x size, size a multiple of 4
  V3 eye, fwd, right, up;  // right and up already scaled by tan(fov/2)
  V3 light;
  float eps = 0;  // shadow-ray origin offset along the normal
};

View make_view(const Mesh &m, int size) {
  View v;
  v.size = size;
  V3 c = (m.lo + m.hi) * 0.5f;
  float r = std::sqrt(dot(m.hi - m.lo, m.hi - m.lo)) * 0.5f;
  if (!(r > 0)) r = 1;
  // Looking from the front (+z), a little from the right and above: y is up in all the scenes.
  V3 back = normalize({0.35f, 0.3f, 1.0f});
  const float half_fov = 0.5f * 45.0f * 3.14159265f / 180.0f;
  float th = std::tan(half_fov);
  V3 fwd = back * -1.0f;
  V3 rgt = normalize(cross(fwd, {0, 1, 0}));
  V3 up = cross(rgt, fwd);
  // Frame the box: the closest eye distance at which all eight corners project into the image,
  // so flat or wide scenes fill it as well as they can.
  float dist = 0;
  for (int k = 0; k < 8; ++k) {
    V3 q = V3{k & 1 ? m.hi.x : m.lo.x, k & 2 ? m.hi.y : m.lo.y, k & 4 ? m.hi.z : m.lo.z} - c;
    float z = dot(q, fwd);
    dist = std::max({dist, std::fabs(dot(q, rgt)) / th - z, std::fabs(dot(q, up)) / th - z});
  }
  dist = dist * 1.02f + 1e-3f * r;
  v.eye = c - fwd * dist;
  v.fwd = fwd;
  v.right = rgt * th;
  v.up = up * th;
  v.light = c + normalize({-0.6f, 1.0f, 0.5f}) * (2.5f * r);
  v.eps = 1e-4f * r;
  return v;
}

void primary_ray(const View &v, int px, int py, V3 &org, V3 &dir) {
  float sx = (2.0f * (px + 0.5f) / v.size - 1.0f);
  float sy = (1.0f - 2.0f * (py + 0.5f) / v.size);
  org = v.eye;
  dir = normalize(v.fwd + v.right * sx + v.up * sy);
}

// Shadow ray for a hit: origin pushed off the surface toward the light's side along the
// triangle's own normal (from the shared mesh, so both libraries build it the same way from
// their t and prim id). Returns false if it cannot be made finite: such rays are never traced,
// which also keeps NaN origins away from Embree.
bool shadow_ray(const Mesh &m, const View &v, V3 org, V3 dir, float t, uint32_t prim, V3 &so,
                V3 &sd, float &tfar) {
  if (prim >= m.normals.size()) return false;  // a bogus id shows up as a differing pixel instead
  V3 p = org + dir * t;
  V3 n = m.normals[prim];
  V3 l = v.light - p;
  float side = dot(n, l) >= 0 ? 1.0f : -1.0f;
  so = p + n * (side * v.eps);
  V3 d = v.light - so;
  float len = std::sqrt(dot(d, d));
  sd = d * (1.0f / len);
  tfar = len * (1.0f - 1e-5f);
  return finite3(so) && finite3(sd) && std::isfinite(tfar) && tfar > 0;
}

// ------------------------------------------------------------------------------------------------
// Per-pixel results and frames

constexpr uint32_t NONE = 0xFFFFFFFFu;

struct Image {
  std::vector<uint32_t> prim, geom;
  std::vector<float> t;
  std::vector<int8_t> occ;  // 1 occluded, 0 lit, -1 no shadow ray
  explicit Image(size_t n = 0) : prim(n, NONE), geom(n, NONE), t(n, 0), occ(n, -1) {}
  size_t hits() const {
    size_t h = 0;
    for (uint32_t g : geom) h += g != NONE;
    return h;
  }
  size_t shadow_rays() const {
    size_t s = 0;
    for (int8_t o : occ) s += o >= 0;
    return s;
  }
};

double thread_cpu_seconds() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

struct Timing {
  double wall = 0;  // seconds from the moment every thread is up until the last tile is done
  double cpu = 0;  // CPU seconds the tracing threads used, summed: less sensitive to other load
};

// Runs `tile(index)` over all tiles on `threads` threads, which take tiles from an atomic
// counter. Thread start-up (and setting FTZ/DAZ) is not charged to the library.
template <class F>
Timing run_tiles(int threads, int ntiles, F tile) {
  std::atomic<int> next{0}, ready{0};
  std::atomic<bool> go{false};
  std::vector<double> cpu(threads, 0.0);
  std::vector<std::thread> pool;
  for (int k = 0; k < threads; ++k) {
    pool.emplace_back([&, k] {
      set_ftz_daz();
      ready.fetch_add(1);
      while (!go.load(std::memory_order_acquire)) std::this_thread::yield();
      double c0 = thread_cpu_seconds();
      for (int i; (i = next.fetch_add(1, std::memory_order_relaxed)) < ntiles;) tile(i);
      cpu[k] = thread_cpu_seconds() - c0;
    });
  }
  while (ready.load() < threads) std::this_thread::yield();
  double t0 = now_seconds();
  go.store(true, std::memory_order_release);
  for (auto &th : pool) th.join();
  Timing t;
  t.wall = now_seconds() - t0;
  for (double c : cpu) t.cpu += c;
  return t;
}

// Error reporting from worker threads: the first failure wins and stops the run.
struct Failure {
  std::atomic<bool> failed{false};
  std::mutex mu;
  std::string msg;
  void set(const std::string &m) {
    std::lock_guard<std::mutex> g(mu);
    if (!failed.exchange(true)) msg = m;
  }
};

void check_kdr(KdrStatus s, const char *what) {
  if (s != KDR_OK) die(std::string(what) + " failed (" + std::to_string((int)s) + "): " + kdr_last_error_message());
}

// ------------------------------------------------------------------------------------------------
// --lib-cycles: time-stamp-counter cycles spent inside the library's trace calls, per kind of
// packet or single ray. The harness around the calls (ray set-up, shadow rays, writing pixels) is
// the same for both libraries and about half of a frame: these figures compare the libraries alone.

struct LibCycles {
  // Primary packets with a hit / with none (of which some miss the scene's box: BOX_MISS counts
  // those again on their own) / shadow packets.
  enum Kind { PRIMARY_HIT, PRIMARY_MISS, SHADOW, BOX_MISS };
  std::atomic<uint64_t> cycles[4]{}, calls[4]{};
  void add(Kind k, uint64_t c) {
    cycles[k].fetch_add(c, std::memory_order_relaxed);
    calls[k].fetch_add(1, std::memory_order_relaxed);
  }
  double per_call(Kind k) const { return calls[k] ? (double)cycles[k] / calls[k] : 0.0; }
};

// One tile's single-ray calls, added to the shared counters once per tile: an atomic add per
// call, on counters both threads share, would cost more than some of the calls it times.
struct TileCycles {
  LibCycles *into;
  uint64_t cycles[4]{}, calls[4]{};
  void add(LibCycles::Kind k, uint64_t c) { cycles[k] += c, ++calls[k]; }
  ~TileCycles() {
    if (!into) return;
    for (int k = 0; k < 4; ++k) {
      into->cycles[k].fetch_add(cycles[k], std::memory_order_relaxed);
      into->calls[k].fetch_add(calls[k], std::memory_order_relaxed);
    }
  }
};

uint64_t tsc(const LibCycles *c) { return c ? __rdtsc() : 0; }

// Whether every ray of a tile from `eye` along `dirs` misses the box [lo, hi] (slab test).
bool tile_misses_box(V3 eye, const V3 *dirs, V3 lo, V3 hi) {
  for (int i = 0; i < 16; ++i) {
    float t0 = 0, t1 = INFINITY;
    const float o[3] = {eye.x, eye.y, eye.z}, d[3] = {dirs[i].x, dirs[i].y, dirs[i].z};
    const float a[3] = {lo.x, lo.y, lo.z}, b[3] = {hi.x, hi.y, hi.z};
    for (int k = 0; k < 3; ++k) {
      float n = (a[k] - o[k]) / d[k], f = (b[k] - o[k]) / d[k];
      if (n > f) std::swap(n, f);
      t0 = std::max(t0, n), t1 = std::min(t1, f);
    }
    if (t0 <= t1) return false;
  }
  return true;
}

// Adds one primary packet's cycles under its kind.
void add_primary(LibCycles *cyc, uint64_t c, bool any_hit, const Mesh &m, const View &v,
                 const V3 *dirs) {
  cyc->add(any_hit ? LibCycles::PRIMARY_HIT : LibCycles::PRIMARY_MISS, c);
  if (!any_hit && tile_misses_box(v.eye, dirs, m.lo, m.hi)) cyc->add(LibCycles::BOX_MISS, c);
}

// ------------------------------------------------------------------------------------------------
// kdray frames

struct KdrayFrames {
  const KdrScene *scene;
  const Mesh *mesh;
  const View *view;
  uint32_t flags = KDR_TRACE_DEFAULT;
  LibCycles *cyc = nullptr, *cyc1 = nullptr;  // packet calls, single-ray calls

  void packet_tile(int tile, Image &img, Failure &fail) const {
    const View &v = *view;
    int tw = v.size / 4, tx = tile % tw * 4, ty = tile / tw * 4;
    alignas(64) KdrRayPacket16 rp;
    alignas(64) KdrHitPacket16 hp;
    alignas(64) KdrRayPacket16 sp;
    alignas(64) int32_t valid[16], svalid[16], occ[16];
    V3 dirs[16];
    for (int i = 0; i < 16; ++i) {
      V3 o, d;
      primary_ray(v, tx + i % 4, ty + i / 4, o, d);
      dirs[i] = d;
      rp.org_x[i] = o.x, rp.org_y[i] = o.y, rp.org_z[i] = o.z;
      rp.dir_x[i] = d.x, rp.dir_y[i] = d.y, rp.dir_z[i] = d.z;
      rp.tnear[i] = 0.0f, rp.tfar[i] = INFINITY;
      valid[i] = -1;
    }
    uint64_t c0 = tsc(cyc);
    KdrStatus s = kdr_intersect16(scene, valid, &rp, &hp, flags);
    if (cyc) {
      uint64_t c = __rdtsc() - c0;
      bool any = false;
      for (int i = 0; i < 16; ++i) any |= hp.geom_id[i] != KDR_INVALID_ID;
      add_primary(cyc, c, any, *mesh, v, dirs);
    }
    if (s != KDR_OK) return fail.set(std::string("kdr_intersect16: ") + kdr_last_error_message());
    int nshadow = 0;
    for (int i = 0; i < 16; ++i) {
      V3 so{0, 0, 0}, sd{0, 0, 1};
      float tf = 0;
      svalid[i] = 0;
      if (hp.geom_id[i] != KDR_INVALID_ID &&
          shadow_ray(*mesh, v, v.eye, dirs[i], hp.t[i], hp.prim_id[i], so, sd, tf)) {
        svalid[i] = -1;
        ++nshadow;
      }
      sp.org_x[i] = so.x, sp.org_y[i] = so.y, sp.org_z[i] = so.z;
      sp.dir_x[i] = sd.x, sp.dir_y[i] = sd.y, sp.dir_z[i] = sd.z;
      sp.tnear[i] = 0.0f, sp.tfar[i] = tf;
      occ[i] = 0;
    }
    if (nshadow) {
      uint64_t c1 = tsc(cyc);
      s = kdr_occluded16(scene, svalid, &sp, occ, flags);
      if (cyc) cyc->add(LibCycles::SHADOW, __rdtsc() - c1);
      if (s != KDR_OK) return fail.set(std::string("kdr_occluded16: ") + kdr_last_error_message());
    }
    for (int i = 0; i < 16; ++i) {
      size_t px = (size_t)(ty + i / 4) * v.size + tx + i % 4;
      bool hit = hp.geom_id[i] != KDR_INVALID_ID;
      img.geom[px] = hit ? hp.geom_id[i] : NONE;
      img.prim[px] = hit ? hp.prim_id[i] : NONE;
      img.t[px] = hit ? hp.t[i] : 0;
      img.occ[px] = svalid[i] ? (occ[i] != 0) : -1;
    }
  }

  void single_tile(int tile, Image &img, Failure &fail) const {
    const View &v = *view;
    int tw = v.size / 4, tx = tile % tw * 4, ty = tile / tw * 4;
    TileCycles tc{cyc1};
    for (int i = 0; i < 16; ++i) {
      V3 o, d;
      primary_ray(v, tx + i % 4, ty + i / 4, o, d);
      KdrRay r{{o.x, o.y, o.z}, 0.0f, {d.x, d.y, d.z}, INFINITY};
      KdrHit h;
      uint64_t c0 = tsc(cyc1);
      KdrStatus s = kdr_intersect1(scene, &r, &h, flags);
      if (cyc1) {
        uint64_t c = __rdtsc() - c0;
        tc.add(h.geom_id != KDR_INVALID_ID ? LibCycles::PRIMARY_HIT : LibCycles::PRIMARY_MISS, c);
      }
      if (s != KDR_OK) return fail.set(std::string("kdr_intersect1: ") + kdr_last_error_message());
      size_t px = (size_t)(ty + i / 4) * v.size + tx + i % 4;
      int8_t oc = -1;
      bool hit = h.geom_id != KDR_INVALID_ID;
      V3 so, sd;
      float tf;
      if (hit && shadow_ray(*mesh, v, o, d, h.t, h.prim_id, so, sd, tf)) {
        KdrRay sr{{so.x, so.y, so.z}, 0.0f, {sd.x, sd.y, sd.z}, tf};
        int32_t occluded = 0;
        uint64_t c1 = tsc(cyc1);
        s = kdr_occluded1(scene, &sr, &occluded, flags);
        if (cyc1) tc.add(LibCycles::SHADOW, __rdtsc() - c1);
        if (s != KDR_OK) return fail.set(std::string("kdr_occluded1: ") + kdr_last_error_message());
        oc = occluded != 0;
      }
      img.geom[px] = hit ? h.geom_id : NONE;
      img.prim[px] = hit ? h.prim_id : NONE;
      img.t[px] = hit ? h.t : 0;
      img.occ[px] = oc;
    }
  }
};

// ------------------------------------------------------------------------------------------------
// Embree frames

// An Embree ray over [0, inf) with no hit yet, written field by field (as a renderer does).
void set_ray_hit(RTCRayHit &rh, V3 o, V3 d) {
  rh.ray.org_x = o.x, rh.ray.org_y = o.y, rh.ray.org_z = o.z;
  rh.ray.dir_x = d.x, rh.ray.dir_y = d.y, rh.ray.dir_z = d.z;
  rh.ray.tnear = 0.0f, rh.ray.tfar = INFINITY;
  rh.ray.time = 0.0f, rh.ray.mask = 0xFFFFFFFFu, rh.ray.id = 0, rh.ray.flags = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID, rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
}

struct EmbreeFrames {
  RTCScene scene;
  const Mesh *mesh;
  const View *view;
  LibCycles *cyc = nullptr, *cyc1 = nullptr;  // packet calls, single-ray calls

  void packet_tile(int tile, Image &img) const {
    const View &v = *view;
    int tw = v.size / 4, tx = tile % tw * 4, ty = tile / tw * 4;
    alignas(64) RTCRayHit16 rh;
    alignas(64) RTCRay16 sr;
    alignas(64) int valid[16], svalid[16];
    V3 dirs[16];
    for (int i = 0; i < 16; ++i) {
      V3 o, d;
      primary_ray(v, tx + i % 4, ty + i / 4, o, d);
      dirs[i] = d;
      rh.ray.org_x[i] = o.x, rh.ray.org_y[i] = o.y, rh.ray.org_z[i] = o.z;
      rh.ray.dir_x[i] = d.x, rh.ray.dir_y[i] = d.y, rh.ray.dir_z[i] = d.z;
      rh.ray.tnear[i] = 0.0f, rh.ray.tfar[i] = INFINITY;
      rh.ray.time[i] = 0.0f, rh.ray.mask[i] = 0xFFFFFFFFu, rh.ray.id[i] = i, rh.ray.flags[i] = 0;
      rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID, rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
      valid[i] = -1;
    }
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;  // primary rays of a 4x4 tile are
    uint64_t c0 = tsc(cyc);
    rtcIntersect16(valid, scene, &ctx, &rh);
    if (cyc) {
      uint64_t c = __rdtsc() - c0;
      bool any = false;
      for (int i = 0; i < 16; ++i) any |= rh.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID;
      add_primary(cyc, c, any, *mesh, v, dirs);
    }
    int nshadow = 0;
    for (int i = 0; i < 16; ++i) {
      V3 so{0, 0, 0}, sd{0, 0, 1};
      float tf = 0;
      svalid[i] = 0;
      if (rh.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID &&
          shadow_ray(*mesh, v, v.eye, dirs[i], rh.ray.tfar[i], rh.hit.primID[i], so, sd, tf)) {
        svalid[i] = -1;
        ++nshadow;
      }
      // Inactive lanes still get finite values: Embree must never see a NaN origin.
      sr.org_x[i] = so.x, sr.org_y[i] = so.y, sr.org_z[i] = so.z;
      sr.dir_x[i] = sd.x, sr.dir_y[i] = sd.y, sr.dir_z[i] = sd.z;
      sr.tnear[i] = 0.0f, sr.tfar[i] = tf;
      sr.time[i] = 0.0f, sr.mask[i] = 0xFFFFFFFFu, sr.id[i] = i, sr.flags[i] = 0;
    }
    if (nshadow) {
      RTCIntersectContext sctx;
      rtcInitIntersectContext(&sctx);
      uint64_t c1 = tsc(cyc);
      rtcOccluded16(svalid, scene, &sctx, &sr);
      if (cyc) cyc->add(LibCycles::SHADOW, __rdtsc() - c1);
    }
    for (int i = 0; i < 16; ++i) {
      size_t px = (size_t)(ty + i / 4) * v.size + tx + i % 4;
      bool hit = rh.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID;
      img.geom[px] = hit ? rh.hit.geomID[i] : NONE;
      img.prim[px] = hit ? rh.hit.primID[i] : NONE;
      img.t[px] = hit ? rh.ray.tfar[i] : 0;
      img.occ[px] = svalid[i] ? (sr.tfar[i] < 0.0f) : -1;  // occluded: tfar set to -inf
    }
  }

  void single_tile(int tile, Image &img) const {
    const View &v = *view;
    int tw = v.size / 4, tx = tile % tw * 4, ty = tile / tw * 4;
    TileCycles tc{cyc1};
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    for (int i = 0; i < 16; ++i) {
      V3 o, d;
      primary_ray(v, tx + i % 4, ty + i / 4, o, d);
      alignas(16) RTCRayHit rh;
      set_ray_hit(rh, o, d);
      uint64_t c0 = tsc(cyc1);
      rtcIntersect1(scene, &ctx, &rh);
      if (cyc1) {
        uint64_t c = __rdtsc() - c0;
        tc.add(rh.hit.geomID != RTC_INVALID_GEOMETRY_ID ? LibCycles::PRIMARY_HIT : LibCycles::PRIMARY_MISS, c);
      }
      size_t px = (size_t)(ty + i / 4) * v.size + tx + i % 4;
      bool hit = rh.hit.geomID != RTC_INVALID_GEOMETRY_ID;
      int8_t oc = -1;
      V3 so, sd;
      float tf;
      if (hit && shadow_ray(*mesh, v, o, d, rh.ray.tfar, rh.hit.primID, so, sd, tf)) {
        alignas(16) RTCRay sr;
        sr.org_x = so.x, sr.org_y = so.y, sr.org_z = so.z;
        sr.dir_x = sd.x, sr.dir_y = sd.y, sr.dir_z = sd.z;
        sr.tnear = 0.0f, sr.tfar = tf;
        sr.time = 0.0f, sr.mask = 0xFFFFFFFFu, sr.id = 0, sr.flags = 0;
        uint64_t c1 = tsc(cyc1);
        rtcOccluded1(scene, &ctx, &sr);
        if (cyc1) tc.add(LibCycles::SHADOW, __rdtsc() - c1);
        oc = sr.tfar < 0.0f;
      }
      img.geom[px] = hit ? rh.hit.geomID : NONE;
      img.prim[px] = hit ? rh.hit.primID : NONE;
      img.t[px] = hit ? rh.ray.tfar : 0;
      img.occ[px] = oc;
    }
  }
};

// ------------------------------------------------------------------------------------------------
// The heap, counted: this program's malloc family wraps glibc's (which it interposes for every
// library it links, kdray's Rust allocations included) and, while `heap::on`, keeps the bytes
// held and their peak. kdray's peak during a build is read with it. (Embree's is read with its
// own memory monitor, which also sees the memory it maps itself.)

extern "C" {
void *__libc_malloc(size_t);
void __libc_free(void *);
void *__libc_calloc(size_t, size_t);
void *__libc_realloc(void *, size_t);
void *__libc_memalign(size_t, size_t);
size_t malloc_usable_size(void *);
}

namespace heap {
std::atomic<bool> on{false};
std::atomic<long long> current{0}, peak{0};

void note(long long delta) {
  if (!on.load(std::memory_order_relaxed)) return;
  long long c = current.fetch_add(delta, std::memory_order_relaxed) + delta;
  long long p = peak.load(std::memory_order_relaxed);
  while (c > p && !peak.compare_exchange_weak(p, c, std::memory_order_relaxed)) {
  }
}

long long size(void *p) { return p ? (long long)malloc_usable_size(p) : 0; }

// Counting from zero from now on.
void start() {
  current.store(0);
  peak.store(0);
  on.store(true);
}

void stop() { on.store(false); }
}  // namespace heap

extern "C" void *malloc(size_t n) {
  void *p = __libc_malloc(n);
  heap::note(heap::size(p));
  return p;
}

extern "C" void free(void *p) {
  heap::note(-heap::size(p));
  __libc_free(p);
}

extern "C" void *calloc(size_t n, size_t k) {
  void *p = __libc_calloc(n, k);
  heap::note(heap::size(p));
  return p;
}

extern "C" void *realloc(void *old, size_t n) {
  long long before = heap::size(old);
  void *p = __libc_realloc(old, n);
  // A failed realloc keeps the old block.
  if (p || n == 0) heap::note(heap::size(p) - before);
  return p;
}

extern "C" int posix_memalign(void **out, size_t align, size_t n) {
  void *p = __libc_memalign(align, n);
  if (!p) return ENOMEM;
  heap::note(heap::size(p));
  *out = p;
  return 0;
}

extern "C" void *aligned_alloc(size_t align, size_t n) {
  void *p = __libc_memalign(align, n);
  heap::note(heap::size(p));
  return p;
}

extern "C" void *memalign(size_t align, size_t n) {
  void *p = __libc_memalign(align, n);
  heap::note(heap::size(p));
  return p;
}

// ------------------------------------------------------------------------------------------------
// Embree device with a memory monitor

struct EmbreeMemory {
  std::atomic<long long> current{0}, peak{0};
};

bool embree_memory_monitor(void *user, ssize_t bytes, bool /*post*/) {
  auto *m = static_cast<EmbreeMemory *>(user);
  long long c = m->current.fetch_add(bytes) + bytes;
  long long p = m->peak.load();
  while (c > p && !m->peak.compare_exchange_weak(p, c)) {
  }
  return true;
}

void embree_error(void *, RTCError code, const char *str) {
  std::fprintf(stderr, "embree-bench: Embree error %d: %s\n", (int)code, str ? str : "");
  std::exit(1);
}

struct EmbreeBuild {
  RTCScene scene = nullptr;
  std::vector<double> setup_ms, commit_ms;  // per build round
  long long bytes = 0;  // held by the scene after commit (geometry buffers + BVH)
  long long buffer_bytes = 0;  // of which vertex and index buffers
  long long peak_extra = 0;  // peak during commit above the level before the scene existed
};

// A triangle geometry holding its own copy of `m`'s vertices and indices (rtcSetNewGeometryBuffer),
// with build quality `q` (used by a LOW-quality scene's two-level BVH), committed.
RTCGeometry mesh_geometry(RTCDevice dev, const Mesh &m, RTCBuildQuality q = RTC_BUILD_QUALITY_MEDIUM) {
  RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
  rtcSetGeometryBuildQuality(g, q);
  size_t nv = m.vertices.size() / 3, nt = m.triangles();
  void *vb = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), nv);
  std::memcpy(vb, m.vertices.data(), nv * 3 * sizeof(float));
  void *ib = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(uint32_t), nt);
  std::memcpy(ib, m.indices.data(), nt * 3 * sizeof(uint32_t));
  rtcCommitGeometry(g);
  return g;
}

// Builds `rounds` times from scratch (keeping the last scene): Embree keeps its own copy of the
// vertices and indices (rtcSetNewGeometryBuffer), like kdray does, so memory compares like with like.
EmbreeBuild embree_build(RTCDevice dev, EmbreeMemory &mem, const Mesh &m, RTCBuildQuality q,
                         int rounds) {
  EmbreeBuild b;
  for (int r = 0; r < rounds; ++r) {
    if (b.scene) rtcReleaseScene(b.scene);
    b.scene = nullptr;
    long long base = mem.current.load();
    double t0 = now_seconds();
    RTCScene s = rtcNewScene(dev);
    rtcSetSceneFlags(s, RTC_SCENE_FLAG_NONE);
    rtcSetSceneBuildQuality(s, q);
    RTCGeometry g = mesh_geometry(dev, m);
    unsigned gid = rtcAttachGeometry(s, g);
    rtcReleaseGeometry(g);
    if (gid != 0) die("Embree gave geometry id " + std::to_string(gid) + ", expected 0");
    long long after_buffers = mem.current.load();
    mem.peak.store(after_buffers);
    double t1 = now_seconds();
    rtcCommitScene(s);
    double t2 = now_seconds();
    b.scene = s;
    b.setup_ms.push_back((t1 - t0) * 1e3);
    b.commit_ms.push_back((t2 - t1) * 1e3);
    b.bytes = mem.current.load() - base;
    b.buffer_bytes = after_buffers - base;
    b.peak_extra = mem.peak.load() - base;
  }
  return b;
}

// ------------------------------------------------------------------------------------------------
// Options

struct Options {
  std::vector<std::string> objs;
  int size = 1024;
  int rounds = 7;
  int build_rounds = 3;
  int threads = 2;
  int build_threads = 0;  // 0 = library default (all cores) for both
  bool only_embree_build = false;
  bool smoke = false;
  bool medium = true;  // also trace the MEDIUM-quality Embree scene
  bool single = true;  // also trace single rays (off: packets only, for the growth bench)
  bool obj_check = true;
  bool memory_table = true;     // bytes per triangle of every structure set, copied and shared
  bool kdray_variants = false;  // also trace kdray with mailboxing and without the axis-aligned path
  bool kdray_other_build = false;  // also trace kdray on a tree of the other build quality
  bool lib_cycles = false;      // time each library call with the TSC
  bool call_cost = false;       // per-call cycles of single-ray calls, one thread
  bool frames = true;           // trace the frames (off: --only-incoherent)
  bool incoherent = true;       // the incoherent workloads (random rays, diffuse bounces)
  int rays = 300000;            // rays per incoherent workload
  int instances = 0;            // also trace N instances of each model in both libraries
  bool only_instances = false;  // the instances only (no frames, no incoherent workloads)
  bool refit = false;           // also the animation workload: refit vs Embree's refit
  bool only_refit = false;      // that workload only
  std::string embree_config;
  std::string ppm;  // write images with this prefix
};

void usage() {
  std::puts(
      "usage: bash benches/embree.sh [options]\n"
      "  --obj FILE[,FILE..]  scene(s); repeatable (default: bunny.obj and sponza_column.obj\n"
      "                       from $KDRAY_SCENES, default ../shared/scenes from the repo root)\n"
      "  --size N             image N x N, N a multiple of 4 (default 1024)\n"
      "  --rounds N           timed rounds per contestant, alternating (default 7)\n"
      "  --build-rounds N     builds per library and scene, median reported (default 3)\n"
      "  --threads N          tracing threads (default 2)\n"
      "  --build-threads N    build threads for both libraries, 0 = all cores (default 0)\n"
      "  --only-embree-build  build Embree scenes only (high and medium) and report time and\n"
      "                       memory; --rounds builds each (for the build-scaling bench)\n"
      "  --no-medium          do not trace Embree's MEDIUM-quality scene\n"
      "  --no-memory-table    skip the bytes per triangle of every structure set, copied and shared\n"
      "  --no-single          trace packets only (no single-ray contestants)\n"
      "  --kdray-other-build  also trace kdray on a scene built with the other quality\n"
      "                       (FAST, or HIGH under KDRAY_BUILD_QUALITY=fast): ratio per round\n"
      "  --kdray-variants     also trace kdray with KDR_TRACE_MAILBOX and with a scene\n"
      "                       built with axis_aligned_path = 0 (fps and ratios)\n"
      "  --no-obj-check       skip checking the loader against kdr_scene_add_obj\n"
      "  --embree-config STR  extra rtcNewDevice config, e.g. verbose=1\n"
      "  --ppm PREFIX         write PREFIX-<scene>-<contestant>.ppm images\n"
      "  --no-incoherent      skip the incoherent workloads (random rays, diffuse bounces)\n"
      "  --only-incoherent    the incoherent workloads only (no frames)\n"
      "  --incoherent         run the incoherent workloads (the default)\n"
      "  --rays N             rays per incoherent workload (default 300000; bounce: a\n"
      "  --instances N        also trace N instances of each model on a grid, each turned\n"
      "                       about the vertical (kdr_scene_add_instance, Embree's\n"
      "                       RTC_GEOMETRY_TYPE_INSTANCE), primary and shadow packets, and\n"
      "                       the model alone framed by a camera of its own: instancing's cost\n"
      "  --only-instances     with --instances: that workload only\n"
      "  --refit              also animate each model (every vertex moved by up to 5% of its\n"
      "                       size, --build-rounds frames, at least 3): kdray's REFIT and FAST\n"
      "                       rebuilds beside Embree's refit, then the last frame traced\n"
      "                       through each beside a fresh HIGH build\n"
      "  --only-refit         that workload only\n"
      "                       round(sqrt(N)) squared image)\n"
      "  --smoke              64x64, 1 round, 1 build, 4096 incoherent rays: seconds, for CI\n"
      "  --lib-cycles         also report TSC cycles per library call (primary packets with and\n"
      "                       without a hit, shadow packets; the same for single rays): the\n"
      "                       libraries without the harness (adds a little harness time to both)\n"
      "  --call-cost          also report cycles per single-ray call on one thread, rays written\n"
      "                       just before each call: rays that miss the scene's box (the cost of\n"
      "                       a call itself) and rays into the image centre\n"
      "Machine-readable lines start with 'RESULT '.");
}

int to_int(const char *s, const char *opt) {
  char *end = nullptr;
  long v = std::strtol(s, &end, 10);
  if (!*s || *end || v < 0 || v > 1 << 20) die(std::string("bad value for ") + opt + ": " + s);
  return (int)v;
}

Options parse_args(int argc, char **argv) {
  Options o;
  bool rounds_set = false, build_rounds_set = false, size_set = false, rays_set = false;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto val = [&]() -> const char * {
      if (i + 1 >= argc) die("missing value for " + a);
      return argv[++i];
    };
    if (a == "--obj") {
      std::string list = val();
      size_t p = 0;
      while (p <= list.size()) {
        size_t q = list.find(',', p);
        if (q == std::string::npos) q = list.size();
        if (q > p) o.objs.push_back(list.substr(p, q - p));
        p = q + 1;
      }
    } else if (a == "--size") {
      o.size = to_int(val(), "--size"), size_set = true;
    } else if (a == "--rounds") {
      o.rounds = to_int(val(), "--rounds"), rounds_set = true;
    } else if (a == "--build-rounds") {
      o.build_rounds = to_int(val(), "--build-rounds"), build_rounds_set = true;
    } else if (a == "--threads") {
      o.threads = to_int(val(), "--threads");
    } else if (a == "--build-threads") {
      o.build_threads = to_int(val(), "--build-threads");
    } else if (a == "--only-embree-build") {
      o.only_embree_build = true;
    } else if (a == "--no-single") {
      o.single = false;
    } else if (a == "--no-memory-table") {
      o.memory_table = false;
    } else if (a == "--no-medium") {
      o.medium = false;
    } else if (a == "--kdray-variants") {
      o.kdray_variants = true;
    } else if (a == "--kdray-other-build") {
      o.kdray_other_build = true;
    } else if (a == "--lib-cycles") {
      o.lib_cycles = true;
    } else if (a == "--call-cost") {
      o.call_cost = true;
    } else if (a == "--no-obj-check") {
      o.obj_check = false;
    } else if (a == "--embree-config") {
      o.embree_config = val();
    } else if (a == "--ppm") {
      o.ppm = val();
    } else if (a == "--smoke") {
      o.smoke = true;
    } else if (a == "--incoherent") {
      o.incoherent = true;
    } else if (a == "--no-incoherent") {
      o.incoherent = false;
    } else if (a == "--only-incoherent") {
      o.incoherent = true, o.frames = false;
    } else if (a == "--instances") {
      o.instances = to_int(val(), "--instances");
    } else if (a == "--only-instances") {
      o.only_instances = true;
    } else if (a == "--refit") {
      o.refit = true;
    } else if (a == "--only-refit") {
      o.refit = o.only_refit = true;
    } else if (a == "--rays") {
      o.rays = to_int(val(), "--rays"), rays_set = true;
    } else if (a == "-h" || a == "--help") {
      usage();
      std::exit(0);
    } else {
      usage();
      die("unknown option " + a);
    }
  }
  if (o.smoke) {
    if (!size_set) o.size = 64;
    if (!rounds_set) o.rounds = 1;
    if (!build_rounds_set) o.build_rounds = 1;
    if (!rays_set) o.rays = 4096;
  }
  if (o.only_embree_build && !build_rounds_set) o.build_rounds = rounds_set ? o.rounds : 7;
  if (o.size < 4 || o.size % 4) die("--size must be a positive multiple of 4");
  if (o.rounds < 1 || o.build_rounds < 1 || o.threads < 1) die("--rounds, --build-rounds, --threads must be >= 1");
  if (o.rays < 1) die("--rays must be >= 1");
  if (o.instances < 0) die("--instances must be >= 0");
  return o;
}

// ------------------------------------------------------------------------------------------------
// Comparing images

struct Diff {
  size_t primary = 0;  // pixels whose primary hit differs in (geom_id, prim_id), misses included
  size_t shadow = 0;  // pixels with the same primary hit whose shadow result differs
};

Diff compare(const Image &a, const Image &b) {
  Diff d;
  for (size_t i = 0; i < a.prim.size(); ++i) {
    if (a.geom[i] != b.geom[i] || a.prim[i] != b.prim[i]) {
      ++d.primary;
    } else if (a.occ[i] != b.occ[i]) {
      ++d.shadow;
    }
  }
  return d;
}

void write_ppm(const std::string &path, const Image &img, const Mesh &m, const View &v) {
  std::FILE *f = std::fopen(path.c_str(), "wb");
  if (!f) die("cannot write " + path);
  std::fprintf(f, "P6\n%d %d\n255\n", v.size, v.size);
  for (int y = 0; y < v.size; ++y) {
    for (int x = 0; x < v.size; ++x) {
      size_t i = (size_t)y * v.size + x;
      unsigned char c[3] = {30, 30, 40};
      if (img.geom[i] != NONE) {
        V3 o, d;
        primary_ray(v, x, y, o, d);
        float k = img.prim[i] < m.normals.size() ? std::fabs(dot(m.normals[img.prim[i]], d)) : 1.0f;
        float lit = img.occ[i] == 1 ? 0.25f : 1.0f;
        unsigned char g = (unsigned char)(40 + 200 * k * lit);
        c[0] = c[1] = c[2] = g;
      }
      std::fwrite(c, 1, 3, f);
    }
  }
  std::fclose(f);
}

// ------------------------------------------------------------------------------------------------
// One scene

std::string pct(size_t n, size_t of) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%zu (%.4f%%)", n, of ? 100.0 * n / of : 0.0);
  return buf;
}

void report_embree_build(const std::string &name, const Mesh &m, const char *q, const EmbreeBuild &b) {
  Spread c = spread_of(b.commit_ms), s = spread_of(b.setup_ms);
  double nt = (double)std::max<size_t>(1, m.triangles());
  std::printf("  embree %-6s   rtcCommitScene %s ms, geometry setup %s ms\n", q,
              fmt_spread(c, 1).c_str(), fmt_spread(s, 1).c_str());
  std::printf("                  memory %.1f MB = %.1f B/tri (BVH %.1f B/tri + buffers %.1f B/tri), peak during commit %.1f MB\n",
              b.bytes / 1e6, b.bytes / nt, (b.bytes - b.buffer_bytes) / nt, b.buffer_bytes / nt,
              b.peak_extra / 1e6);
  std::printf("RESULT build lib=embree quality=%s scene=%s tris=%zu commit_ms=%.3f commit_ms_min=%.3f commit_ms_max=%.3f setup_ms=%.3f bytes=%lld bvh_bytes=%lld bytes_per_tri=%.2f bvh_bytes_per_tri=%.2f peak_bytes=%lld rounds=%zu\n",
              q, name.c_str(), m.triangles(), c.med, c.lo, c.hi, s.med, b.bytes, b.bytes - b.buffer_bytes,
              b.bytes / nt, (b.bytes - b.buffer_bytes) / nt, b.peak_extra, b.commit_ms.size());
}

KdrScene *kdray_build(const Mesh &m, const Options &o, std::vector<double> &add_ms,
                      std::vector<double> &build_ms, std::vector<double> &info_s, KdrSceneInfo &info) {
  KdrScene *scene = nullptr;
  for (int r = 0; r < o.build_rounds; ++r) {
    kdr_scene_destroy(scene);
    scene = nullptr;
    check_kdr(kdr_scene_create(&scene), "kdr_scene_create");
    uint32_t gid = 0;
    double t0 = now_seconds();
    check_kdr(kdr_scene_add_triangles(scene, m.vertices.data(), m.vertices.size() / 3, 12,
                                      m.indices.data(), m.triangles(), &gid),
              "kdr_scene_add_triangles");
    if (gid != 0) die("kdray gave geometry id " + std::to_string(gid) + ", expected 0");
    KdrBuildOptions bo;
    kdr_build_options_init(&bo);
    bo.threads = (uint32_t)o.build_threads;
    double t1 = now_seconds();
    check_kdr(kdr_scene_build(scene, &bo), "kdr_scene_build");
    double t2 = now_seconds();
    check_kdr(kdr_scene_get_info(scene, &info), "kdr_scene_get_info");
    add_ms.push_back((t1 - t0) * 1e3);
    build_ms.push_back((t2 - t1) * 1e3);
    info_s.push_back(info.build_seconds * 1e3);
  }
  return scene;
}

// The loader above must give the same triangles, in the same order, as kdr_scene_add_obj: check
// the counts and that a coarse grid of primary rays finds the same prim ids in both scenes.
void check_against_add_obj(const Mesh &m, const KdrScene *ours, const KdrSceneInfo &our_info,
                           const View &v) {
  KdrScene *s = nullptr;
  check_kdr(kdr_scene_create(&s), "kdr_scene_create");
  uint32_t gid = 0;
  check_kdr(kdr_scene_add_obj(s, m.path.c_str(), &gid), "kdr_scene_add_obj");
  check_kdr(kdr_scene_build(s, nullptr), "kdr_scene_build");
  KdrSceneInfo info;
  check_kdr(kdr_scene_get_info(s, &info), "kdr_scene_get_info");
  if (info.triangles != m.triangles() || info.invalid_triangles != our_info.invalid_triangles)
    die("loader mismatch: kdr_scene_add_obj has " + std::to_string(info.triangles) + " triangles (" +
        std::to_string(info.invalid_triangles) + " invalid), this loader " +
        std::to_string(m.triangles()) + " (" + std::to_string(our_info.invalid_triangles) + ")");
  const int n = 64;
  int differ = 0, hits = 0;
  for (int y = 0; y < n; ++y) {
    for (int x = 0; x < n; ++x) {
      View g = v;
      g.size = n;
      V3 o, d;
      primary_ray(g, x, y, o, d);
      KdrRay r{{o.x, o.y, o.z}, 0.0f, {d.x, d.y, d.z}, INFINITY};
      KdrHit a, b;
      check_kdr(kdr_intersect1(ours, &r, &a, 0), "kdr_intersect1");
      check_kdr(kdr_intersect1(s, &r, &b, 0), "kdr_intersect1");
      hits += a.geom_id != KDR_INVALID_ID;
      differ += a.geom_id != b.geom_id || (a.geom_id != KDR_INVALID_ID && a.prim_id != b.prim_id);
    }
  }
  kdr_scene_destroy(s);
  if (differ) die("loader mismatch: " + std::to_string(differ) + " of " + std::to_string(n * n) +
                  " rays hit different triangles than through kdr_scene_add_obj");
  std::printf("  loader check     same %zu triangles as kdr_scene_add_obj, %d/%d probe rays agree (%d hits)\n",
              m.triangles(), n * n, n * n, hits);
}

struct Contestant {
  std::string name;
  bool packet;
  const KdrayFrames *kf;  // exactly one of kf, ef is set
  const EmbreeFrames *ef;
  Image img;
  std::vector<double> mrays, cpu_mrays, fps;
  double rays = 0;
};

// --call-cost: TSC cycles per kdr_intersect1 / rtcIntersect1 on one thread, each ray written
// field by field just before its call, as a renderer does: rays that miss the scene's box (the
// primary rays turned around: the eye is outside the box), where a call is all overhead, and the
// primary rays of the 64 x 64 pixels at the image centre. Minimum over batches of 4096 calls, the
// libraries alternating batch by batch.
void call_cost(const std::string &name, const View &v, const KdrScene *ks, RTCScene es) {
  const int batches = 40, n = 4096;
  const char *kinds[2] = {"box_miss", "centre"};
  double best[2][2] = {{1e300, 1e300}, {1e300, 1e300}};  // [kind][kdray, embree]
  float sink = 0;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  auto ray_of = [&](int kind, int i, V3 &o, V3 &d) {
    primary_ray(v, v.size / 2 - 32 + i % 64, v.size / 2 - 32 + i / 64 % 64, o, d);
    if (kind == 0) d = d * -1.0f;
  };
  for (int b = 0; b < batches; ++b) {
    for (int kind = 0; kind < 2; ++kind) {
      uint64_t c0 = __rdtsc();
      for (int i = 0; i < n; ++i) {
        V3 o, d;
        ray_of(kind, i, o, d);
        KdrRay r{{o.x, o.y, o.z}, 0.0f, {d.x, d.y, d.z}, INFINITY};
        KdrHit h;
        check_kdr(kdr_intersect1(ks, &r, &h, KDR_TRACE_DEFAULT), "kdr_intersect1");
        sink += h.u;
      }
      uint64_t c1 = __rdtsc();
      for (int i = 0; i < n; ++i) {
        V3 o, d;
        ray_of(kind, i, o, d);
        alignas(16) RTCRayHit rh;
        set_ray_hit(rh, o, d);
        rtcIntersect1(es, &ctx, &rh);
        sink += rh.hit.u;
      }
      uint64_t c2 = __rdtsc();
      best[kind][0] = std::min(best[kind][0], (double)(c1 - c0) / n);
      best[kind][1] = std::min(best[kind][1], (double)(c2 - c1) / n);
    }
  }
  std::printf("call cost (1 thread, TSC cycles per call, harness included, min of %d batches of %d):\n",
              batches, n);
  for (int kind = 0; kind < 2; ++kind) {
    std::printf("  %-9s kdr_intersect1 %6.0f   rtcIntersect1 %6.0f\n", kinds[kind], best[kind][0],
                best[kind][1]);
    std::printf("RESULT call_cost scene=%s rays=%s kdray=%.1f embree_high=%.1f\n", name.c_str(),
                kinds[kind], best[kind][0], best[kind][1]);
  }
  if (sink == 12345.0f) std::printf(" \n");  // keeps the results live
}

// ------------------------------------------------------------------------------------------------
// Incoherent rays (issue 14): what a path tracer traces after its first hit. Every ray is made
// before the timing starts, in both libraries' layouts, so both trace the very same rays; the
// calls run over those arrays in chunks of kChunk rays that the threads take from an atomic
// counter. Only the library calls are timed (Embree writes into its rays, so its arrays are
// refreshed from a pristine copy before each run, untimed).

constexpr int kChunk = 256;

// splitmix64 with fixed seeds: every run, thread count and library gets the same rays.
struct Rng {
  uint64_t s;
  explicit Rng(uint64_t seed) : s(seed) {}
  uint64_t next() {
    uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  float uniform() { return (float)(next() >> 40) * (1.0f / 16777216.0f); }  // [0, 1)
};

V3 uniform_direction(Rng &r) {
  float z = 1.0f - 2.0f * r.uniform(), phi = 2.0f * 3.14159265f * r.uniform();
  float s = std::sqrt(std::max(0.0f, 1.0f - z * z));
  return {s * std::cos(phi), s * std::sin(phi), z};
}

// Cosine-weighted about unit n: uniform on the disc, projected up onto the hemisphere (with an
// orthonormal basis after Duff et al. 2017).
V3 cosine_direction(V3 n, Rng &r) {
  float sign = std::copysign(1.0f, n.z), a = -1.0f / (sign + n.z), c = n.x * n.y * a;
  V3 t{1.0f + sign * n.x * n.x * a, sign * c, -sign * n.x}, b{c, sign + n.y * n.y * a, -n.y};
  float r1 = r.uniform(), r2 = r.uniform();
  float phi = 2.0f * 3.14159265f * r1, rad = std::sqrt(r2);
  return normalize(t * (rad * std::cos(phi)) + b * (rad * std::sin(phi)) +
                   n * std::sqrt(std::max(0.0f, 1.0f - r2)));
}

enum class Call { SINGLE, STREAM, OCCLUDED };
const char *call_name(Call c) { return c == Call::SINGLE ? "single" : c == Call::STREAM ? "stream" : "occluded"; }
const char *call_calls(Call c) {
  return c == Call::SINGLE   ? "kdr_intersect1 / rtcIntersect1"
         : c == Call::STREAM ? "kdr_intersect_stream / rtcIntersect1M, 256 rays per call"
                             : "kdr_occluded1 / rtcOccluded1";
}

// One workload's rays for both libraries: closest-hit queries and occlusion queries.
struct RaySet {
  std::string workload;  // "random" or "bounce"
  const KdrScene *ks = nullptr;
  RTCScene es = nullptr;
  std::vector<KdrRay> rays, occ_rays;
  std::vector<RTCRayHit> e_rays;  // pristine copies in Embree's layout
  std::vector<RTCRay> e_occ_rays;
  size_t count(Call c) const { return c == Call::OCCLUDED ? occ_rays.size() : rays.size(); }
};

RTCRay to_embree(const KdrRay &k) {
  RTCRay r;
  r.org_x = k.org[0], r.org_y = k.org[1], r.org_z = k.org[2];
  r.dir_x = k.dir[0], r.dir_y = k.dir[1], r.dir_z = k.dir[2];
  r.tnear = k.tnear, r.tfar = k.tfar;
  r.time = 0.0f, r.mask = 0xFFFFFFFFu, r.id = 0, r.flags = 0;
  return r;
}

void fill_embree(RaySet &s) {
  s.e_rays.resize(s.rays.size());
  for (size_t i = 0; i < s.rays.size(); ++i) {
    RTCRayHit &rh = s.e_rays[i];
    rh.ray = to_embree(s.rays[i]);
    rh.ray.id = (unsigned)i;
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID, rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
    rh.hit.u = rh.hit.v = rh.hit.Ng_x = rh.hit.Ng_y = rh.hit.Ng_z = 0.0f;
  }
  s.e_occ_rays.resize(s.occ_rays.size());
  for (size_t i = 0; i < s.occ_rays.size(); ++i) s.e_occ_rays[i] = to_embree(s.occ_rays[i]);
}

// Results in a common form: (geom_id, prim_id) per ray for closest hits, 0/1 for occlusion.
struct RayResults {
  std::vector<uint32_t> geom, prim;
  std::vector<int8_t> occ;
};

template <class F>
Timing run_chunks(int threads, size_t n, F chunk) {
  int chunks = (int)((n + kChunk - 1) / kChunk);
  return run_tiles(threads, chunks, [&](int k) {
    size_t b = (size_t)k * kChunk;
    chunk(b, std::min(n, b + kChunk));
  });
}

struct KdrayRays {
  const RaySet *s;
  std::vector<KdrHit> hits;
  std::vector<int32_t> occ;
  Timing run(Call c, int threads) {
    const RaySet &r = *s;
    const size_t n = r.count(c);
    if (c == Call::OCCLUDED) occ.resize(n); else hits.resize(n);
    Failure fail;
    Timing t = run_chunks(threads, n, [&](size_t b, size_t e) {
      if (fail.failed) return;
      switch (c) {
      case Call::SINGLE:
        for (size_t i = b; i < e; ++i)
          if (kdr_intersect1(r.ks, &r.rays[i], &hits[i], KDR_TRACE_DEFAULT) != KDR_OK)
            return fail.set(std::string("kdr_intersect1: ") + kdr_last_error_message());
        break;
      case Call::STREAM:
        if (kdr_intersect_stream(r.ks, &r.rays[b], &hits[b], e - b, KDR_TRACE_DEFAULT) != KDR_OK)
          return fail.set(std::string("kdr_intersect_stream: ") + kdr_last_error_message());
        break;
      case Call::OCCLUDED:
        for (size_t i = b; i < e; ++i)
          if (kdr_occluded1(r.ks, &r.occ_rays[i], &occ[i], KDR_TRACE_DEFAULT) != KDR_OK)
            return fail.set(std::string("kdr_occluded1: ") + kdr_last_error_message());
        break;
      }
    });
    if (fail.failed) die("kdray " + r.workload + " rays: " + fail.msg);
    return t;
  }
  RayResults results(Call c) const {
    RayResults o;
    if (c == Call::OCCLUDED) {
      for (int32_t x : occ) o.occ.push_back(x != 0);
      return o;
    }
    for (const KdrHit &h : hits) {
      bool hit = h.geom_id != KDR_INVALID_ID;
      o.geom.push_back(hit ? h.geom_id : NONE);
      o.prim.push_back(hit ? h.prim_id : NONE);
    }
    return o;
  }
};

struct EmbreeRays {
  const RaySet *s;
  std::vector<RTCRayHit> rh;
  std::vector<RTCRay> r;
  Timing run(Call c, int threads) {
    const RaySet &set = *s;
    if (c == Call::OCCLUDED) r = set.e_occ_rays; else rh = set.e_rays;  // untimed: fresh rays
    return run_chunks(threads, set.count(c), [&](size_t b, size_t e) {
      RTCIntersectContext ctx;
      rtcInitIntersectContext(&ctx);  // RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT
      switch (c) {
      case Call::SINGLE:
        for (size_t i = b; i < e; ++i) rtcIntersect1(set.es, &ctx, &rh[i]);
        break;
      case Call::STREAM:
        rtcIntersect1M(set.es, &ctx, &rh[b], (unsigned)(e - b), sizeof(RTCRayHit));
        break;
      case Call::OCCLUDED:
        for (size_t i = b; i < e; ++i) rtcOccluded1(set.es, &ctx, &r[i]);
        break;
      }
    });
  }
  RayResults results(Call c) const {
    RayResults o;
    if (c == Call::OCCLUDED) {
      for (const RTCRay &x : r) o.occ.push_back(x.tfar < 0.0f);  // occluded: tfar set to -inf
      return o;
    }
    for (const RTCRayHit &h : rh) {
      bool hit = h.hit.geomID != RTC_INVALID_GEOMETRY_ID;
      o.geom.push_back(hit ? h.hit.geomID : NONE);
      o.prim.push_back(hit ? h.hit.primID : NONE);
    }
    return o;
  }
};

// Rays whose (geom_id, prim_id) differ (misses included), or whose occlusion differs.
size_t differing(const RayResults &a, const RayResults &b) {
  size_t d = 0;
  for (size_t i = 0; i < a.geom.size(); ++i) d += a.geom[i] != b.geom[i] || a.prim[i] != b.prim[i];
  for (size_t i = 0; i < a.occ.size(); ++i) d += a.occ[i] != b.occ[i];
  return d;
}

size_t positives(const RayResults &a) {
  size_t p = 0;
  for (uint32_t g : a.geom) p += g != NONE;
  for (int8_t x : a.occ) p += x != 0;
  return p;
}

// Times the three calls on one ray set, one thread and `threads`, the libraries alternating
// round by round; prints the figures and a RESULT line per call and thread count.
void measure_rays(const Options &o, const std::string &name, size_t nt, const RaySet &s);

// The random-rays workload: origins uniform inside the scene's box, directions uniform on the
// sphere, [0, inf); the occlusion queries are the same rays.
RaySet random_rays(const Mesh &m, const KdrScene *ks, RTCScene es, size_t n) {
  RaySet s;
  s.workload = "random";
  s.ks = ks, s.es = es;
  Rng rng(14);
  V3 e = m.hi - m.lo;
  for (size_t i = 0; i < n; ++i) {
    V3 org{m.lo.x + e.x * rng.uniform(), m.lo.y + e.y * rng.uniform(), m.lo.z + e.z * rng.uniform()};
    V3 d = uniform_direction(rng);
    s.rays.push_back({{org.x, org.y, org.z}, 0.0f, {d.x, d.y, d.z}, INFINITY});
  }
  s.occ_rays = s.rays;
  fill_embree(s);
  return s;
}

// The closed room of the bounce workload: an axis-aligned box around the model, 1.5 times its
// extent in x and z (each extent at least a quarter of the largest), floor at the model's bottom,
// ceiling 1.5 times its height above; each face two triangles, facing in.
Mesh room_around(const Mesh &m) {
  V3 e = m.hi - m.lo, c = (m.lo + m.hi) * 0.5f;
  float s = std::max({e.x, e.y, e.z, 1e-6f});
  V3 ee{std::max(e.x, 0.25f * s), std::max(e.y, 0.25f * s), std::max(e.z, 0.25f * s)};
  Mesh r;
  r.path = "room";
  r.lo = {c.x - 0.75f * ee.x, m.lo.y, c.z - 0.75f * ee.z};
  r.hi = {c.x + 0.75f * ee.x, m.lo.y + 1.5f * ee.y, c.z + 0.75f * ee.z};
  for (int k = 0; k < 8; ++k) {
    V3 p{k & 1 ? r.hi.x : r.lo.x, k & 2 ? r.hi.y : r.lo.y, k & 4 ? r.hi.z : r.lo.z};
    r.vertices.insert(r.vertices.end(), {p.x, p.y, p.z});
  }
  // Faces as corner quads (a, b, c, d) wound to face the inside.
  const uint32_t quads[6][4] = {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4},
                                {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}};
  for (auto &q : quads) r.indices.insert(r.indices.end(), {q[0], q[1], q[2], q[0], q[2], q[3]});
  for (size_t t = 0; t < r.triangles(); ++t) {
    V3 v0 = r.vertex(r.indices[3 * t]), v1 = r.vertex(r.indices[3 * t + 1]), v2 = r.vertex(r.indices[3 * t + 2]);
    r.normals.push_back(normalize(cross(v1 - v0, v2 - v0)));
  }
  return r;
}

// The camera of the bounce workload: inside the room, 8% of the room's size in from its upper
// front-right corner (the side the frame camera looks from), aimed at the model's centre, with
// the narrowest field of view (at most 100 degrees) that holds the model's box.
View room_view(const Mesh &m, const Mesh &room, int size) {
  View v;
  v.size = size;
  V3 c = (m.lo + m.hi) * 0.5f;
  v.eye = room.lo + V3{0.92f * (room.hi.x - room.lo.x), 0.92f * (room.hi.y - room.lo.y),
                       0.92f * (room.hi.z - room.lo.z)};
  V3 fwd = normalize(c - v.eye);
  V3 rgt = normalize(cross(fwd, {0, 1, 0}));
  V3 up = cross(rgt, fwd);
  float th = 0;
  for (int k = 0; k < 8; ++k) {
    V3 q = V3{k & 1 ? m.hi.x : m.lo.x, k & 2 ? m.hi.y : m.lo.y, k & 4 ? m.hi.z : m.lo.z} - v.eye;
    float z = std::max(dot(q, fwd), 1e-6f);
    th = std::max({th, std::fabs(dot(q, rgt)) / z, std::fabs(dot(q, up)) / z});
  }
  th = std::min(th * 1.05f, std::tan(50.0f * 3.14159265f / 180.0f));
  v.fwd = fwd, v.right = rgt * th, v.up = up * th;
  // The point light for the occlusion queries: below the ceiling, off the model's axis.
  V3 rs = room.hi - room.lo;
  v.light = {c.x - 0.3f * rs.x, room.hi.y - 0.1f * rs.y, c.z + 0.3f * rs.z};
  float r = std::sqrt(dot(m.hi - m.lo, m.hi - m.lo)) * 0.5f;
  v.eps = 1e-4f * (r > 0 ? r : 1.0f);
  return v;
}

// The bounce workload's rays. Primary rays of a side x side image from the room camera, traced
// by both libraries (untimed; their disagreement is reported); from each of kdray's primary hits
// one cosine-weighted diffuse bounce ray, its origin pushed off the surface along the triangle's
// normal (from the shared meshes) toward the side the primary ray came from, as shadow_ray does,
// [0, inf). Both libraries trace these same bounce rays. The occlusion queries are a path
// tracer's next-event rays: from each of kdray's bounce hits toward the room's point light, where
// the light is on the side the bounce ray arrived from (origin offset as shadow_ray does).
struct BounceInfo {
  size_t pixels = 0, primary_hits = 0, primary_diff = 0, bounce_hits = 0;
};

// kdray's hit for the primary ray of pixel (px, py) of `v`, whose origin and direction go to `o`, `d`.
KdrHit kdray_primary(const View &v, int px, int py, const KdrScene *ks, V3 &o, V3 &d) {
  primary_ray(v, px, py, o, d);
  KdrRay r{{o.x, o.y, o.z}, 0.0f, {d.x, d.y, d.z}, INFINITY};
  KdrHit h;
  check_kdr(kdr_intersect1(ks, &r, &h, KDR_TRACE_DEFAULT), "kdr_intersect1");
  return h;
}

RaySet bounce_rays(const Mesh &m, const Mesh &room, const View &v, const KdrScene *ks, RTCScene es,
                   BounceInfo &info) {
  RaySet s;
  s.workload = "bounce";
  s.ks = ks, s.es = es;
  auto mesh_of = [&](uint32_t g) -> const Mesh & { return g == 1 ? room : m; };
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  info.pixels = (size_t)v.size * v.size;
  for (int py = 0; py < v.size; ++py) {
    for (int px = 0; px < v.size; ++px) {
      V3 o, d;
      KdrHit h = kdray_primary(v, px, py, ks, o, d);
      alignas(16) RTCRayHit rh;
      set_ray_hit(rh, o, d);
      rtcIntersect1(es, &ctx, &rh);
      bool hit = h.geom_id != KDR_INVALID_ID;
      bool ehit = rh.hit.geomID != RTC_INVALID_GEOMETRY_ID;
      info.primary_diff += hit != ehit || (hit && (h.geom_id != rh.hit.geomID || h.prim_id != rh.hit.primID));
      if (!hit || h.geom_id > 1 || h.prim_id >= mesh_of(h.geom_id).normals.size()) continue;
      ++info.primary_hits;
      V3 n = mesh_of(h.geom_id).normals[h.prim_id];
      if (dot(n, d) > 0) n = n * -1.0f;
      V3 so = o + d * h.t + n * v.eps;
      Rng rng(((uint64_t)py << 32 | (uint32_t)px) * 0x2545F4914F6CDD1Dull + 14);
      V3 bd = cosine_direction(n, rng);
      if (!finite3(so) || !finite3(bd)) continue;
      s.rays.push_back({{so.x, so.y, so.z}, 0.0f, {bd.x, bd.y, bd.z}, INFINITY});
    }
  }
  for (const KdrRay &r : s.rays) {
    KdrHit h;
    check_kdr(kdr_intersect1(ks, &r, &h, KDR_TRACE_DEFAULT), "kdr_intersect1");
    if (h.geom_id == KDR_INVALID_ID || h.geom_id > 1 || h.prim_id >= mesh_of(h.geom_id).normals.size()) continue;
    ++info.bounce_hits;
    V3 o{r.org[0], r.org[1], r.org[2]}, d{r.dir[0], r.dir[1], r.dir[2]};
    V3 n = mesh_of(h.geom_id).normals[h.prim_id];
    if (dot(n, d) > 0) n = n * -1.0f;
    if (dot(n, v.light - (o + d * h.t)) <= 0) continue;  // the light is behind this surface
    V3 so, sd;
    float tf;
    if (shadow_ray(mesh_of(h.geom_id), v, o, d, h.t, h.prim_id, so, sd, tf))
      s.occ_rays.push_back({{so.x, so.y, so.z}, 0.0f, {sd.x, sd.y, sd.z}, tf});
  }
  fill_embree(s);
  return s;
}

void measure_rays(const Options &o, const std::string &name, size_t nt, const RaySet &s) {
  KdrayRays k{&s, {}, {}};
  EmbreeRays e{&s, {}, {}};
  std::vector<int> tcs{1};
  if (o.threads != 1) tcs.push_back(o.threads);
  RayResults k_single, e_single;
  for (Call c : {Call::SINGLE, Call::STREAM, Call::OCCLUDED}) {
    const size_t n = s.count(c);
    for (int th : tcs) {
      std::printf("    %s (%s), %d thread%s, %zu rays\n", call_name(c), call_calls(c), th, th > 1 ? "s" : "", n);
      if (!n) continue;
      // One untimed run each: warms caches and page-faults the arrays, and gives the results compared.
      k.run(c, th);
      e.run(c, th);
      std::vector<double> mk, me, ck, ce, ratio, cratio;
      for (int r = 0; r < o.rounds; ++r) {
        Timing a = k.run(c, th), b = e.run(c, th);
        mk.push_back(n / a.wall / 1e6), me.push_back(n / b.wall / 1e6);
        ck.push_back(n / (a.cpu / th) / 1e6), ce.push_back(n / (b.cpu / th) / 1e6);
        ratio.push_back(mk.back() / me.back()), cratio.push_back(ck.back() / ce.back());
      }
      RayResults rk = k.results(c), re = e.results(c);
      size_t diff = differing(rk, re), pk = positives(rk), pe = positives(re);
      Spread sk = spread_of(mk), se = spread_of(me), sr = spread_of(ratio);
      Spread sck = spread_of(ck), sce = spread_of(ce), scr = spread_of(cratio);
      std::printf("      kdray        %-26s Mrays/s  cpu %7.2f\n", fmt_spread(sk, 2).c_str(), sck.med);
      std::printf("      embree-high  %-26s Mrays/s  cpu %7.2f   ratio %s (cpu %.3f)\n", fmt_spread(se, 2).c_str(),
                  sce.med, fmt_spread(sr, 3).c_str(), scr.med);
      bool occ = c == Call::OCCLUDED;
      std::printf("      %s: %s; %s: kdray %.1f%%, embree-high %.1f%%\n",
                  occ ? "occlusion results that differ" : "rays whose (geom_id, prim_id) differ",
                  pct(diff, n).c_str(), occ ? "occluded" : "hit", 100.0 * pk / n, 100.0 * pe / n);
      std::printf("RESULT incoherent workload=%s call=%s threads=%d scene=%s tris=%zu rays=%zu rounds=%d kdray_mrays=%.3f kdray_min=%.3f kdray_max=%.3f embree_high_mrays=%.3f embree_high_min=%.3f embree_high_max=%.3f ratio=%.4f ratio_min=%.4f ratio_max=%.4f kdray_cpu_mrays=%.3f embree_high_cpu_mrays=%.3f cpu_ratio=%.4f diff=%zu kdray_%s=%zu embree_%s=%zu kdray_isa=%s\n",
                  s.workload.c_str(), call_name(c), th, name.c_str(), nt, n, o.rounds, sk.med, sk.lo, sk.hi, se.med,
                  se.lo, se.hi, sr.med, sr.lo, sr.hi, sck.med, sce.med, scr.med, diff, occ ? "occluded" : "hits", pk,
                  occ ? "occluded" : "hits", pe, kdr_isa_name());
      if (c == Call::SINGLE && th == tcs[0]) k_single = rk, e_single = re;
      if (c == Call::STREAM && th == tcs[0])
        std::printf("      single vs stream within a library, rays that differ: kdray %zu, embree-high %zu\n",
                    differing(k_single, rk), differing(e_single, re));
    }
  }
}

// An Embree triangle geometry with its own copy of the mesh, attached to `s`.
unsigned attach_mesh(RTCDevice dev, RTCScene s, const Mesh &m) {
  RTCGeometry g = mesh_geometry(dev, m);
  unsigned gid = rtcAttachGeometry(s, g);
  rtcReleaseGeometry(g);
  return gid;
}

void run_incoherent(const Options &o, const Mesh &m, const std::string &name, const KdrScene *ks, RTCScene es,
                    RTCDevice dev) {
  std::printf("incoherent rays (issue 14): kdray vs embree-high, %d round%s, the two alternating; Mrays/s = rays /\n"
              "  wall time of the calls alone, median [min..max]; ratio = kdray / embree-high in the same round;\n"
              "  cpu = Mrays per thread-CPU-second x threads; threads take chunks of %d rays\n",
              o.rounds, o.rounds > 1 ? "s" : "", kChunk);
  {
    RaySet s = random_rays(m, ks, es, (size_t)o.rays);
    std::printf("  random: %zu rays from uniform points in the model's box in uniform directions, [0, inf), seed 14;\n"
                "  occluded: the same rays (frame scene: the model alone, %zu triangles)\n",
                s.rays.size(), m.triangles());
    measure_rays(o, name, m.triangles(), s);
  }
  Mesh room = room_around(m);
  KdrScene *rk = nullptr;
  check_kdr(kdr_scene_create(&rk), "kdr_scene_create");
  uint32_t g0 = 0, g1 = 0;
  check_kdr(kdr_scene_add_triangles(rk, m.vertices.data(), m.vertices.size() / 3, 12, m.indices.data(),
                                    m.triangles(), &g0), "kdr_scene_add_triangles");
  check_kdr(kdr_scene_add_triangles(rk, room.vertices.data(), room.vertices.size() / 3, 12, room.indices.data(),
                                    room.triangles(), &g1), "kdr_scene_add_triangles (room)");
  KdrBuildOptions bo;
  kdr_build_options_init(&bo);
  bo.threads = (uint32_t)o.build_threads;
  double t0 = now_seconds();
  check_kdr(kdr_scene_build(rk, &bo), "kdr_scene_build (room)");
  double t1 = now_seconds();
  RTCScene re = rtcNewScene(dev);
  rtcSetSceneFlags(re, RTC_SCENE_FLAG_NONE);
  rtcSetSceneBuildQuality(re, RTC_BUILD_QUALITY_HIGH);
  unsigned e0 = attach_mesh(dev, re, m), e1 = attach_mesh(dev, re, room);
  double t2 = now_seconds();
  rtcCommitScene(re);
  double t3 = now_seconds();
  if (g0 != 0 || g1 != 1 || e0 != 0 || e1 != 1) die("room scene: unexpected geometry ids");
  int side = std::max(4, (int)std::lround(std::sqrt((double)o.rays)));
  View v = room_view(m, room, side);
  BounceInfo bi;
  RaySet s = bounce_rays(m, room, v, rk, re, bi);
  std::printf("  bounce: the model (geometry 0) in a closed room (geometry 1, %zu triangles, box [%.3g %.3g %.3g]..[%.3g %.3g %.3g]);\n"
              "  builds: kdray %.1f ms, embree-high %.1f ms; camera inside the room, eye [%.3g %.3g %.3g], %.0f degrees;\n"
              "  %dx%d primary rays (untimed): %zu hit in kdray, %s differ from embree-high;\n"
              "  single, stream: one cosine-weighted bounce ray per kdray primary hit, [0, inf), %.1f%% of them hit in kdray;\n"
              "  occluded: from each kdray bounce hit that faces the light, toward the point light [%.3g %.3g %.3g]\n",
              room.triangles(), room.lo.x, room.lo.y, room.lo.z, room.hi.x, room.hi.y, room.hi.z, (t1 - t0) * 1e3,
              (t3 - t2) * 1e3, v.eye.x, v.eye.y, v.eye.z,
              2.0 * std::atan(std::sqrt(dot(v.up, v.up))) * 180.0 / 3.14159265, side, side, bi.primary_hits,
              pct(bi.primary_diff, bi.pixels).c_str(), s.rays.empty() ? 0.0 : 100.0 * bi.bounce_hits / s.rays.size(),
              v.light.x, v.light.y, v.light.z);
  measure_rays(o, name, m.triangles() + room.triangles(), s);
  kdr_scene_destroy(rk);
  rtcReleaseScene(re);
}

// ------------------------------------------------------------------------------------------------
// --instances N: N instances of the model on a square grid, each turned about the vertical
// through the model's centre, in both libraries (kdr_scene_add_instance; Embree's instance
// geometry over its HIGH scene, in a HIGH top-level scene); primary and shadow packets (16 rays;
// the shadow rays from the hit point along the library's own normal) over an image framing the
// grid. The model alone is traced by the same loop with a camera framing it: the cost of the
// top level and the instance transforms at the libraries' hit rates.

struct InstanceGrid {
  std::vector<std::array<float, 12>> xfm;  // row-major 3x4, model space to world
  V3 lo, hi;  // the world box
  V3 near_lo, near_hi;  // the box of the last instance, the grid's corner nearest the camera
};

InstanceGrid instance_grid(const Mesh &m, int n) {
  InstanceGrid g;
  V3 c = (m.lo + m.hi) * 0.5f;
  float r = 0.5f * std::sqrt(dot(m.hi - m.lo, m.hi - m.lo));
  float step = 2.1f * r;
  int side = (int)std::ceil(std::sqrt((double)n));
  g.lo = {INFINITY, INFINITY, INFINITY};
  g.hi = {-INFINITY, -INFINITY, -INFINITY};
  for (int k = 0; k < n; ++k) {
    float a = 0.7f * k, co = std::cos(a), si = std::sin(a);
    V3 at = c + V3{step * (k % side), 0.0f, step * (k / side)};
    g.xfm.push_back({co, 0, si, at.x - (co * c.x + si * c.z), 0, 1, 0, at.y - c.y, -si, 0, co,
                     at.z - (-si * c.x + co * c.z)});
    g.lo = {std::min(g.lo.x, at.x - r), std::min(g.lo.y, at.y - r), std::min(g.lo.z, at.z - r)};
    g.hi = {std::max(g.hi.x, at.x + r), std::max(g.hi.y, at.y + r), std::max(g.hi.z, at.z + r)};
    g.near_lo = at - V3{r, r, r}, g.near_hi = at + V3{r, r, r};
  }
  return g;
}

struct PacketRun {
  double mrays = 0;  // primary + shadow rays per second, millions (median over rounds)
  size_t hits = 0, shadow = 0, blocked = 0;
  std::vector<uint32_t> ids;  // per pixel: instance id << 20 ^ prim id, or NONE
};

// One frame of primary + shadow packets over `v` through `trace(primary?, rays, valid, out)`.
template <class Trace>
PacketRun packet_frames(const Options &o, const View &v, Trace trace) {
  PacketRun run;
  std::vector<double> rates;
  int ntiles = (v.size / 4) * (v.size / 4);
  for (int round = 0; round < o.rounds; ++round) {
    std::vector<uint32_t> ids((size_t)v.size * v.size, NONE);
    std::atomic<size_t> hits{0}, shadow{0}, blocked{0};
    Timing t = run_tiles(o.threads, ntiles, [&](int tile) {
      int tw = v.size / 4, tx = tile % tw * 4, ty = tile / tw * 4;
      alignas(64) KdrRayPacket16 rp, sp;
      alignas(64) KdrHitPacket16 hp;
      int32_t valid[16], svalid[16], occ[16];
      for (int i = 0; i < 16; ++i) {
        V3 o3, d;
        primary_ray(v, tx + i % 4, ty + i / 4, o3, d);
        rp.org_x[i] = o3.x, rp.org_y[i] = o3.y, rp.org_z[i] = o3.z;
        rp.dir_x[i] = d.x, rp.dir_y[i] = d.y, rp.dir_z[i] = d.z;
        rp.tnear[i] = 0.0f, rp.tfar[i] = INFINITY;
        valid[i] = -1;
      }
      trace(&rp, valid, &hp, nullptr);
      size_t h = 0, ns = 0, nb = 0;
      for (int i = 0; i < 16; ++i) {
        svalid[i] = 0;
        sp.org_x[i] = sp.org_y[i] = sp.org_z[i] = 0, sp.dir_x[i] = sp.dir_y[i] = 0;
        sp.dir_z[i] = 1, sp.tnear[i] = 0, sp.tfar[i] = 0;
        if (hp.geom_id[i] == KDR_INVALID_ID) continue;
        ++h;
        ids[(size_t)(ty + i / 4) * v.size + tx + i % 4] = hp.inst_id[i] << 20 ^ hp.prim_id[i];
        V3 p = V3{rp.org_x[i], rp.org_y[i], rp.org_z[i]} +
               V3{rp.dir_x[i], rp.dir_y[i], rp.dir_z[i]} * hp.t[i];
        V3 n = normalize({hp.ng_x[i], hp.ng_y[i], hp.ng_z[i]});
        V3 l = v.light - p;
        V3 so = p + n * ((dot(n, l) >= 0 ? 1.0f : -1.0f) * v.eps);
        V3 d = v.light - so;
        float len = std::sqrt(dot(d, d));
        if (!(len > 0) || !finite3(so)) continue;
        d = d * (1.0f / len);
        sp.org_x[i] = so.x, sp.org_y[i] = so.y, sp.org_z[i] = so.z;
        sp.dir_x[i] = d.x, sp.dir_y[i] = d.y, sp.dir_z[i] = d.z;
        sp.tfar[i] = len * (1.0f - 1e-5f);
        svalid[i] = -1;
        ++ns;
      }
      if (ns) {
        trace(&sp, svalid, nullptr, occ);
        for (int i = 0; i < 16; ++i) nb += svalid[i] && occ[i];
      }
      hits += h, shadow += ns, blocked += nb;
    });
    rates.push_back(((double)v.size * v.size + shadow.load()) / t.wall * 1e-6);
    run.hits = hits, run.shadow = shadow, run.blocked = blocked;
    run.ids = std::move(ids);
  }
  run.mrays = median(rates);
  return run;
}

// Diffuse bounces through the instanced scene (single rays, issue 31): from each kdray primary
// hit of view `v`, one cosine-weighted ray about kdray's world normal (the hit's ng, which kdray
// turns into world space); from each bounce hit facing the light, a shadow ray toward it.
RaySet instance_bounce_rays(const View &v, const KdrScene *ks, RTCScene es) {
  RaySet s;
  s.workload = "instanced-bounce";
  s.ks = ks, s.es = es;
  auto bounce_from = [&](V3 o, V3 d, const KdrHit &h, Rng &rng, bool shadow) {
    V3 n = normalize({h.ng[0], h.ng[1], h.ng[2]});
    if (dot(n, d) > 0) n = n * -1.0f;
    V3 p = o + d * h.t, so = p + n * v.eps;
    if (!finite3(so)) return;
    if (!shadow) {
      V3 bd = cosine_direction(n, rng);
      if (finite3(bd)) s.rays.push_back({{so.x, so.y, so.z}, 0.0f, {bd.x, bd.y, bd.z}, INFINITY});
      return;
    }
    V3 l = v.light - so;
    float len = std::sqrt(dot(l, l));
    if (!(len > 0) || dot(n, l) <= 0) return;
    l = l * (1.0f / len);
    s.occ_rays.push_back({{so.x, so.y, so.z}, 0.0f, {l.x, l.y, l.z}, len * (1.0f - 1e-5f)});
  };
  for (int py = 0; py < v.size; ++py)
    for (int px = 0; px < v.size; ++px) {
      V3 o, d;
      KdrHit h = kdray_primary(v, px, py, ks, o, d);
      if (h.geom_id == KDR_INVALID_ID) continue;
      Rng rng(((uint64_t)py << 32 | (uint32_t)px) * 0x2545F4914F6CDD1Dull + 31);
      bounce_from(o, d, h, rng, false);
    }
  for (const KdrRay &r : std::vector<KdrRay>(s.rays)) {
    KdrHit h;
    check_kdr(kdr_intersect1(ks, &r, &h, KDR_TRACE_DEFAULT), "kdr_intersect1");
    if (h.geom_id == KDR_INVALID_ID) continue;
    Rng rng(0);
    bounce_from({r.org[0], r.org[1], r.org[2]}, {r.dir[0], r.dir[1], r.dir[2]}, h, rng, true);
  }
  fill_embree(s);
  return s;
}

// Packet and single-ray tracers for packet_frames: kdray's kdr_intersect16 / kdr_occluded16 and
// kdr_intersect1 / kdr_occluded1, Embree's rtcIntersect16 / rtcOccluded16 and rtcIntersect1 /
// rtcOccluded1. `xfms`: the instances' transforms of an instancing scene, else nullptr.
using Xfms = std::vector<std::array<float, 12>>;

auto kdray_trace(const KdrScene *s) {
  return [s](KdrRayPacket16 *r, int32_t *valid, KdrHitPacket16 *h, int32_t *occ) {
    KdrStatus st = h ? kdr_intersect16(s, valid, r, h, 0) : kdr_occluded16(s, valid, r, occ, 0);
    if (st != KDR_OK) die(std::string("kdray packet call: ") + kdr_last_error_message());
  };
}
// Embree 3 reports an instance hit's Ng in the instanced scene's space: turned into the world
// by the instance's rotation (the grid's transforms are rotations and moves), as kdray's is.
auto embree_trace(RTCScene s, const Xfms *xfms) {
  return [s, xfms](KdrRayPacket16 *r, int32_t *valid, KdrHitPacket16 *h, int32_t *occ) {
    alignas(64) RTCRayHit16 rh;
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    for (int i = 0; i < 16; ++i) {
      rh.ray.org_x[i] = r->org_x[i], rh.ray.org_y[i] = r->org_y[i], rh.ray.org_z[i] = r->org_z[i];
      rh.ray.dir_x[i] = r->dir_x[i], rh.ray.dir_y[i] = r->dir_y[i], rh.ray.dir_z[i] = r->dir_z[i];
      rh.ray.tnear[i] = r->tnear[i], rh.ray.tfar[i] = r->tfar[i];
      rh.ray.time[i] = 0, rh.ray.mask[i] = 0xFFFFFFFFu, rh.ray.id[i] = 0, rh.ray.flags[i] = 0;
      rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID, rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
    }
    if (h) {
      rtcIntersect16(valid, s, &ctx, &rh);
      for (int i = 0; i < 16; ++i) {
        h->geom_id[i] = valid[i] ? rh.hit.geomID[i] : KDR_INVALID_ID;
        h->inst_id[i] = rh.hit.instID[0][i];
        h->prim_id[i] = rh.hit.primID[i];
        h->t[i] = rh.ray.tfar[i];
        float n[3] = {rh.hit.Ng_x[i], rh.hit.Ng_y[i], rh.hit.Ng_z[i]};
        uint32_t inst = rh.hit.instID[0][i];
        if (valid[i] && h->geom_id[i] != KDR_INVALID_ID && xfms && inst != RTC_INVALID_GEOMETRY_ID) {
          const float *m = (*xfms)[inst].data();
          float *out[3] = {h->ng_x, h->ng_y, h->ng_z};
          for (int k = 0; k < 3; ++k) out[k][i] = m[4 * k] * n[0] + m[4 * k + 1] * n[1] + m[4 * k + 2] * n[2];
        } else {
          h->ng_x[i] = n[0], h->ng_y[i] = n[1], h->ng_z[i] = n[2];
        }
      }
    } else {
      rtcOccluded16(valid, s, &ctx, &rh.ray);
      for (int i = 0; i < 16; ++i) occ[i] = valid[i] && rh.ray.tfar[i] == -INFINITY;
    }
  };
}
auto kdray_single(const KdrScene *s) {
  return [s](KdrRayPacket16 *r, int32_t *valid, KdrHitPacket16 *h, int32_t *occ) {
    for (int i = 0; i < 16; ++i) {
      if (!valid[i]) continue;
      KdrRay ray = {{r->org_x[i], r->org_y[i], r->org_z[i]}, r->tnear[i],
                    {r->dir_x[i], r->dir_y[i], r->dir_z[i]}, r->tfar[i]};
      KdrHit hit;
      KdrStatus st = h ? kdr_intersect1(s, &ray, &hit, 0) : kdr_occluded1(s, &ray, &occ[i], 0);
      if (st != KDR_OK) die(std::string("kdray single-ray call: ") + kdr_last_error_message());
      if (!h) continue;
      h->t[i] = hit.t, h->u[i] = hit.u, h->v[i] = hit.v;
      h->ng_x[i] = hit.ng[0], h->ng_y[i] = hit.ng[1], h->ng_z[i] = hit.ng[2];
      h->geom_id[i] = hit.geom_id, h->prim_id[i] = hit.prim_id, h->inst_id[i] = hit.inst_id;
    }
  };
}
auto embree_single(RTCScene s, const Xfms *xfms) {
  return [s, xfms](KdrRayPacket16 *r, int32_t *valid, KdrHitPacket16 *h, int32_t *occ) {
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    for (int i = 0; i < 16; ++i) {
      if (!valid[i]) continue;
      RTCRayHit rh;
      rh.ray.org_x = r->org_x[i], rh.ray.org_y = r->org_y[i], rh.ray.org_z = r->org_z[i];
      rh.ray.dir_x = r->dir_x[i], rh.ray.dir_y = r->dir_y[i], rh.ray.dir_z = r->dir_z[i];
      rh.ray.tnear = r->tnear[i], rh.ray.tfar = r->tfar[i];
      rh.ray.time = 0, rh.ray.mask = 0xFFFFFFFFu, rh.ray.id = 0, rh.ray.flags = 0;
      if (!h) {
        rtcOccluded1(s, &ctx, &rh.ray);
        occ[i] = rh.ray.tfar == -INFINITY;
        continue;
      }
      rh.hit.geomID = RTC_INVALID_GEOMETRY_ID, rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
      rtcIntersect1(s, &ctx, &rh);
      h->geom_id[i] = rh.hit.geomID, h->prim_id[i] = rh.hit.primID;
      h->inst_id[i] = rh.hit.instID[0], h->t[i] = rh.ray.tfar;
      float n[3] = {rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z};
      uint32_t inst = rh.hit.instID[0];
      if (rh.hit.geomID != RTC_INVALID_GEOMETRY_ID && xfms && inst != RTC_INVALID_GEOMETRY_ID) {
        const float *m = (*xfms)[inst].data();
        for (int k = 0; k < 3; ++k) n[k] = m[4 * k] * rh.hit.Ng_x + m[4 * k + 1] * rh.hit.Ng_y +
                                           m[4 * k + 2] * rh.hit.Ng_z;
      }
      h->ng_x[i] = n[0], h->ng_y[i] = n[1], h->ng_z[i] = n[2];
    }
  };
}

void run_instances(const Options &o, const Mesh &m, const std::string &name, const KdrScene *model,
                   RTCScene emodel, RTCDevice dev) {
  InstanceGrid g = instance_grid(m, o.instances);
  // kdray: the instancing scene.
  KdrScene *ks = nullptr;
  check_kdr(kdr_scene_create(&ks), "kdr_scene_create");
  for (auto &x : g.xfm) {
    uint32_t id;
    check_kdr(kdr_scene_add_instance(ks, model, x.data(), &id), "kdr_scene_add_instance");
  }
  double t0 = now_seconds();
  check_kdr(kdr_scene_build(ks, nullptr), "kdr_scene_build (instances)");
  double k_ms = (now_seconds() - t0) * 1e3;
  KdrSceneInfo ki;
  check_kdr(kdr_scene_get_info(ks, &ki), "kdr_scene_get_info");
  // Embree: instances of the HIGH scene, row-major 3x4 as kdray's.
  t0 = now_seconds();
  RTCScene es = rtcNewScene(dev);
  rtcSetSceneBuildQuality(es, RTC_BUILD_QUALITY_HIGH);
  for (auto &x : g.xfm) {
    RTCGeometry gi = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_INSTANCE);
    rtcSetGeometryInstancedScene(gi, emodel);
    rtcSetGeometryTransform(gi, 0, RTC_FORMAT_FLOAT3X4_ROW_MAJOR, x.data());
    rtcCommitGeometry(gi);
    rtcAttachGeometry(es, gi);
    rtcReleaseGeometry(gi);
  }
  rtcCommitScene(es);
  double e_ms = (now_seconds() - t0) * 1e3;
  std::printf("instances: %d of %s; build kdray %.2f ms (%.1f KB), Embree %.2f ms (instance setup "
              "and commit)\n",
              o.instances, name.c_str(), k_ms, ki.bytes_total / 1e3, e_ms);

  // The grid at a glance; close up, the corner instance nearest the camera framed as the model
  // alone is (the same screen coverage; the rays that miss it go on into the grid behind it);
  // the model alone. The same frames with a call per ray (kdr_intersect1 / kdr_occluded1 against
  // rtcIntersect1 / rtcOccluded1): the single-ray path through the instances.
  const Xfms *xfms = &g.xfm;
  Mesh world, corner;
  world.lo = g.lo, world.hi = g.hi;
  corner.lo = g.near_lo, corner.hi = g.near_hi;
  View wv = make_view(world, o.size), cv = make_view(corner, o.size), mv = make_view(m, o.size);
  PacketRun kw, ew, kc, ec, km, em, ksw, esw, ksc, esc;
  for (int rep = 0; rep < 2; ++rep) {  // alternating, each library's rounds in one go
    kw = packet_frames(o, wv, kdray_trace(ks));
    ew = packet_frames(o, wv, embree_trace(es, xfms));
    kc = packet_frames(o, cv, kdray_trace(ks));
    ec = packet_frames(o, cv, embree_trace(es, xfms));
    km = packet_frames(o, mv, kdray_trace(model));
    em = packet_frames(o, mv, embree_trace(emodel, nullptr));
    if (o.single) {
      ksw = packet_frames(o, wv, kdray_single(ks));
      esw = packet_frames(o, wv, embree_single(es, xfms));
      ksc = packet_frames(o, cv, kdray_single(ks));
      esc = packet_frames(o, cv, embree_single(es, xfms));
    }
  }
  size_t same = 0, px = kw.ids.size();
  for (size_t i = 0; i < px; ++i) same += kw.ids[i] == ew.ids[i];
  auto line = [&](const char *what, const PacketRun &k, const PacketRun &e, size_t pixels) {
    std::printf("  %-9s kdray %7.2f Mrays/s, Embree %7.2f (ratio %.3f); hits %.1f%% of pixels, "
                "shadow rays %zu, blocked %zu (Embree %zu)\n",
                what, k.mrays, e.mrays, k.mrays / e.mrays, 100.0 * k.hits / pixels, k.shadow,
                k.blocked, e.blocked);
  };
  size_t close_same = 0;
  for (size_t i = 0; i < px; ++i) close_same += kc.ids[i] == ec.ids[i];
  line("instances", kw, ew, px);
  line("close-up", kc, ec, px);
  line("model", km, em, px);
  if (o.single) {
    line("single", ksw, esw, px);
    line("single cu", ksc, esc, px);
  }
  std::printf("  kdray instanced / alone %.3f (close-up %.3f), Embree %.3f (%.3f); pixels with the "
              "same instance and triangle as Embree %s (close-up %s)\n",
              kw.mrays / km.mrays, kc.mrays / km.mrays, ew.mrays / em.mrays, ec.mrays / em.mrays,
              pct(same, px).c_str(), pct(close_same, px).c_str());
  std::printf("RESULT instances scene=%s n=%d threads=%d kdray_mrays=%.3f embree_mrays=%.3f "
              "ratio=%.4f kdray_model_mrays=%.3f embree_model_mrays=%.3f kdray_over_model=%.4f "
              "embree_over_model=%.4f hit_fraction=%.4f model_hit_fraction=%.4f kdray_build_ms=%.3f "
              "embree_build_ms=%.3f kdray_bytes=%llu same_pixels=%zu pixels=%zu kdray_close_mrays=%.3f "
              "embree_close_mrays=%.3f close_ratio=%.4f close_hit_fraction=%.4f "
              "single_ratio=%.4f single_close_ratio=%.4f\n",
              name.c_str(), o.instances, o.threads, kw.mrays, ew.mrays, kw.mrays / ew.mrays,
              km.mrays, em.mrays, kw.mrays / km.mrays, ew.mrays / em.mrays, (double)kw.hits / px,
              (double)km.hits / px, k_ms, e_ms, (unsigned long long)ki.bytes_total, same, px,
              kc.mrays, ec.mrays, kc.mrays / ec.mrays, (double)kc.hits / px,
              o.single ? ksw.mrays / esw.mrays : 0.0, o.single ? ksc.mrays / esc.mrays : 0.0);
  if (o.single) {
    // Diffuse bounces through the instanced scene, from the close-up's primary hits (a view of
    // the size the incoherent workloads use).
    View bv = make_view(corner, std::max(4, (int)std::lround(std::sqrt((double)o.rays)) / 4 * 4));
    RaySet b = instance_bounce_rays(bv, ks, es);
    std::printf("  instanced bounces: %zu bounce rays from the close-up's primary hits, %zu shadow rays "
                "from their hits toward the light\n",
                b.rays.size(), b.occ_rays.size());
    measure_rays(o, name + "-instanced", (size_t)o.instances * m.triangles(), b);
  }
  kdr_scene_destroy(ks);
  rtcReleaseScene(es);
}

// Bytes per triangle of a kdray scene for each structure set, with its copy of the mesh and with
// the caller's buffers shared (kdr_scene_add_shared_triangles), beside Embree HIGH's with its
// copy and without it (what rtcSetSharedGeometryBuffer leaves: the BVH alone).
void memory_table(const Options &o, const Mesh &m, const std::string &name,
                  const EmbreeBuild &high) {
  double nt = (double)std::max<size_t>(1, m.triangles());
  struct Set {
    uint32_t bits;
    const char *name;
  };
  const Set sets[3] = {{KDR_STRUCTURE_KD_TREE | KDR_STRUCTURE_WIDE_BVH, "both"},
                       {KDR_STRUCTURE_KD_TREE, "kd"},
                       {KDR_STRUCTURE_WIDE_BVH, "wide"}};
  std::printf("memory, bytes per triangle (Embree HIGH %.1f with its copy, %.1f shared)\n",
              high.bytes / nt, (high.bytes - high.buffer_bytes) / nt);
  for (const Set &set : sets) {
    double per[2], peak[2];
    for (int shared = 0; shared < 2; ++shared) {
      KdrScene *s = nullptr;
      heap::start();
      check_kdr(kdr_scene_create(&s), "kdr_scene_create");
      uint32_t gid = 0;
      auto add = shared ? kdr_scene_add_shared_triangles : kdr_scene_add_triangles;
      check_kdr(add(s, m.vertices.data(), m.vertices.size() / 3, 12, m.indices.data(),
                    m.triangles(), &gid),
                "adding the mesh");
      KdrBuildOptions bo;
      kdr_build_options_init(&bo);
      bo.structures = set.bits;
      bo.threads = (uint32_t)o.build_threads;
      check_kdr(kdr_scene_build(s, &bo), "kdr_scene_build");
      long long held = heap::current.load();
      heap::stop();
      KdrSceneInfo info;
      check_kdr(kdr_scene_get_info(s, &info), "kdr_scene_get_info");
      per[shared] = info.bytes_total / nt;
      peak[shared] = heap::peak.load() / nt;
      std::printf("RESULT memory lib=kdray scene=%s structures=%s buffers=%s bytes=%llu "
                  "bytes_per_tri=%.2f heap_bytes=%lld peak_bytes=%lld peak_bytes_per_tri=%.2f\n",
                  name.c_str(), set.name, shared ? "shared" : "copied",
                  (unsigned long long)info.bytes_total, per[shared], held, heap::peak.load(),
                  peak[shared]);
      kdr_scene_destroy(s);
    }
    std::printf("  kdray %-4s       %.1f with its copy, %.1f shared; peak during the build %.1f / %.1f\n",
                set.name, per[0], per[1], peak[0], peak[1]);
  }
  std::printf("  Embree HIGH      peak during the build %.1f (its memory monitor)\n",
              high.peak_extra / nt);
  std::printf("RESULT memory lib=embree quality=high scene=%s bytes_per_tri=%.2f shared_bytes_per_tri=%.2f peak_bytes_per_tri=%.2f\n",
              name.c_str(), high.bytes / nt, (high.bytes - high.buffer_bytes) / nt,
              high.peak_extra / nt);
}

// --refit: animation (issue 32). Frame f moves every vertex by up to 5% of the model's size (a
// wave whose phase changes each frame), then each contestant brings its structures up to date:
// kdray's KDR_BUILD_QUALITY_REFIT with both structures (the wide BVH refit, the kd-tree built
// again as FAST) and with the wide BVH alone (refit only), and a FAST build of both; Embree's
// refit (scene quality LOW, the geometry's RTC_BUILD_QUALITY_REFIT: its two-level BVH refits the
// geometry's; the vertex buffer written, rtcUpdateGeometryBuffer, rtcCommitGeometry,
// rtcCommitScene). The times include writing the vertices (kdray copies them in
// kdr_scene_update_vertices, Embree's buffer is written in place). Then the last frame is traced
// (primary + shadow packets, and single rays) through each refit scene beside a fresh HIGH build
// of the same positions: what refitting costs the trace.
std::vector<float> deformed(const Mesh &m, int frame) {
  V3 ext = m.hi - m.lo;
  float size = std::sqrt(dot(ext, ext));
  float a = 0.05f * size / std::sqrt(3.0f), k = 6.2831853f * 2.0f / size, ph = 0.7f * frame;
  std::vector<float> v = m.vertices;
  for (size_t i = 0; i + 2 < v.size(); i += 3) {
    float x = v[i], y = v[i + 1], z = v[i + 2];
    v[i] = x + a * std::sin(k * y + ph);
    v[i + 1] = y + a * std::sin(k * z + 2 * ph);
    v[i + 2] = z + a * std::sin(k * x + 3 * ph);
  }
  return v;
}

KdrScene *kdray_scene_of(const Mesh &m, uint32_t structures, KdrBuildQuality q, int threads) {
  KdrScene *s = nullptr;
  check_kdr(kdr_scene_create(&s), "kdr_scene_create");
  uint32_t gid = 0;
  check_kdr(kdr_scene_add_triangles(s, m.vertices.data(), m.vertices.size() / 3, 12, m.indices.data(),
                                    m.triangles(), &gid),
            "kdr_scene_add_triangles");
  KdrBuildOptions bo;
  kdr_build_options_init(&bo);
  bo.structures = structures, bo.quality = q, bo.threads = (uint32_t)threads;
  check_kdr(kdr_scene_build(s, &bo), "kdr_scene_build");
  return s;
}

void run_refit(const Options &o, const Mesh &m, const std::string &name, RTCDevice dev) {
  const int frames = std::max(3, o.build_rounds);
  size_t nv = m.vertices.size() / 3;
  std::vector<std::vector<float>> pos;
  for (int f = 0; f < frames; ++f) pos.push_back(deformed(m, f + 1));
  struct Animated {
    const char *name;
    uint32_t structures;
    KdrBuildQuality q;
    KdrScene *scene = nullptr;
    std::vector<double> ms;
  };
  const uint32_t both = KDR_STRUCTURE_KD_TREE | KDR_STRUCTURE_WIDE_BVH;
  Animated ks[] = {{"refit", both, KDR_BUILD_QUALITY_REFIT, nullptr, {}},
                   {"refit-wide", KDR_STRUCTURE_WIDE_BVH, KDR_BUILD_QUALITY_REFIT, nullptr, {}},
                   {"fast", both, KDR_BUILD_QUALITY_FAST, nullptr, {}}};
  for (Animated &k : ks) k.scene = kdray_scene_of(m, k.structures, KDR_BUILD_QUALITY_HIGH, o.build_threads);
  RTCScene er = rtcNewScene(dev);
  rtcSetSceneBuildQuality(er, RTC_BUILD_QUALITY_LOW);
  RTCGeometry eg = mesh_geometry(dev, m, RTC_BUILD_QUALITY_REFIT);
  rtcAttachGeometry(er, eg);
  rtcCommitScene(er);
  std::vector<double> ems;
  for (int f = 0; f < frames; ++f) {  // the contestants alternate frame by frame
    for (Animated &k : ks) {
      KdrBuildOptions bo;
      kdr_build_options_init(&bo);
      bo.structures = k.structures, bo.quality = k.q, bo.threads = (uint32_t)o.build_threads;
      double t0 = now_seconds();
      check_kdr(kdr_scene_update_vertices(k.scene, 0, pos[f].data(), nv, 12), "kdr_scene_update_vertices");
      check_kdr(kdr_scene_build(k.scene, &bo), "kdr_scene_build");
      k.ms.push_back((now_seconds() - t0) * 1e3);
      KdrSceneInfo info;
      check_kdr(kdr_scene_get_info(k.scene, &info), "kdr_scene_get_info");
      if (info.quality != (uint32_t)k.q) die(std::string("kdray ") + k.name + ": the build was not a " + k.name);
    }
    double t0 = now_seconds();
    std::memcpy(rtcGetGeometryBufferData(eg, RTC_BUFFER_TYPE_VERTEX, 0), pos[f].data(), nv * 3 * sizeof(float));
    rtcUpdateGeometryBuffer(eg, RTC_BUFFER_TYPE_VERTEX, 0);
    rtcCommitGeometry(eg);
    rtcCommitScene(er);
    ems.push_back((now_seconds() - t0) * 1e3);
  }
  std::printf("refit (%d frames, every vertex moved by up to 5%% of the model's size; ms per frame, median "
              "[min..max], vertex upload included)\n",
              frames);
  Spread e = spread_of(ems);
  std::printf("  embree refit     %s ms\n", fmt_spread(e, 2).c_str());
  std::printf("RESULT refit lib=embree kind=refit scene=%s tris=%zu ms=%.3f ms_min=%.3f frames=%d\n",
              name.c_str(), m.triangles(), e.med, e.lo, frames);
  for (Animated &k : ks) {
    Spread sp = spread_of(k.ms);
    std::printf("  kdray %-10s %s ms (%.2fx Embree's refit)\n", k.name, fmt_spread(sp, 2).c_str(), sp.med / e.med);
    std::printf("RESULT refit lib=kdray kind=%s scene=%s tris=%zu ms=%.3f ms_min=%.3f ratio=%.3f frames=%d\n",
                k.name, name.c_str(), m.triangles(), sp.med, sp.lo, sp.med / e.med, frames);
  }
  // The last frame traced: each refit scene beside a fresh HIGH build of the same positions.
  Mesh last = m;
  last.vertices = pos.back();
  KdrScene *kh = kdray_scene_of(last, KDR_STRUCTURE_KD_TREE | KDR_STRUCTURE_WIDE_BVH, KDR_BUILD_QUALITY_HIGH,
                                o.build_threads);
  RTCScene eh = rtcNewScene(dev);
  rtcSetSceneBuildQuality(eh, RTC_BUILD_QUALITY_HIGH);
  attach_mesh(dev, eh, last);
  rtcCommitScene(eh);
  View v = make_view(m, o.size);
  PacketRun kp, khp, ep, ehp, k1, kh1, kw1, e1, eh1;
  for (int rep = 0; rep < 2; ++rep) {  // alternating, each contestant's rounds in one go
    kp = packet_frames(o, v, kdray_trace(ks[0].scene));
    khp = packet_frames(o, v, kdray_trace(kh));
    ep = packet_frames(o, v, embree_trace(er, nullptr));
    ehp = packet_frames(o, v, embree_trace(eh, nullptr));
    if (o.single) {
      k1 = packet_frames(o, v, kdray_single(ks[0].scene));
      kw1 = packet_frames(o, v, kdray_single(ks[1].scene));
      kh1 = packet_frames(o, v, kdray_single(kh));
      e1 = packet_frames(o, v, embree_single(er, nullptr));
      eh1 = packet_frames(o, v, embree_single(eh, nullptr));
    }
  }
  std::printf("  traced after the last frame, Mrays/s (primary + shadow), refit / fresh HIGH:\n");
  std::printf("    packets      kdray %.1f / %.1f (%.2f), embree %.1f / %.1f (%.2f); kdray / embree refit %.2f\n",
              kp.mrays, khp.mrays, kp.mrays / khp.mrays, ep.mrays, ehp.mrays, ep.mrays / ehp.mrays,
              kp.mrays / ep.mrays);
  std::printf("RESULT refit-trace scene=%s path=packets kdray_refit=%.3f kdray_high=%.3f embree_refit=%.3f "
              "embree_high=%.3f\n",
              name.c_str(), kp.mrays, khp.mrays, ep.mrays, ehp.mrays);
  if (o.single) {
    std::printf("    single rays  kdray %.1f (wide alone %.1f) / %.1f (%.2f), embree %.1f / %.1f (%.2f); kdray / embree "
                "refit %.2f\n",
                k1.mrays, kw1.mrays, kh1.mrays, k1.mrays / kh1.mrays, e1.mrays, eh1.mrays, e1.mrays / eh1.mrays,
                k1.mrays / e1.mrays);
    std::printf("RESULT refit-trace scene=%s path=single kdray_refit=%.3f kdray_refit_wide=%.3f kdray_high=%.3f "
                "embree_refit=%.3f embree_high=%.3f\n",
                name.c_str(), k1.mrays, kw1.mrays, kh1.mrays, e1.mrays, eh1.mrays);
  }
  for (Animated &k : ks) kdr_scene_destroy(k.scene);
  kdr_scene_destroy(kh);
  rtcReleaseGeometry(eg);
  rtcReleaseScene(er);
  rtcReleaseScene(eh);
}

void run_scene(const Options &o, const Mesh &m, RTCDevice dev, EmbreeMemory &mem) {
  std::string name = basename_of(m.path);
  size_t nt = m.triangles();
  std::printf("\n== %s: %zu triangles, %zu vertices\n", name.c_str(), nt, m.vertices.size() / 3);
  View view = make_view(m, o.size);

  std::printf("build (%d round%s, median [min..max])\n", o.build_rounds, o.build_rounds > 1 ? "s" : "");
  EmbreeBuild high = embree_build(dev, mem, m, RTC_BUILD_QUALITY_HIGH, o.build_rounds);
  report_embree_build(name, m, "high", high);
  EmbreeBuild med = embree_build(dev, mem, m, RTC_BUILD_QUALITY_MEDIUM, o.build_rounds);
  report_embree_build(name, m, "medium", med);
  if (o.only_embree_build) {
    rtcReleaseScene(high.scene);
    rtcReleaseScene(med.scene);
    return;
  }

  std::vector<double> add_ms, build_ms, info_ms;
  KdrSceneInfo info;
  KdrScene *ks = kdray_build(m, o, add_ms, build_ms, info_ms, info);
  {
    Spread b = spread_of(build_ms), bi = spread_of(info_ms), a = spread_of(add_ms);
    double ntd = (double)std::max<size_t>(1, nt);
    // The build kdr_build_options_init chose (KDRAY_BUILD_QUALITY=fast selects FAST).
    const char *quality = info.quality == (uint32_t)KDR_BUILD_QUALITY_FAST ? "fast" : "high";
    std::printf("  kdray (%s)      kdr_scene_build %s ms wall, build_seconds %s ms; add_triangles %s ms\n",
                quality, fmt_spread(b, 1).c_str(), fmt_spread(bi, 1).c_str(), fmt_spread(a, 1).c_str());
    std::printf("                   memory %.1f MB = %.1f B/tri (triangles %.1f, nodes %.1f, references %.1f B/tri)\n",
                info.bytes_total / 1e6, info.bytes_total / ntd, info.bytes_triangles / ntd,
                info.bytes_nodes / ntd, info.bytes_references / ntd);
    std::printf("                   %llu nodes, %llu leaves, %llu references (%.2f/tri), depth %u, SAH %.2f, %llu invalid, %llu axis-aligned\n",
                (unsigned long long)info.nodes, (unsigned long long)info.leaves,
                (unsigned long long)info.references, info.references / ntd, info.max_depth,
                info.sah_cost, (unsigned long long)info.invalid_triangles,
                (unsigned long long)info.axis_aligned_triangles);
    std::printf("RESULT build lib=kdray quality=%s scene=%s tris=%zu build_ms=%.3f build_ms_min=%.3f build_ms_max=%.3f build_seconds_ms=%.3f add_ms=%.3f bytes=%llu bytes_per_tri=%.2f nodes=%llu leaves=%llu references=%llu max_depth=%u rounds=%zu\n",
                quality, name.c_str(), nt, b.med, b.lo, b.hi, bi.med, a.med,
                (unsigned long long)info.bytes_total, info.bytes_total / ntd,
                (unsigned long long)info.nodes, (unsigned long long)info.leaves,
                (unsigned long long)info.references, info.max_depth, build_ms.size());
  }
  if (o.obj_check) check_against_add_obj(m, ks, info, view);
  if (o.memory_table) memory_table(o, m, name, high);
  if (o.call_cost) call_cost(name, make_view(m, 1024), ks, high.scene);
  if (o.instances > 0) run_instances(o, m, name, ks, high.scene, dev);
  if (o.refit) run_refit(o, m, name, dev);
  if (o.only_instances || o.only_refit) {
    kdr_scene_destroy(ks);
    rtcReleaseScene(high.scene);
    rtcReleaseScene(med.scene);
    return;
  }
  if (!o.frames) {
    run_incoherent(o, m, name, ks, high.scene, dev);
    kdr_scene_destroy(ks);
    rtcReleaseScene(high.scene);
    rtcReleaseScene(med.scene);
    return;
  }

  KdrScene *ks_noaa = nullptr;
  if (o.kdray_variants) {
    KdrBuildOptions bo;
    kdr_build_options_init(&bo);
    bo.threads = (uint32_t)o.build_threads;
    bo.axis_aligned_path = 0;
    check_kdr(kdr_scene_create(&ks_noaa), "kdr_scene_create");
    uint32_t gid = 0;
    check_kdr(kdr_scene_add_triangles(ks_noaa, m.vertices.data(), m.vertices.size() / 3, 12,
                                      m.indices.data(), m.triangles(), &gid),
              "kdr_scene_add_triangles");
    check_kdr(kdr_scene_build(ks_noaa, &bo), "kdr_scene_build (axis_aligned_path = 0)");
  }

  // The same triangles built with the other quality, traced as one more contestant.
  KdrScene *ks_other = nullptr;
  const char *other_name = info.quality == (uint32_t)KDR_BUILD_QUALITY_FAST ? "kdray-high" : "kdray-fast";
  if (o.kdray_other_build) {
    KdrBuildOptions bo;
    kdr_build_options_init(&bo);
    bo.threads = (uint32_t)o.build_threads;
    bo.quality = info.quality == (uint32_t)KDR_BUILD_QUALITY_FAST ? KDR_BUILD_QUALITY_HIGH
                                                                   : KDR_BUILD_QUALITY_FAST;
    check_kdr(kdr_scene_create(&ks_other), "kdr_scene_create");
    uint32_t gid = 0;
    check_kdr(kdr_scene_add_triangles(ks_other, m.vertices.data(), m.vertices.size() / 3, 12,
                                      m.indices.data(), m.triangles(), &gid),
              "kdr_scene_add_triangles");
    check_kdr(kdr_scene_build(ks_other, &bo), "kdr_scene_build (the other quality)");
  }

  const int ntiles = (o.size / 4) * (o.size / 4);
  const size_t npx = (size_t)o.size * o.size;
  KdrayFrames kf{ks, &m, &view};
  KdrayFrames kf_mb{ks, &m, &view, KDR_TRACE_MAILBOX}, kf_noaa{ks_noaa, &m, &view};
  KdrayFrames kf_other{ks_other, &m, &view};
  EmbreeFrames eh{high.scene, &m, &view}, em{med.scene, &m, &view};
  LibCycles cyc[5], cyc1[5];
  if (o.lib_cycles) {
    KdrayFrames *kfs[] = {&kf, &kf_mb, &kf_noaa};
    for (int i = 0; i < 3; ++i) kfs[i]->cyc = &cyc[i], kfs[i]->cyc1 = &cyc1[i];
    eh.cyc = &cyc[3], em.cyc = &cyc[4];
    eh.cyc1 = &cyc1[3], em.cyc1 = &cyc1[4];
  }

  // Contestants, in the order they take turns within a round.
  std::vector<Contestant> cs;
  for (bool packet : {true, false}) {
    if (!packet && !o.single) continue;
    cs.push_back({"kdray", packet, &kf, nullptr, Image(npx), {}, {}, {}});
    cs.push_back({"embree-high", packet, nullptr, &eh, Image(npx), {}, {}, {}});
    if (o.medium) cs.push_back({"embree-medium", packet, nullptr, &em, Image(npx), {}, {}, {}});
    if (o.kdray_variants) {
      cs.push_back({"kdray-mailbox", packet, &kf_mb, nullptr, Image(npx), {}, {}, {}});
      cs.push_back({"kdray-no-axis-path", packet, &kf_noaa, nullptr, Image(npx), {}, {}, {}});
    }
    if (o.kdray_other_build)
      cs.push_back({other_name, packet, &kf_other, nullptr, Image(npx), {}, {}, {}});
  }
  auto find = [&](const char *n, bool packet) -> Contestant * {
    for (auto &c : cs)
      if (c.packet == packet && c.name == n) return &c;
    return nullptr;
  };
  auto run = [&](Contestant &c) {
    Failure fail;
    Image &img = c.img;
    Timing s;
    if (c.kf) {
      const KdrayFrames &f = *c.kf;
      if (c.packet)
        s = run_tiles(o.threads, ntiles, [&](int t) { if (!fail.failed) f.packet_tile(t, img, fail); });
      else
        s = run_tiles(o.threads, ntiles, [&](int t) { if (!fail.failed) f.single_tile(t, img, fail); });
    } else {
      const EmbreeFrames &f = *c.ef;
      if (c.packet)
        s = run_tiles(o.threads, ntiles, [&](int t) { f.packet_tile(t, img); });
      else
        s = run_tiles(o.threads, ntiles, [&](int t) { f.single_tile(t, img); });
    }
    if (fail.failed) die(c.name + ": " + fail.msg);
    return s;
  };
  // One untimed frame each: warms caches and page-faults the image, and gives the pixels compared.
  for (auto &c : cs) {
    run(c);
    c.rays = (double)npx + (double)c.img.shadow_rays();
  }
  for (int r = 0; r < o.rounds; ++r) {
    for (auto &c : cs) {
      Timing s = run(c);
      c.mrays.push_back(c.rays / s.wall / 1e6);
      c.fps.push_back(1.0 / s.wall);
      // Per thread-CPU-second, times the thread count: what the run would give on an idle machine
      // if contention only stole time slices.
      c.cpu_mrays.push_back(c.rays / (s.cpu / o.threads) / 1e6);
    }
  }

  const Image &ref = find("embree-high", true)->img;
  size_t hits = ref.hits(), shadows = ref.shadow_rays(), lit = 0;
  for (int8_t x : ref.occ) lit += x == 0;
  std::printf("trace  %dx%d = %zu primary rays in 4x4 tiles, %d threads, %d round%s, kdray isa %s; embree-high: %.1f%% hit, %zu shadow rays (%.1f%% lit)\n",
              o.size, o.size, npx, o.threads, o.rounds, o.rounds > 1 ? "s" : "", kdr_isa_name(),
              100.0 * hits / npx, shadows, shadows ? 100.0 * lit / shadows : 0.0);
  std::printf("  Mrays/s = (primary + shadow rays) / wall time, median [min..max]; ratio = to embree-high in the same round\n");
  std::printf("  cpu = Mrays per thread-CPU-second x threads (less sensitive to other load on the machine)\n");
  auto per_round_ratio = [&](const Contestant &a, const Contestant &b, bool cpu) {
    std::vector<double> r;
    for (int i = 0; i < o.rounds; ++i)
      r.push_back(cpu ? a.cpu_mrays[i] / b.cpu_mrays[i] : a.mrays[i] / b.mrays[i]);
    return spread_of(r);
  };
  for (bool packet : {true, false}) {
    const char *mode = packet ? "packet" : "single";
    Contestant *k = find("kdray", packet), *e = find("embree-high", packet);
    if (!k) continue;
    std::printf("  %s%s\n", mode, packet ? " (kdr_intersect16/kdr_occluded16, rtcIntersect16/rtcOccluded16)"
                                         : " (kdr_intersect1/kdr_occluded1, rtcIntersect1/rtcOccluded1)");
    for (auto &c : cs) {
      if (c.packet != packet) continue;
      Spread sm = spread_of(c.mrays), sc = spread_of(c.cpu_mrays), sf = spread_of(c.fps);
      std::printf("    %-19s %-24s %6.2f fps  cpu %7.2f", c.name.c_str(), fmt_spread(sm, 2).c_str(), sf.med, sc.med);
      if (&c != e) std::printf("   ratio %s", fmt_spread(per_round_ratio(c, *e, false), 3).c_str());
      std::printf("\n");
    }
    if (!packet && o.lib_cycles) {
      std::printf("    library cycles per call (TSC, all rounds): primary with a hit / primary miss / shadow\n");
      for (auto &c : cs) {
        if (c.packet) continue;
        const LibCycles *lc = c.kf ? c.kf->cyc1 : c.ef->cyc1;
        std::printf("      %-19s %8.0f / %6.0f / %8.0f   (%llu / %llu / %llu calls)\n", c.name.c_str(),
                    lc->per_call(LibCycles::PRIMARY_HIT), lc->per_call(LibCycles::PRIMARY_MISS),
                    lc->per_call(LibCycles::SHADOW), (unsigned long long)lc->calls[0].load(),
                    (unsigned long long)lc->calls[1].load(), (unsigned long long)lc->calls[2].load());
        std::printf("RESULT cycles mode=single scene=%s name=%s primary_hit=%.0f primary_miss=%.0f shadow=%.0f\n",
                    name.c_str(), c.name.c_str(), lc->per_call(LibCycles::PRIMARY_HIT),
                    lc->per_call(LibCycles::PRIMARY_MISS), lc->per_call(LibCycles::SHADOW));
      }
    }
    if (packet && o.lib_cycles) {
      std::printf("    library cycles per call (TSC, all rounds): primary with a hit / primary all miss / shadow;\n"
                  "    of the all-miss packets, those whose rays all miss the scene's box\n");
      for (auto &c : cs) {
        if (!c.packet) continue;
        const LibCycles *lc = c.kf ? c.kf->cyc : c.ef->cyc;
        std::printf("      %-19s %8.0f / %6.0f / %8.0f   (%llu / %llu / %llu calls); box miss %.0f (%llu calls)\n",
                    c.name.c_str(), lc->per_call(LibCycles::PRIMARY_HIT),
                    lc->per_call(LibCycles::PRIMARY_MISS), lc->per_call(LibCycles::SHADOW),
                    (unsigned long long)lc->calls[0].load(), (unsigned long long)lc->calls[1].load(),
                    (unsigned long long)lc->calls[2].load(), lc->per_call(LibCycles::BOX_MISS),
                    (unsigned long long)lc->calls[3].load());
        std::printf("RESULT cycles mode=packet scene=%s name=%s primary_hit=%.0f primary_miss=%.0f shadow=%.0f box_miss=%.0f\n",
                    name.c_str(), c.name.c_str(), lc->per_call(LibCycles::PRIMARY_HIT),
                    lc->per_call(LibCycles::PRIMARY_MISS), lc->per_call(LibCycles::SHADOW),
                    lc->per_call(LibCycles::BOX_MISS));
      }
    }
    Diff d = compare(k->img, e->img);
    std::printf("    pixels where kdray differs from embree-high: primary hit %s, shadow %s\n",
                pct(d.primary, npx).c_str(), pct(d.shadow, npx).c_str());
    Spread sk = spread_of(k->mrays), se = spread_of(e->mrays), sr = per_round_ratio(*k, *e, false);
    Spread ck = spread_of(k->cpu_mrays), ce = spread_of(e->cpu_mrays), cr = per_round_ratio(*k, *e, true);
    std::printf("RESULT trace mode=%s scene=%s tris=%zu size=%d threads=%d rounds=%d kdray_mrays=%.3f kdray_min=%.3f kdray_max=%.3f embree_high_mrays=%.3f embree_high_min=%.3f embree_high_max=%.3f ratio=%.4f ratio_min=%.4f ratio_max=%.4f",
                mode, name.c_str(), nt, o.size, o.threads, o.rounds, sk.med, sk.lo, sk.hi, se.med, se.lo,
                se.hi, sr.med, sr.lo, sr.hi);
    if (Contestant *e2 = find("embree-medium", packet))
      std::printf(" embree_medium_mrays=%.3f ratio_medium=%.4f", spread_of(e2->mrays).med,
                  per_round_ratio(*k, *e2, false).med);
    std::printf(" kdray_fps=%.3f embree_high_fps=%.3f kdray_cpu_mrays=%.3f embree_high_cpu_mrays=%.3f cpu_ratio=%.4f",
                spread_of(k->fps).med, spread_of(e->fps).med, ck.med, ce.med, cr.med);
    std::printf(" primary_diff=%zu shadow_diff=%zu pixels=%zu kdray_isa=%s\n", d.primary, d.shadow, npx, kdr_isa_name());
    for (const char *v : {"kdray-mailbox", "kdray-no-axis-path", other_name}) {
      Contestant *c = find(v, packet);
      if (!c) continue;
      Diff dv = compare(c->img, k->img);
      std::printf("RESULT variant mode=%s scene=%s tris=%zu name=%s mrays=%.3f fps=%.3f kdray_mrays=%.3f kdray_fps=%.3f ratio_to_kdray=%.4f primary_diff_to_kdray=%zu\n",
                  mode, name.c_str(), nt, v, spread_of(c->mrays).med, spread_of(c->fps).med, sk.med,
                  spread_of(k->fps).med, per_round_ratio(*c, *k, false).med, dv.primary);
    }
  }
  if (o.single) {
    // The contract says packets and single rays give the same hits: a free check on real rays.
    Diff kd = compare(find("kdray", true)->img, find("kdray", false)->img);
    Diff ed = compare(find("embree-high", true)->img, find("embree-high", false)->img);
    std::printf("  packet vs single within a library: kdray primary %zu, shadow %zu; embree-high primary %zu, shadow %zu\n",
                kd.primary, kd.shadow, ed.primary, ed.shadow);
  }
  if (!o.ppm.empty()) {
    std::string stem = name.substr(0, name.find_last_of('.'));
    for (auto &c : cs) {
      std::string p = o.ppm + "-" + stem + "-" + c.name + (c.packet ? "-packet" : "-single") + ".ppm";
      write_ppm(p, c.img, m, view);
    }
    std::printf("  images written to %s-%s-*.ppm\n", o.ppm.c_str(), stem.c_str());
  }

  if (o.incoherent) run_incoherent(o, m, name, ks, high.scene, dev);

  kdr_scene_destroy(ks_noaa);
  kdr_scene_destroy(ks_other);
  kdr_scene_destroy(ks);
  rtcReleaseScene(high.scene);
  rtcReleaseScene(med.scene);
}

}  // namespace

int main(int argc, char **argv) {
  Options o = parse_args(argc, argv);
  set_ftz_daz();

  bool defaults = o.objs.empty();
  if (defaults) {
    const char *env = std::getenv("KDRAY_SCENES");
    std::string dir = env && *env ? env : "../shared/scenes";
    for (const char *f : {"bunny.obj", "sponza_column.obj"}) o.objs.push_back(dir + "/" + f);
  }

  std::string config = o.build_threads ? "threads=" + std::to_string(o.build_threads) : "";
  if (!o.embree_config.empty()) config += (config.empty() ? "" : ",") + o.embree_config;
  RTCDevice dev = rtcNewDevice(config.empty() ? nullptr : config.c_str());
  if (!dev) die("rtcNewDevice failed (error " + std::to_string((int)rtcGetDeviceError(nullptr)) + ")");
  rtcSetDeviceErrorFunction(dev, embree_error, nullptr);
  EmbreeMemory mem;
  rtcSetDeviceMemoryMonitorFunction(dev, embree_memory_monitor, &mem);

  std::printf("kdray %s (isa %s) vs Embree %d.%d.%d (native ray16 %s, tasking %s)\n",
              kdr_version_string(), kdr_isa_name(),
              (int)rtcGetDeviceProperty(dev, RTC_DEVICE_PROPERTY_VERSION_MAJOR),
              (int)rtcGetDeviceProperty(dev, RTC_DEVICE_PROPERTY_VERSION_MINOR),
              (int)rtcGetDeviceProperty(dev, RTC_DEVICE_PROPERTY_VERSION_PATCH),
              rtcGetDeviceProperty(dev, RTC_DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED) ? "yes" : "no",
              rtcGetDeviceProperty(dev, RTC_DEVICE_PROPERTY_TASKING_SYSTEM) == 1 ? "TBB" : "internal");
  std::printf("FTZ+DAZ %s in every tracing thread; build threads %s; Embree scenes RTC_SCENE_FLAG_NONE\n",
#ifdef HAVE_FTZ_DAZ
              "on",
#else
              "unavailable",
#endif
              o.build_threads ? std::to_string(o.build_threads).c_str() : "all cores");
  if (o.smoke) std::printf("smoke mode: figures are not benchmarks\n");

  {
    // Start both libraries' thread pools (TBB, rayon) on a throwaway scene, so the first timed
    // build is not charged with it.
    Mesh tiny;
    tiny.vertices = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0};
    tiny.indices = {0, 1, 2, 1, 3, 2};
    EmbreeBuild b = embree_build(dev, mem, tiny, RTC_BUILD_QUALITY_HIGH, 1);
    rtcReleaseScene(b.scene);
    if (!o.only_embree_build) {
      Options one = o;
      one.build_rounds = 1;
      std::vector<double> a, bm, bi;
      KdrSceneInfo info;
      kdr_scene_destroy(kdray_build(tiny, one, a, bm, bi, info));
    }
  }

  int ran = 0;
  for (const std::string &path : o.objs) {
    Mesh m;
    std::string err;
    bool missing = false;
    if (!load_obj(path, m, err, missing)) {
      if (defaults && missing) {
        std::printf("\nskipped: %s not found (set KDRAY_SCENES to the scenes folder)\n", path.c_str());
        continue;
      }
      die(err);
    }
    run_scene(o, m, dev, mem);
    ++ran;
  }
  rtcReleaseDevice(dev);
  if (!ran) std::printf("\nno scene found: nothing measured\n");
  return 0;
}
