// kdray sample renderer: the paper's measurement workload (Shevtsov et al. 2007). A pinhole
// camera framing the scene, one point light, Lambert shading with hard shadows; primary rays in
// 4x4 tiles, one shadow ray per lit-facing hit, optionally K ambient-occlusion rays per hit.
// With --pt, a path tracer instead: diffuse bounces, next-event rays toward the light, frames
// accumulating (the incoherent case).
//
// Uses only include/kdray.h, the kdray library and the C++ standard library:
//   c++ -O3 -march=native -std=c++17 examples/render.cpp -Iinclude target/release/libkdray.a -lpthread -ldl -lm
//   c++ -O3 -march=native -std=c++17 examples/render.cpp -Iinclude -Ltarget/release -lkdray
//       -Wl,-rpath,$PWD/target/release -lpthread -ldl -lm
// Run `render --help` for the options.

#include "kdray.h"
#include "png.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#if defined(__x86_64__) || defined(_M_X64) || defined(__i386__) || defined(_M_IX86)
#include <xmmintrin.h>
#define KDR_RENDER_X86 1
#endif

namespace {

constexpr float kPi = 3.14159265358979f;

// ---------------------------------------------------------------------------------------------
// Small vector maths

struct V3 {
    float x, y, z;
};
inline V3 operator+(V3 a, V3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline V3 operator-(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline V3 operator*(V3 a, float s) { return {a.x * s, a.y * s, a.z * s}; }
inline float dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline V3 cross(V3 a, V3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
inline float length(V3 a) { return std::sqrt(dot(a, a)); }
inline V3 normalize(V3 a) { return a * (1.0f / length(a)); }

struct Bounds {
    V3 lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
    void add(V3 p) {
        lo = {std::min(lo.x, p.x), std::min(lo.y, p.y), std::min(lo.z, p.z)};
        hi = {std::max(hi.x, p.x), std::max(hi.y, p.y), std::max(hi.z, p.z)};
    }
    bool empty() const { return !(lo.x <= hi.x && lo.y <= hi.y && lo.z <= hi.z); }
};

// ---------------------------------------------------------------------------------------------
// Command line

enum class Mode { Packet, Single, Stream };

struct Options {
    std::string obj;
    int size = 1024;
    int frames = 3;
    int threads = 0;
    Mode mode = Mode::Packet;
    bool mailbox = false;
    bool axis_aligned_path = true;
    KdrIntersector intersector = KDR_INTERSECTOR_TRIACCEL_PLUECKER;
    int ao = 0;
    bool pt = false;  // path tracing
    int bounces = 2;
    int spp = 1;
    bool nee = true;
    int instances = 0;  // 0: the model itself; N: N instances of it on a grid
    bool animate = false;  // the knot moves every frame: vertices updated, the scene rebuilt
    KdrBuildQuality animate_build = KDR_BUILD_QUALITY_REFIT;
    uint32_t structures = KDR_STRUCTURE_KD_TREE | KDR_STRUCTURE_WIDE_BVH;
    std::string out = "render.png";
};

const char *kUsage =
    "usage: render [--obj FILE] [--size N] [--frames N] [--threads N] [--mode packet|single|stream]\n"
    "              [--mailbox] [--no-aa] [--intersector triaccel|watertight|moller|projection]\n"
    "              [--ao K] [--pt [--bounces N] [--spp N] [--no-nee]] [--instances N]\n"
    "              [--animate [refit|fast|high]] [--structures both|kd|wide] [--out FILE.png]\n"
    "  --obj FILE     Wavefront OBJ model (default: built-in procedural room, ~100k triangles)\n"
    "  --size N       image is N x N pixels (default 1024)\n"
    "  --frames N     frames to render and time (default 3)\n"
    "  --threads N    render threads (default: all cores)\n"
    "  --mode M       packet: kdr_intersect16/kdr_occluded16 on 4x4 tiles (default);\n"
    "                 single: kdr_intersect1/kdr_occluded1; stream: kdr_*_stream; same rays, same image\n"
    "  --mailbox      trace with KDR_TRACE_MAILBOX (inverse mailboxing, off by default)\n"
    "  --no-aa        build without the axis-aligned triangle path (axis_aligned_path = 0)\n"
    "  --intersector  ray/triangle test the scene is built for (default triaccel)\n"
    "  --ao K         K ambient-occlusion rays per hit, through kdr_occluded_stream (default 0)\n"
    "  --pt           path tracing: Lambert surfaces, a sky of the background's hue and the\n"
    "                 point light; every ray, primary, bounce and next-event, through the --mode\n"
    "                 calls, one wave per bounce (default mode with --pt: single); the frames\n"
    "                 accumulate into one image\n"
    "  --bounces N    with --pt: cosine-weighted diffuse bounces after the primary hit (default 2)\n"
    "  --spp N        with --pt: paths per pixel per frame (default 1)\n"
    "  --no-nee       with --pt: no next-event rays toward the light (the sky lights alone)\n"
    "  --instances N  trace N instances of the model on a grid (kdr_scene_add_instance, each\n"
    "                 turned about the vertical) instead of the model, and print the memory they\n"
    "                 take against N copies of its mesh\n"
    "  --animate B    the built-in scene's knot writhes: before each frame its vertices move\n"
    "                 (kdr_scene_update_vertices) and the scene is built again with build B:\n"
    "                 refit (KDR_BUILD_QUALITY_REFIT, the default), fast or high; prints the\n"
    "                 build and trace time of every frame\n"
    "  --structures S both (default), kd or wide: the structures the scene is built with\n"
    "  --out FILE     PNG to write (default render.png)\n";

[[noreturn]] void fail(const std::string &message, int code = 2) {
    std::fprintf(stderr, "render: error: %s\n", message.c_str());
    std::exit(code);
}

int parse_int(const std::string &flag, const char *text, int lo, int hi) {
    char *end = nullptr;
    errno = 0;
    long v = std::strtol(text, &end, 10);
    if (end == text || *end != '\0' || errno != 0 || v < lo || v > hi)
        fail(flag + " expects an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got '" +
             text + "'");
    return int(v);
}

Options parse_args(int argc, char **argv) {
    Options o;
    bool mode_set = false, bounces_set = false, spp_set = false, nee_set = false;
    for (int i = 1; i < argc; i++) {
        std::string a = argv[i];
        auto value = [&]() -> const char * {
            if (i + 1 >= argc) fail(a + " needs a value");
            return argv[++i];
        };
        if (a == "--help" || a == "-h") {
            std::fputs(kUsage, stdout);
            std::exit(0);
        } else if (a == "--obj") {
            o.obj = value();
        } else if (a == "--size") {
            o.size = parse_int(a, value(), 1, 16384);
        } else if (a == "--frames") {
            o.frames = parse_int(a, value(), 1, 1000000);
        } else if (a == "--threads") {
            o.threads = parse_int(a, value(), 1, 4096);
        } else if (a == "--ao") {
            o.ao = parse_int(a, value(), 0, 4096);
        } else if (a == "--pt") {
            o.pt = true;
        } else if (a == "--bounces") {
            o.bounces = parse_int(a, value(), 0, 64);
            bounces_set = true;
        } else if (a == "--spp") {
            o.spp = parse_int(a, value(), 1, 4096);
            spp_set = true;
        } else if (a == "--no-nee") {
            o.nee = false;
            nee_set = true;
        } else if (a == "--instances") {
            o.instances = parse_int(a, value(), 1, 1000000);
        } else if (a == "--animate") {
            o.animate = true;
            if (i + 1 < argc && argv[i + 1][0] != '-') {
                std::string b = argv[++i];
                if (b == "refit") o.animate_build = KDR_BUILD_QUALITY_REFIT;
                else if (b == "fast") o.animate_build = KDR_BUILD_QUALITY_FAST;
                else if (b == "high") o.animate_build = KDR_BUILD_QUALITY_HIGH;
                else fail("--animate expects refit, fast or high, got '" + b + "'");
            }
        } else if (a == "--structures") {
            std::string m = value();
            if (m == "both") o.structures = KDR_STRUCTURE_KD_TREE | KDR_STRUCTURE_WIDE_BVH;
            else if (m == "kd") o.structures = KDR_STRUCTURE_KD_TREE;
            else if (m == "wide") o.structures = KDR_STRUCTURE_WIDE_BVH;
            else fail("--structures expects both, kd or wide, got '" + m + "'");
        } else if (a == "--out") {
            o.out = value();
        } else if (a == "--mailbox") {
            o.mailbox = true;
        } else if (a == "--no-mailbox") {  // the default; accepted as before
            o.mailbox = false;
        } else if (a == "--no-aa") {
            o.axis_aligned_path = false;
        } else if (a == "--mode") {
            std::string m = value();
            if (m == "packet") o.mode = Mode::Packet;
            else if (m == "single") o.mode = Mode::Single;
            else if (m == "stream") o.mode = Mode::Stream;
            else fail("--mode expects packet, single or stream, got '" + m + "'");
            mode_set = true;
        } else if (a == "--intersector") {
            std::string m = value();
            if (m == "triaccel") o.intersector = KDR_INTERSECTOR_TRIACCEL_PLUECKER;
            else if (m == "watertight") o.intersector = KDR_INTERSECTOR_WATERTIGHT;
            else if (m == "moller") o.intersector = KDR_INTERSECTOR_MOLLER_TRUMBORE;
            else if (m == "projection") o.intersector = KDR_INTERSECTOR_TRIACCEL_PROJECTION;
            else fail("--intersector expects triaccel, watertight, moller or projection, got '" + m + "'");
        } else {
            fail("unknown argument '" + a + "' (try --help)");
        }
    }
    if (o.threads == 0) o.threads = int(std::max(1u, std::thread::hardware_concurrency()));
    if (o.pt && o.ao > 0) fail("--ao does not apply to --pt (its bounces are the ambient light)");
    if (!o.pt && (bounces_set || spp_set || nee_set)) fail("--bounces, --spp and --no-nee apply to --pt only");
    if (o.pt && !mode_set) o.mode = Mode::Single;  // a path tracer's rays: one at a time
    if (o.animate && !o.obj.empty()) fail("--animate moves the built-in scene's knot; it does not apply to --obj");
    return o;
}

const char *mode_name(Mode m) { return m == Mode::Packet ? "packet" : m == Mode::Single ? "single" : "stream"; }

const char *intersector_name(KdrIntersector i) {
    switch (i) {
    case KDR_INTERSECTOR_TRIACCEL_PLUECKER: return "triaccel";
    case KDR_INTERSECTOR_WATERTIGHT: return "watertight";
    case KDR_INTERSECTOR_MOLLER_TRUMBORE: return "moller";
    case KDR_INTERSECTOR_TRIACCEL_PROJECTION: return "projection";
    }
    return "?";
}

// ---------------------------------------------------------------------------------------------
// Scenes

struct MeshData {
    std::vector<float> vertices;  // xyz
    std::vector<uint32_t> indices;
    void quad(uint32_t a, uint32_t b, uint32_t c, uint32_t d) { indices.insert(indices.end(), {a, b, c, a, c, d}); }
    uint32_t vertex(V3 p) {
        vertices.insert(vertices.end(), {p.x, p.y, p.z});
        return uint32_t(vertices.size() / 3 - 1);
    }
};

// An n x n grid of quads spanning corner + s*du + t*dv, s, t in [0, 1]: axis-aligned triangles
// when du and dv are, which is what the paper's special case is for.
MeshData grid(V3 corner, V3 du, V3 dv, int n) {
    MeshData m;
    for (int j = 0; j <= n; j++)
        for (int i = 0; i <= n; i++) m.vertex(corner + du * (float(i) / float(n)) + dv * (float(j) / float(n)));
    for (int j = 0; j < n; j++)
        for (int i = 0; i < n; i++) {
            uint32_t a = uint32_t(j * (n + 1) + i);
            m.quad(a, a + 1, a + uint32_t(n + 1) + 1, a + uint32_t(n + 1));
        }
    return m;
}

// A (2, 3) torus knot swept by a circle: a smooth, finely tessellated closed tube.
MeshData torus_knot(V3 center, float scale, float tube, int along, int around) {
    auto curve = [&](float s) {
        float phi = 2.0f * kPi * s;
        float r = std::cos(3.0f * phi) + 2.0f;
        return V3{r * std::cos(2.0f * phi), r * std::sin(2.0f * phi), -std::sin(3.0f * phi)};
    };
    MeshData m;
    for (int i = 0; i < along; i++) {
        float s = float(i) / float(along), ds = 0.5f / float(along);
        V3 c = curve(s);
        V3 t = normalize(curve(s + ds) - curve(s - ds));
        // The knot never runs radially, so the radial direction gives a well-defined frame.
        V3 n = normalize(cross(t, normalize(c)));
        V3 b = cross(n, t);
        for (int k = 0; k < around; k++) {
            float th = 2.0f * kPi * float(k) / float(around);
            V3 p = c * scale + (n * std::cos(th) + b * std::sin(th)) * tube;
            m.vertex(center + p);
        }
    }
    for (int i = 0; i < along; i++)
        for (int k = 0; k < around; k++) {
            auto id = [&](int a, int b) { return uint32_t((a % along) * around + (b % around)); };
            m.quad(id(i, k), id(i + 1, k), id(i + 1, k + 1), id(i, k + 1));
        }
    return m;
}

struct SceneSetup {
    std::string name;
    Bounds bounds;
    std::vector<V3> albedo;  // by geom_id
    uint32_t meshes = 0;
    MeshData knot;  // the built-in scene's knot, as built (what --animate moves)
    uint32_t knot_id = 0;
};

void check(KdrStatus s, const std::string &what, int code = 2) {
    if (s != KDR_OK) fail(what + ": " + kdr_last_error_message(), code);
}

void add_mesh(KdrScene *scene, SceneSetup &setup, const MeshData &m, V3 albedo) {
    uint32_t id = 0;
    check(kdr_scene_add_triangles(scene, m.vertices.data(), m.vertices.size() / 3, 12, m.indices.data(),
                                  m.indices.size() / 3, &id),
          "built-in scene", 1);
    for (size_t i = 0; i < m.vertices.size(); i += 3) setup.bounds.add({m.vertices[i], m.vertices[i + 1], m.vertices[i + 2]});
    if (setup.albedo.size() <= id) setup.albedo.resize(id + 1, {0.8f, 0.8f, 0.8f});
    setup.albedo[id] = albedo;
    setup.meshes++;
}

// A corner of a room (floor, back and left wall: axis-aligned, as in the paper's indoor
// scenes) with a torus knot in it; open on two sides so that some rays miss.
SceneSetup builtin_scene(KdrScene *scene) {
    SceneSetup s;
    s.name = "built-in room (3 walls + torus knot)";
    const int w = 24;
    add_mesh(scene, s, grid({-2, 0, -2}, {4, 0, 0}, {0, 0, 4}, w), {0.75f, 0.72f, 0.66f});    // floor
    add_mesh(scene, s, grid({-2, 0, -2}, {0, 2.5f, 0}, {4, 0, 0}, w), {0.55f, 0.65f, 0.80f}); // back
    add_mesh(scene, s, grid({-2, 0, -2}, {0, 0, 4}, {0, 2.5f, 0}, w), {0.80f, 0.45f, 0.40f}); // left
    s.knot = torus_knot({0, 1.15f, -0.3f}, 0.3f, 0.13f, 480, 100);
    s.knot_id = s.meshes;
    add_mesh(scene, s, s.knot, {0.90f, 0.75f, 0.35f});
    return s;
}

// --animate: the knot at time t, writhing about its centre by up to about a tube's width (every
// vertex moved, the triangles kept, so that a refit applies).
std::vector<float> writhe(const MeshData &knot, float t) {
    std::vector<float> v = knot.vertices;
    const V3 c{0, 1.15f, -0.3f};
    for (size_t i = 0; i + 2 < v.size(); i += 3) {
        V3 p = V3{v[i], v[i + 1], v[i + 2]} - c;
        float a = 0.35f * std::sin(2.0f * t + 3.0f * p.y), co = std::cos(a), si = std::sin(a);
        float s = 1.0f + 0.12f * std::sin(3.0f * t + 5.0f * p.x);
        v[i] = c.x + s * (co * p.x + si * p.z);
        v[i + 1] = c.y + s * p.y;
        v[i + 2] = c.z + s * (-si * p.x + co * p.z);
    }
    return v;
}

// Bounds from the file's own `v` lines: the library loads the model, but the camera needs its
// extent and the C API does not report one. Non-finite coordinates are skipped.
Bounds obj_bounds(const std::string &path) {
    Bounds b;
    std::ifstream in(path);
    std::string line;
    while (std::getline(in, line)) {
        if (line.size() < 2 || line[0] != 'v' || (line[1] != ' ' && line[1] != '\t')) continue;
        float x, y, z;
        if (std::sscanf(line.c_str() + 1, "%f %f %f", &x, &y, &z) == 3 && std::isfinite(x) && std::isfinite(y) &&
            std::isfinite(z))
            b.add({x, y, z});
    }
    return b;
}

SceneSetup obj_scene(KdrScene *scene, const std::string &path) {
    SceneSetup s;
    uint32_t id = 0;
    check(kdr_scene_add_obj(scene, path.c_str(), &id), "cannot load model " + path);
    size_t slash = path.find_last_of('/');
    s.name = slash == std::string::npos ? path : path.substr(slash + 1);
    s.bounds = obj_bounds(path);
    s.albedo.assign(id + 1, {0.80f, 0.78f, 0.74f});
    s.meshes = 1;
    return s;
}

// ---------------------------------------------------------------------------------------------
// Rendering

struct Camera {
    V3 eye, forward, right, up;
    float tan_half_fov;
};

struct Frame {
    KdrScene *scene;
    const Options *opt;
    const SceneSetup *setup;
    Camera cam;
    V3 light;
    float scene_radius;
    float ao_distance;
    uint32_t flags;
    std::vector<uint8_t> *rgb;
    // --pt
    int frame = 0;                    // the frame being traced (seeds the paths)
    float light_power = 0;            // point light: radiance albedo * cos * light_power / d^2
    V3 sky;                           // radiance of the sky (half the background colour's, linear)
    std::vector<float> *accum;        // per pixel: sum of the path radiances of all frames so far
    std::vector<uint8_t> *background; // per pixel: 1 where the primary ray misses
};

struct Counters {
    uint64_t shadow_rays = 0, ao_rays = 0, hit_pixels = 0, bounce_rays = 0;
};

const uint8_t kBackground[3] = {97, 135, 174};  // sRGB, written as is where a ray misses
const float kAmbient = 0.12f;
const float kAmbientWithAo = 0.3f;  // AO darkens creases, so the ambient term can be stronger
const int kBlock = 16;  // pixels per side of a job handed to a thread: 16 4x4 tiles

std::atomic<bool> g_trace_failed{false};
std::mutex g_error_mutex;
std::string g_trace_error;

void trace_check(KdrStatus s, const char *call) {
    if (s != KDR_OK && !g_trace_failed.exchange(true)) {
        std::lock_guard<std::mutex> lock(g_error_mutex);
        g_trace_error = std::string(call) + ": " + kdr_last_error_message();
    }
}

// Linear to 8-bit sRGB through a table: three pow() calls per pixel would be a visible share of
// a frame once the kernels are fast. 4096 steps keep the error under one output level.
uint8_t to_srgb8(float c) {
    static const std::vector<uint8_t> table = [] {
        std::vector<uint8_t> t(4097);
        for (size_t i = 0; i < t.size(); i++) {
            float x = float(i) / 4096.0f;
            float s = x <= 0.0031308f ? 12.92f * x : 1.055f * std::pow(x, 1.0f / 2.4f) - 0.055f;
            t[i] = uint8_t(std::lround(s * 255.0f));
        }
        return t;
    }();
    c = c > 0.0f ? std::min(c, 1.0f) : 0.0f;  // NaN goes to 0 too
    return table[size_t(c * 4096.0f + 0.5f)];
}

// splitmix64: a deterministic stream per pixel, so every frame, thread count and mode gives the
// same AO rays.
struct Rng {
    uint64_t state;
    explicit Rng(uint64_t seed) : state(seed) {}
    uint64_t next() {
        uint64_t z = (state += 0x9E3779B97F4A7C15ull);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        return z ^ (z >> 31);
    }
    float uniform() { return float(next() >> 40) * (1.0f / 16777216.0f); }
};

// Traces the primary rays of `rays` (16 per 4x4 tile; `active` marks pixels inside the image)
// through the entry point of the chosen mode.
void trace_primary(const Frame &f, const std::vector<KdrRay> &rays, const std::vector<int32_t> &active,
                   std::vector<KdrHit> &hits, std::vector<KdrRay> &scratch_rays, std::vector<KdrHit> &scratch_hits) {
    const size_t n = rays.size();
    switch (f.opt->mode) {
    case Mode::Packet: {
        KdrRayPacket16 p;
        KdrHitPacket16 h;
        for (size_t base = 0; base < n; base += 16) {
            for (int i = 0; i < 16; i++) {
                const KdrRay &r = rays[base + size_t(i)];
                p.org_x[i] = r.org[0], p.org_y[i] = r.org[1], p.org_z[i] = r.org[2];
                p.dir_x[i] = r.dir[0], p.dir_y[i] = r.dir[1], p.dir_z[i] = r.dir[2];
                p.tnear[i] = r.tnear, p.tfar[i] = r.tfar;
            }
            trace_check(kdr_intersect16(f.scene, &active[base], &p, &h, f.flags), "kdr_intersect16");
            for (int i = 0; i < 16; i++) {
                if (!active[base + size_t(i)]) continue;
                KdrHit &o = hits[base + size_t(i)];
                o.t = h.t[i], o.u = h.u[i], o.v = h.v[i];
                o.ng[0] = h.ng_x[i], o.ng[1] = h.ng_y[i], o.ng[2] = h.ng_z[i];
                o.prim_id = h.prim_id[i], o.geom_id = h.geom_id[i];
            }
        }
        break;
    }
    case Mode::Single:
        for (size_t i = 0; i < n; i++)
            if (active[i]) trace_check(kdr_intersect1(f.scene, &rays[i], &hits[i], f.flags), "kdr_intersect1");
        break;
    case Mode::Stream: {
        scratch_rays.clear();
        for (size_t i = 0; i < n; i++)
            if (active[i]) scratch_rays.push_back(rays[i]);
        scratch_hits.resize(scratch_rays.size());
        trace_check(kdr_intersect_stream(f.scene, scratch_rays.data(), scratch_hits.data(), scratch_rays.size(), f.flags),
                    "kdr_intersect_stream");
        size_t k = 0;
        for (size_t i = 0; i < n; i++)
            if (active[i]) hits[i] = scratch_hits[k++];
        break;
    }
    }
}

// Occlusion for the rays with want[i] != 0; occluded[i] is written for those only.
void trace_shadow(const Frame &f, const std::vector<KdrRay> &rays, const std::vector<int32_t> &want,
                  std::vector<int32_t> &occluded, std::vector<KdrRay> &scratch_rays, std::vector<int32_t> &scratch_occ) {
    const size_t n = rays.size();
    switch (f.opt->mode) {
    case Mode::Packet: {
        KdrRayPacket16 p;
        for (size_t base = 0; base < n; base += 16) {
            bool any = false;
            for (int i = 0; i < 16; i++) {
                const KdrRay &r = rays[base + size_t(i)];
                p.org_x[i] = r.org[0], p.org_y[i] = r.org[1], p.org_z[i] = r.org[2];
                p.dir_x[i] = r.dir[0], p.dir_y[i] = r.dir[1], p.dir_z[i] = r.dir[2];
                p.tnear[i] = r.tnear, p.tfar[i] = r.tfar;
                any = any || want[base + size_t(i)];
            }
            if (any)
                trace_check(kdr_occluded16(f.scene, &want[base], &p, &occluded[base], f.flags), "kdr_occluded16");
        }
        break;
    }
    case Mode::Single:
        for (size_t i = 0; i < n; i++)
            if (want[i]) trace_check(kdr_occluded1(f.scene, &rays[i], &occluded[i], f.flags), "kdr_occluded1");
        break;
    case Mode::Stream: {
        scratch_rays.clear();
        for (size_t i = 0; i < n; i++)
            if (want[i]) scratch_rays.push_back(rays[i]);
        scratch_occ.resize(scratch_rays.size());
        trace_check(kdr_occluded_stream(f.scene, scratch_rays.data(), scratch_occ.data(), scratch_rays.size(), f.flags),
                    "kdr_occluded_stream");
        size_t k = 0;
        for (size_t i = 0; i < n; i++)
            if (want[i]) occluded[i] = scratch_occ[k++];
        break;
    }
    }
}

// An orthonormal basis around unit n (Duff et al. 2017, branch-free up to the sign).
void basis(V3 n, V3 &t, V3 &b) {
    float sign = std::copysign(1.0f, n.z);
    float a = -1.0f / (sign + n.z);
    float c = n.x * n.y * a;
    t = {1.0f + sign * n.x * n.x * a, sign * c, -sign * n.x};
    b = {c, sign + n.y * n.y * a, -n.y};
}

void render_thread(const Frame &f, std::atomic<int> &next_block, Counters &total, std::mutex &total_mutex) {
#ifdef KDR_RENDER_X86
    // Flush-to-zero and denormals-are-zero: denormal arithmetic is very slow on x86 and tracing
    // never needs it. MXCSR is per thread, so every render thread sets it.
    _mm_setcsr(_mm_getcsr() | 0x8040);
#endif
    const int n = f.opt->size;
    const int blocks_x = (n + kBlock - 1) / kBlock, blocks = blocks_x * blocks_x;
    const size_t slots = size_t(kBlock) * kBlock;
    std::vector<KdrRay> rays(slots), shadow(slots), ao_rays, scratch_rays;
    std::vector<KdrHit> hits(slots), scratch_hits;
    std::vector<int32_t> active(slots), want(slots), occluded(slots), ao_occ, scratch_occ;
    std::vector<int> px(slots), py(slots);
    std::vector<V3> normal(slots), point(slots);
    Counters c;
    for (int block; (block = next_block.fetch_add(1)) < blocks;) {
        const int bx = (block % blocks_x) * kBlock, by = (block / blocks_x) * kBlock;
        // Slots run tile after tile (4x4 pixels each), so that 16 consecutive slots are a packet
        // and neighbours in the stream are coherent.
        size_t s = 0;
        for (int ty = 0; ty < kBlock; ty += 4)
            for (int tx = 0; tx < kBlock; tx += 4)
                for (int j = 0; j < 4; j++)
                    for (int i = 0; i < 4; i++, s++) {
                        int x = bx + tx + i, y = by + ty + j;
                        px[s] = x, py[s] = y;
                        active[s] = x < n && y < n;
                        float sx = (2.0f * (float(x) + 0.5f) / float(n) - 1.0f) * f.cam.tan_half_fov;
                        float sy = (1.0f - 2.0f * (float(y) + 0.5f) / float(n)) * f.cam.tan_half_fov;
                        V3 d = normalize(f.cam.forward + f.cam.right * sx + f.cam.up * sy);
                        rays[s] = {{f.cam.eye.x, f.cam.eye.y, f.cam.eye.z}, 0.0f, {d.x, d.y, d.z}, INFINITY};
                        hits[s].geom_id = KDR_INVALID_ID;
                    }
        trace_primary(f, rays, active, hits, scratch_rays, scratch_hits);

        // Shadow rays from each hit towards the light, for surfaces that face it.
        for (size_t k = 0; k < slots; k++) {
            want[k] = 0;
            occluded[k] = 0;
            if (!active[k] || hits[k].geom_id == KDR_INVALID_ID) continue;
            c.hit_pixels++;
            const KdrRay &r = rays[k];
            V3 dir = {r.dir[0], r.dir[1], r.dir[2]};
            V3 p = V3{r.org[0], r.org[1], r.org[2]} + dir * hits[k].t;
            V3 ng = normalize({hits[k].ng[0], hits[k].ng[1], hits[k].ng[2]});
            if (dot(ng, dir) > 0.0f) ng = ng * -1.0f;  // two-sided: face the viewer
            // Float spacing grows with the coordinates' magnitude, so a fixed epsilon is too small
            // far from the origin and too large near it: the library moves the origin by a few
            // hundred ulps of the point's magnitude along the normal instead.
            const float hit_p[3] = {p.x, p.y, p.z}, hit_n[3] = {ng.x, ng.y, ng.z};
            float o[3];
            trace_check(kdr_offset_ray_origin(hit_p, hit_n, o), "kdr_offset_ray_origin");
            p = {o[0], o[1], o[2]};
            point[k] = p;
            normal[k] = ng;
            V3 to_light = f.light - p;
            if (dot(ng, to_light) <= 0.0f) continue;
            // Unnormalised direction: t = 1 is the light itself.
            shadow[k] = {{p.x, p.y, p.z}, 0.0f, {to_light.x, to_light.y, to_light.z}, 1.0f};
            want[k] = 1;
            c.shadow_rays++;
        }
        trace_shadow(f, shadow, want, occluded, scratch_rays, scratch_occ);

        // Ambient occlusion: incoherent rays, always through the stream call.
        const int K = f.opt->ao;
        if (K > 0) {
            ao_rays.clear();
            for (size_t k = 0; k < slots; k++) {
                if (!active[k] || hits[k].geom_id == KDR_INVALID_ID) continue;
                Rng rng((uint64_t(uint32_t(py[k])) << 32 | uint32_t(px[k])) * 0x2545F4914F6CDD1Dull + 1);
                V3 t, b;
                basis(normal[k], t, b);
                for (int a = 0; a < K; a++) {
                    // Cosine-distributed: uniform on the disc, projected up onto the hemisphere.
                    float r1 = rng.uniform(), r2 = rng.uniform();
                    float phi = 2.0f * kPi * r1, r = std::sqrt(r2);
                    V3 d = t * (r * std::cos(phi)) + b * (r * std::sin(phi)) + normal[k] * std::sqrt(std::max(0.0f, 1.0f - r2));
                    ao_rays.push_back({{point[k].x, point[k].y, point[k].z}, 0.0f, {d.x, d.y, d.z}, f.ao_distance});
                }
            }
            ao_occ.resize(ao_rays.size());
            if (!ao_rays.empty())
                trace_check(kdr_occluded_stream(f.scene, ao_rays.data(), ao_occ.data(), ao_rays.size(), f.flags),
                            "kdr_occluded_stream");
            c.ao_rays += ao_rays.size();
        }

        // Shade.
        size_t ao_index = 0;
        for (size_t k = 0; k < slots; k++) {
            if (!active[k]) continue;
            uint8_t *o = f.rgb->data() + (size_t(py[k]) * size_t(n) + size_t(px[k])) * 3;
            if (hits[k].geom_id == KDR_INVALID_ID) {
                std::memcpy(o, kBackground, 3);
            } else {
                const std::vector<V3> &alb = f.setup->albedo;
                V3 albedo = hits[k].geom_id < alb.size() ? alb[hits[k].geom_id] : V3{0.8f, 0.8f, 0.8f};
                float ambient = kAmbient;
                if (K > 0) {
                    int open = 0;
                    for (int a = 0; a < K; a++) open += ao_occ[ao_index++] == 0;
                    ambient = kAmbientWithAo * float(open) / float(K);
                }
                float diffuse = 0.0f;
                if (want[k] && !occluded[k]) {
                    V3 l = normalize(f.light - point[k]);
                    diffuse = (1.0f - kAmbient) * dot(normal[k], l);
                }
                V3 col = albedo * (ambient + diffuse);
                o[0] = to_srgb8(col.x), o[1] = to_srgb8(col.y), o[2] = to_srgb8(col.z);
            }
        }
    }
    std::lock_guard<std::mutex> lock(total_mutex);
    total.shadow_rays += c.shadow_rays;
    total.ao_rays += c.ao_rays;
    total.hit_pixels += c.hit_pixels;
}

// --pt: one frame of a path tracer over the blocks a thread takes. Each path starts with the
// pixel-centre primary ray (the same rays as the other modes) and makes `bounces` cosine-weighted
// diffuse bounces; at every hit, a next-event ray toward the point light (unless --no-nee), and a
// ray that leaves the scene picks up the sky. The paths of a block (kBlock x kBlock pixels times
// spp, sample after sample, each sample's pixels in 4x4 tiles) advance together one wave per
// bounce, and each wave goes through the --mode entry point: single-ray calls, packets of 16
// (coherent only at the first wave) or one stream call. Every path has its own random stream
// seeded by pixel, frame and sample, and the radiances are summed in sample order, so the image
// is the same for every mode and thread count.
void path_thread(const Frame &f, std::atomic<int> &next_block, Counters &total, std::mutex &total_mutex) {
#ifdef KDR_RENDER_X86
    _mm_setcsr(_mm_getcsr() | 0x8040);  // FTZ and DAZ, as in render_thread
#endif
    const int n = f.opt->size, spp = f.opt->spp;
    const int blocks_x = (n + kBlock - 1) / kBlock, blocks = blocks_x * blocks_x;
    const size_t per_sample = size_t(kBlock) * kBlock, slots = per_sample * size_t(spp);
    std::vector<KdrRay> rays(slots), shadow(slots), scratch_rays;
    std::vector<KdrHit> hits(slots), scratch_hits;
    std::vector<int32_t> active(slots), want(slots), occluded(slots), scratch_occ;
    std::vector<int> px(slots), py(slots);
    std::vector<V3> normal(slots), point(slots), albedo(slots), throughput(slots), radiance(slots);
    std::vector<uint8_t> primary_miss(slots);
    std::vector<Rng> rng(slots, Rng(0));
    const std::vector<V3> &alb = f.setup->albedo;
    Counters c;
    for (int block; (block = next_block.fetch_add(1)) < blocks;) {
        const int bx = (block % blocks_x) * kBlock, by = (block / blocks_x) * kBlock;
        size_t s = 0;
        for (int sample = 0; sample < spp; sample++)
            for (int ty = 0; ty < kBlock; ty += 4)
                for (int tx = 0; tx < kBlock; tx += 4)
                    for (int j = 0; j < 4; j++)
                        for (int i = 0; i < 4; i++, s++) {
                            int x = bx + tx + i, y = by + ty + j;
                            px[s] = x, py[s] = y;
                            active[s] = x < n && y < n;
                            float sx = (2.0f * (float(x) + 0.5f) / float(n) - 1.0f) * f.cam.tan_half_fov;
                            float sy = (1.0f - 2.0f * (float(y) + 0.5f) / float(n)) * f.cam.tan_half_fov;
                            V3 d = normalize(f.cam.forward + f.cam.right * sx + f.cam.up * sy);
                            rays[s] = {{f.cam.eye.x, f.cam.eye.y, f.cam.eye.z}, 0.0f, {d.x, d.y, d.z}, INFINITY};
                            hits[s].geom_id = KDR_INVALID_ID;
                            uint64_t pixel = uint64_t(uint32_t(y)) << 32 | uint32_t(x);
                            uint64_t path = uint64_t(f.frame) * uint64_t(spp) + uint64_t(sample);
                            rng[s] = Rng(pixel * 0x2545F4914F6CDD1Dull ^ (path + 1) * 0x9E3779B97F4A7C15ull);
                            throughput[s] = {1, 1, 1};
                            radiance[s] = {0, 0, 0};
                            primary_miss[s] = 0;
                        }
        for (int depth = 0; depth <= f.opt->bounces; depth++) {
            uint64_t live = 0;
            for (size_t k = 0; k < slots; k++) live += active[k] != 0;
            if (live == 0) break;
            if (depth > 0) c.bounce_rays += live;
            trace_primary(f, rays, active, hits, scratch_rays, scratch_hits);

            for (size_t k = 0; k < slots; k++) {
                want[k] = 0;
                occluded[k] = 0;
                if (!active[k]) continue;
                if (hits[k].geom_id == KDR_INVALID_ID) {
                    if (depth == 0) primary_miss[k] = 1;
                    else radiance[k] = radiance[k] + V3{throughput[k].x * f.sky.x, throughput[k].y * f.sky.y,
                                                        throughput[k].z * f.sky.z};
                    active[k] = 0;
                    continue;
                }
                if (depth == 0 && k < per_sample) c.hit_pixels++;
                const KdrRay &r = rays[k];
                V3 dir = {r.dir[0], r.dir[1], r.dir[2]};
                V3 p = V3{r.org[0], r.org[1], r.org[2]} + dir * hits[k].t;
                V3 ng = normalize({hits[k].ng[0], hits[k].ng[1], hits[k].ng[2]});
                if (dot(ng, dir) > 0.0f) ng = ng * -1.0f;  // two-sided: face the incoming ray
                const float hit_p[3] = {p.x, p.y, p.z}, hit_n[3] = {ng.x, ng.y, ng.z};
                float o[3];
                trace_check(kdr_offset_ray_origin(hit_p, hit_n, o), "kdr_offset_ray_origin");
                point[k] = {o[0], o[1], o[2]};
                normal[k] = ng;
                albedo[k] = hits[k].geom_id < alb.size() ? alb[hits[k].geom_id] : V3{0.8f, 0.8f, 0.8f};
                V3 to_light = f.light - point[k];
                if (!f.opt->nee || dot(ng, to_light) <= 0.0f) continue;
                shadow[k] = {{o[0], o[1], o[2]}, 0.0f, {to_light.x, to_light.y, to_light.z}, 1.0f};
                want[k] = 1;
                c.shadow_rays++;
            }
            trace_shadow(f, shadow, want, occluded, scratch_rays, scratch_occ);

            for (size_t k = 0; k < slots; k++) {
                if (!active[k]) continue;
                V3 a = albedo[k], &tp = throughput[k];
                if (want[k] && !occluded[k]) {
                    V3 l = f.light - point[k];
                    float d2 = dot(l, l);
                    float e = f.light_power * dot(normal[k], l) / (d2 * std::sqrt(d2));
                    radiance[k] = radiance[k] + V3{tp.x * a.x * e, tp.y * a.y * e, tp.z * a.z * e};
                }
                if (depth == f.opt->bounces) {
                    active[k] = 0;
                    continue;
                }
                // Cosine-weighted bounce: the Lambert BRDF's cosine over the pdf leaves the albedo.
                V3 t, b;
                basis(normal[k], t, b);
                float r1 = rng[k].uniform(), r2 = rng[k].uniform();
                float phi = 2.0f * kPi * r1, r = std::sqrt(r2);
                V3 d = t * (r * std::cos(phi)) + b * (r * std::sin(phi)) + normal[k] * std::sqrt(std::max(0.0f, 1.0f - r2));
                rays[k] = {{point[k].x, point[k].y, point[k].z}, 0.0f, {d.x, d.y, d.z}, INFINITY};
                tp = {tp.x * a.x, tp.y * a.y, tp.z * a.z};
            }
        }

        // Accumulate, sample after sample (the slots' order), into the frames' sum.
        for (size_t k = 0; k < slots; k++) {
            if (px[k] >= n || py[k] >= n) continue;
            size_t pix = size_t(py[k]) * size_t(n) + size_t(px[k]);
            if (primary_miss[k]) {
                (*f.background)[pix] = 1;
                continue;
            }
            float *acc = f.accum->data() + pix * 3;
            acc[0] += radiance[k].x, acc[1] += radiance[k].y, acc[2] += radiance[k].z;
        }
    }
    std::lock_guard<std::mutex> lock(total_mutex);
    total.shadow_rays += c.shadow_rays;
    total.bounce_rays += c.bounce_rays;
    total.hit_pixels += c.hit_pixels;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

int main(int argc, char **argv) {
    Options opt = parse_args(argc, argv);

    KdrScene *scene = nullptr;
    check(kdr_scene_create(&scene), "kdr_scene_create", 1);
    SceneSetup setup = opt.obj.empty() ? builtin_scene(scene) : obj_scene(scene, opt.obj);

    KdrBuildOptions bo;
    kdr_build_options_init(&bo);
    bo.intersector = opt.intersector;
    bo.axis_aligned_path = opt.axis_aligned_path ? 1u : 0u;
    bo.threads = uint32_t(opt.threads);
    bo.structures = opt.structures;
    auto t0 = std::chrono::steady_clock::now();
    check(kdr_scene_build(scene, &bo), std::string("cannot build the scene (intersector ") +
                                           intersector_name(opt.intersector) + ")");
    double build_wall = seconds_since(t0);
    KdrSceneInfo info;
    check(kdr_scene_get_info(scene, &info), "kdr_scene_get_info", 1);
    if (setup.bounds.empty()) fail("model " + opt.obj + " has no vertices");
    KdrScene *model = scene;
    KdrSceneInfo model_info = info;
    if (opt.instances > 0) {
        // N instances on a square grid, each turned about the vertical through the model's centre.
        KdrScene *world = nullptr;
        check(kdr_scene_create(&world), "kdr_scene_create", 1);
        const V3 c = (setup.bounds.lo + setup.bounds.hi) * 0.5f;
        const V3 ext = setup.bounds.hi - setup.bounds.lo;
        const float radius = 0.5f * length(ext);
        const float step = 2.1f * radius;
        const int side = int(std::ceil(std::sqrt(double(opt.instances))));
        Bounds world_bounds;
        for (int k = 0; k < opt.instances; k++) {
            const float a = 0.7f * float(k);
            const float co = std::cos(a), si = std::sin(a);
            const V3 at = c + V3{step * float(k % side), 0.0f, step * float(k / side)};
            // world = R (p - c) + at, R the turn about y.
            const float xfm[12] = {co,   0.0f, si, at.x - (co * c.x + si * c.z),
                                   0.0f, 1.0f, 0.0f, at.y - c.y,
                                   -si,  0.0f, co, at.z - (-si * c.x + co * c.z)};
            uint32_t id = 0;
            check(kdr_scene_add_instance(world, model, xfm, &id), "kdr_scene_add_instance");
            world_bounds.add(at - V3{radius, radius, radius});
            world_bounds.add(at + V3{radius, radius, radius});
        }
        auto ti = std::chrono::steady_clock::now();
        check(kdr_scene_build(world, &bo), "cannot build the instancing scene");
        const double inst_build = seconds_since(ti);
        KdrSceneInfo wi;
        check(kdr_scene_get_info(world, &wi), "kdr_scene_get_info", 1);
        const double copies = double(opt.instances) * double(model_info.bytes_total);
        const double used = double(wi.bytes_total) + double(model_info.bytes_total);
        std::printf("instances: %d of the model (%llu triangles each), built in %.2f ms on top of the model's "
                    "%.3f s; memory %.2f MB (the model %.2f MB + the instances %.3f MB) against %.1f MB for %d "
                    "copies of the mesh: %.1fx less\n",
                    opt.instances, (unsigned long long)model_info.triangles, inst_build * 1e3, build_wall,
                    used / 1e6, double(model_info.bytes_total) / 1e6, double(wi.bytes_total) / 1e6, copies / 1e6,
                    opt.instances, copies / used);
        scene = world;
        setup.bounds = world_bounds;
    }
    // --animate writhes the knot within this box: its bounds grow by the scaling's 12%.
    if (opt.animate) {
        const V3 c = (setup.bounds.lo + setup.bounds.hi) * 0.5f, h = (setup.bounds.hi - setup.bounds.lo) * 0.5f;
        setup.bounds.add(c - h * 1.12f);
        setup.bounds.add(c + h * 1.12f);
    }

    // Frame the bounding sphere with a 40 degree field of view, looking from the front, a little
    // above and to the right (y is up, as in most OBJ files).
    Frame f;
    f.scene = scene;
    f.opt = &opt;
    f.setup = &setup;
    V3 center = (setup.bounds.lo + setup.bounds.hi) * 0.5f;
    f.scene_radius = std::max(0.5f * length(setup.bounds.hi - setup.bounds.lo), 1e-6f);
    const float fov = 40.0f * kPi / 180.0f;
    f.cam.tan_half_fov = std::tan(0.5f * fov);
    V3 view = normalize({0.45f, 0.35f, 1.0f});
    f.cam.eye = center + view * (f.scene_radius / std::sin(0.5f * fov));
    f.cam.forward = normalize(center - f.cam.eye);
    f.cam.right = normalize(cross(f.cam.forward, {0, 1, 0}));
    f.cam.up = cross(f.cam.right, f.cam.forward);
    f.light = center + V3{0.35f, 0.55f, 0.6f} * (1.6f * f.scene_radius);
    f.ao_distance = 0.3f * f.scene_radius;
    f.flags = opt.mailbox ? KDR_TRACE_MAILBOX : KDR_TRACE_DEFAULT;
    std::vector<uint8_t> rgb(size_t(opt.size) * size_t(opt.size) * 3);
    f.rgb = &rgb;
    // --pt: the light as bright as the direct mode's diffuse term at the scene's centre; the sky
    // half as bright as the background colour (sRGB decoded), about the direct mode's ambient term,
    // so that lit surfaces do not clip.
    f.light_power = (1.0f - kAmbient) * dot(f.light - center, f.light - center);
    auto linear = [](uint8_t c) {
        float x = float(c) / 255.0f;
        return x <= 0.04045f ? x / 12.92f : std::pow((x + 0.055f) / 1.055f, 2.4f);
    };
    f.sky = V3{linear(kBackground[0]), linear(kBackground[1]), linear(kBackground[2])} * 0.5f;
    std::vector<float> accum(opt.pt ? rgb.size() : 0, 0.0f);
    std::vector<uint8_t> background(opt.pt ? size_t(opt.size) * size_t(opt.size) : 0, 0);
    f.accum = &accum;
    f.background = &background;

    std::printf("kdray %s, isa %s: %s, %llu triangles, %dx%d, mode %s, %d threads", kdr_version_string(),
                kdr_isa_name(), setup.name.c_str(), (unsigned long long)info.triangles, opt.size, opt.size,
                mode_name(opt.mode), opt.threads);
    if (opt.pt)
        std::printf(", path tracing: %d bounce(s), %d spp per frame, next-event rays %s", opt.bounces, opt.spp,
                    opt.nee ? "on" : "off");
    std::printf("\n");
    std::fflush(stdout);

    const uint64_t primary = uint64_t(opt.size) * uint64_t(opt.size) * uint64_t(opt.pt ? opt.spp : 1);
    std::vector<double> frame_seconds, frame_mrays;
    Counters last;
    double total_seconds = 0;
    std::vector<double> animate_ms;
    for (int frame = 0; frame < opt.frames; frame++) {
        double build_ms = 0;
        if (opt.animate) {
            // The knot's next pose: its vertices replaced, the model built again (a refit by
            // default), and the instancing scene, if any, after it.
            auto tb = std::chrono::steady_clock::now();
            std::vector<float> v = writhe(setup.knot, 0.4f * float(frame + 1));
            check(kdr_scene_update_vertices(model, setup.knot_id, v.data(), v.size() / 3, 12), "kdr_scene_update_vertices");
            KdrBuildOptions ab = bo;
            ab.quality = opt.animate_build;
            check(kdr_scene_build(model, &ab), "cannot rebuild the animated scene");
            if (scene != model) check(kdr_scene_build(scene, &bo), "cannot rebuild the instancing scene");
            build_ms = seconds_since(tb) * 1e3;
            animate_ms.push_back(build_ms);
        }
        Counters c;
        std::mutex m;
        std::atomic<int> next_block{0};
        auto start = std::chrono::steady_clock::now();
        std::vector<std::thread> pool;
        f.frame = frame;
        for (int i = 0; i < opt.threads; i++)
            pool.emplace_back([&] {
                if (opt.pt) path_thread(f, next_block, c, m);
                else render_thread(f, next_block, c, m);
            });
        for (auto &t : pool) t.join();
        double dt = seconds_since(start);
        if (g_trace_failed) fail("tracing failed: " + g_trace_error, 1);
        frame_seconds.push_back(dt);
        total_seconds += dt;
        last = c;
        uint64_t rays = primary + c.bounce_rays + c.shadow_rays + c.ao_rays;
        frame_mrays.push_back(double(rays) / dt * 1e-6);
        if (opt.animate) {
            KdrSceneInfo ai;
            check(kdr_scene_get_info(model, &ai), "kdr_scene_get_info", 1);
            const char *q = ai.quality == KDR_BUILD_QUALITY_REFIT ? "refit"
                            : ai.quality == KDR_BUILD_QUALITY_FAST ? "fast"
                                                                    : "high";
            std::printf("frame %d/%d: update + build (%s) %.2f ms, trace %.1f ms, %.2f Mrays/s\n", frame + 1,
                        opt.frames, q, build_ms, dt * 1e3, double(rays) / dt * 1e-6);
        } else {
            std::printf("frame %d/%d: %.1f ms, %.2f Mrays/s\n", frame + 1, opt.frames, dt * 1e3,
                        double(rays) / dt * 1e-6);
        }
        std::fflush(stdout);
    }

    if (opt.pt) {
        // The frames' average: every frame traced spp paths per pixel.
        const float scale = 1.0f / (float(opt.frames) * float(opt.spp));
        for (size_t p = 0; p < background.size(); p++) {
            uint8_t *o = rgb.data() + p * 3;
            if (background[p]) std::memcpy(o, kBackground, 3);
            else
                for (int k = 0; k < 3; k++) o[k] = to_srgb8(accum[p * 3 + size_t(k)] * scale);
        }
    }

    std::string error;
    if (!png::write_rgb(opt.out, rgb, opt.size, opt.size, error)) fail(error, 1);

    std::vector<double> sorted = frame_seconds;
    std::sort(sorted.begin(), sorted.end());
    double median = sorted[sorted.size() / 2];
    if (sorted.size() % 2 == 0) median = 0.5 * (median + sorted[sorted.size() / 2 - 1]);
    const double tri = double(std::max<uint64_t>(info.triangles, 1));
    const uint64_t rays_per_frame = primary + last.shadow_rays + last.ao_rays;
    std::printf("scene: %s, %llu triangles (%llu invalid, %llu axis-aligned), %u mesh(es)\n", setup.name.c_str(),
                (unsigned long long)info.triangles, (unsigned long long)info.invalid_triangles,
                (unsigned long long)info.axis_aligned_triangles, setup.meshes);
    std::printf("isa: %s\n", kdr_isa_name());
    std::printf("build: %.3f s (library: %.3f s), intersector %s, axis-aligned path %s, %llu nodes, max depth %u\n",
                build_wall, info.build_seconds, intersector_name(opt.intersector), opt.axis_aligned_path ? "on" : "off",
                (unsigned long long)info.nodes, info.max_depth);
    if (opt.animate) {
        std::vector<double> a = animate_ms;
        std::sort(a.begin(), a.end());
        double med = a[a.size() / 2];
        if (a.size() % 2 == 0) med = 0.5 * (med + a[a.size() / 2 - 1]);
        std::printf("animation: the knot's %zu vertices moved every frame; update + rebuild (%s) %.2f ms per frame "
                    "(median), trace time below\n",
                    setup.knot.vertices.size() / 3,
                    opt.animate_build == KDR_BUILD_QUALITY_REFIT  ? "refit"
                    : opt.animate_build == KDR_BUILD_QUALITY_FAST ? "fast"
                                                                  : "high",
                    med);
    }
    std::printf("memory: %.1f bytes/triangle (%.1f MB: triangles %.1f, nodes %.1f, references %.1f bytes/triangle)\n",
                double(info.bytes_total) / tri, double(info.bytes_total) / 1e6, double(info.bytes_triangles) / tri,
                double(info.bytes_nodes) / tri, double(info.bytes_references) / tri);
    std::printf("structures: %s%s%s (kd-tree %.1f, wide BVH %.1f bytes/triangle; KDRAY_STRUCTURES chooses)\n",
                info.structures & KDR_STRUCTURE_KD_TREE ? "kd-tree" : "",
                info.structures == (KDR_STRUCTURE_KD_TREE | KDR_STRUCTURE_WIDE_BVH) ? " + " : "",
                info.structures & KDR_STRUCTURE_WIDE_BVH ? "wide BVH" : "", double(info.bytes_kd_tree) / tri,
                double(info.bytes_wide_bvh) / tri);
    if (opt.pt) {
        std::vector<double> mr = frame_mrays;
        std::sort(mr.begin(), mr.end());
        double mrays = mr[mr.size() / 2];
        if (mr.size() % 2 == 0) mrays = 0.5 * (mrays + mr[mr.size() / 2 - 1]);
        const uint64_t total = primary + last.bounce_rays + last.shadow_rays;
        std::printf("image: %dx%d, mode %s, path tracing: %d bounce(s), %d spp x %d frame(s) accumulated, "
                    "next-event rays %s, mailbox %s, %d threads\n",
                    opt.size, opt.size, mode_name(opt.mode), opt.bounces, opt.spp, opt.frames, opt.nee ? "on" : "off",
                    opt.mailbox ? "on" : "off", opt.threads);
        std::printf("fps: %.2f (median frame %.1f ms over %d frame(s))\n", 1.0 / median, median * 1e3, opt.frames);
        std::printf("rays per frame: %llu primary, %llu bounce, %llu shadow, %llu total (last frame)\n",
                    (unsigned long long)primary, (unsigned long long)last.bounce_rays,
                    (unsigned long long)last.shadow_rays, (unsigned long long)total);
        std::printf("Mrays/s: %.2f (primary + bounce + shadow counted, median over frames)\n", mrays);
        std::printf("hit pixels: %llu (%.1f%%)\n", (unsigned long long)last.hit_pixels,
                    100.0 * double(last.hit_pixels) / double(uint64_t(opt.size) * uint64_t(opt.size)));
        std::printf("wrote %s\n", opt.out.c_str());
        if (scene != model) kdr_scene_destroy(scene);
        kdr_scene_destroy(model);
        return 0;
    }
    std::printf("image: %dx%d, mode %s, mailbox %s, ao %d, %d threads\n", opt.size, opt.size, mode_name(opt.mode),
                opt.mailbox ? "on" : "off", opt.ao, opt.threads);
    std::printf("fps: %.2f (median frame %.1f ms over %d frame(s))\n", 1.0 / median, median * 1e3, opt.frames);
    std::printf("rays per frame: %llu primary, %llu shadow, %llu ao, %llu total\n", (unsigned long long)primary,
                (unsigned long long)last.shadow_rays, (unsigned long long)last.ao_rays,
                (unsigned long long)rays_per_frame);
    std::printf("Mrays/s: %.2f (primary + shadow + ao counted; primary only %.2f)\n",
                double(rays_per_frame) / median * 1e-6, double(primary) / median * 1e-6);
    std::printf("hit pixels: %llu (%.1f%%)\n", (unsigned long long)last.hit_pixels,
                100.0 * double(last.hit_pixels) / double(primary));
    std::printf("wrote %s\n", opt.out.c_str());
    if (scene != model) kdr_scene_destroy(scene);
    kdr_scene_destroy(model);
    return 0;
}
