/* The C API v1 from C: every function, the error cases, and hits against known answers.
 * C99 (and valid C++17: the harness builds it both ways). Usage: test_api TEMP_DIR (a writable
 * folder for the OBJ files it writes). Prints one line per failure and ends with
 * "N passed, M failed"; exits non-zero on a failure. */

#include "kdray.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int passed = 0;
static int failed = 0;

#define CHECK(cond)                                                     \
  do {                                                                  \
    if (cond) {                                                         \
      passed++;                                                         \
    } else {                                                            \
      failed++;                                                         \
      printf("FAILED line %d: %s (last error: \"%s\")\n", __LINE__, #cond, \
             kdr_last_error_message());                                 \
    }                                                                   \
  } while (0)

/* Status and message together: the message names what it must. */
#define CHECK_ERR(call, status, word)                                   \
  do {                                                                  \
    KdrStatus st_ = (call);                                             \
    CHECK(st_ == (status));                                             \
    CHECK(strstr(kdr_last_error_message(), (word)) != NULL);            \
  } while (0)

#define CHECK_OK(call)                                                  \
  do {                                                                  \
    KdrStatus st_ = (call);                                             \
    CHECK(st_ == KDR_OK);                                               \
    CHECK(strcmp(kdr_last_error_message(), "") == 0);                   \
  } while (0)

static int near(float a, float b) { return fabsf(a - b) <= 1e-5f * (1.0f + fabsf(b)); }

static KdrRay ray(float ox, float oy, float oz, float dx, float dy, float dz) {
  KdrRay r;
  r.org[0] = ox; r.org[1] = oy; r.org[2] = oz;
  r.dir[0] = dx; r.dir[1] = dy; r.dir[2] = dz;
  r.tnear = 0.0f;
  r.tfar = INFINITY;
  return r;
}

/* The unit quad in z = 0: triangles (0,1,2) and (0,2,3), ng = +z. */
static const float quad_v[12] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
static const uint32_t quad_i[6] = {0, 1, 2, 0, 2, 3};

/* The same quad at z = 2 with a 16-byte stride (xyz + one unused float). */
static const float quad2_v[16] = {0, 0, 2, -1, 1, 0, 2, -1, 1, 1, 2, -1, 0, 1, 2, -1};

static float last_fraction = -1.0f;
static int monotone = 1;
static int progress_calls = 0;

static void on_progress(void *user, float f) {
  if (f < last_fraction || f < 0.0f || f > 1.0f) monotone = 0;
  last_fraction = f;
  progress_calls++;
  *(int *)user += 1;
}

static int write_file(const char *path, const char *text) {
  FILE *f = fopen(path, "w");
  if (!f) return 0;
  fputs(text, f);
  return fclose(f) == 0;
}

static void test_misc(void) {
  char expect[64];
  const char *isa = kdr_isa_name();
  sprintf(expect, "%d.%d.%d", KDR_VERSION_MAJOR, KDR_VERSION_MINOR, KDR_VERSION_PATCH);
  CHECK(strcmp(kdr_version_string(), expect) == 0);
  CHECK(isa != NULL);
  CHECK(strcmp(isa, "avx512") == 0 || strcmp(isa, "avx2") == 0 || strcmp(isa, "sse4.1") == 0 ||
        strcmp(isa, "scalar") == 0);
  CHECK(kdr_last_error_message() != NULL);
  CHECK(KDR_INVALID_ID == 0xFFFFFFFFu);
  CHECK(KDR_OK == 0);
  kdr_scene_destroy(NULL); /* a no-op */
  CHECK_ERR(kdr_build_options_init(NULL), KDR_ERROR_NULL_POINTER, "options");
  CHECK(sizeof(KdrRay) == 32 && sizeof(KdrHit) == 36);
  CHECK(sizeof(KdrBuildOptions) == 56 && sizeof(KdrSceneInfo) == 136);
  CHECK(sizeof(KdrRayPacket16) == 512 && sizeof(KdrHitPacket16) == 576);
}

static void test_errors(void) {
  KdrScene *s = NULL;
  uint32_t id = 777;
  KdrHit hit;
  KdrRay r = ray(0.5f, 0.25f, -1, 0, 0, 1);
  KdrSceneInfo info;
  int32_t occ = 5;
  const uint32_t bad_i[6] = {0, 1, 2, 0, 7, 3};

  CHECK_ERR(kdr_scene_create(NULL), KDR_ERROR_NULL_POINTER, "out_scene");
  CHECK_OK(kdr_scene_create(&s));
  CHECK(s != NULL);

  /* NULL pointers, named. */
  CHECK_ERR(kdr_scene_add_triangles(NULL, quad_v, 4, 12, quad_i, 2, &id), KDR_ERROR_NULL_POINTER,
            "scene");
  CHECK_ERR(kdr_scene_add_triangles(s, NULL, 4, 12, quad_i, 2, &id), KDR_ERROR_NULL_POINTER,
            "vertices");
  CHECK_ERR(kdr_scene_add_triangles(s, quad_v, 4, 12, NULL, 2, &id), KDR_ERROR_NULL_POINTER,
            "indices");
  CHECK_ERR(kdr_scene_add_triangles(s, quad_v, 4, 12, quad_i, 2, NULL), KDR_ERROR_NULL_POINTER,
            "out_geom_id");
  CHECK_ERR(kdr_scene_add_obj(s, NULL, &id), KDR_ERROR_NULL_POINTER, "path");
  CHECK_ERR(kdr_scene_build(NULL, NULL), KDR_ERROR_NULL_POINTER, "scene");
  CHECK_ERR(kdr_scene_get_info(NULL, &info), KDR_ERROR_NULL_POINTER, "scene");

  /* Bad strides and indices; nothing added, the out-pointer untouched. */
  CHECK_ERR(kdr_scene_add_triangles(s, quad_v, 4, 8, quad_i, 2, &id), KDR_ERROR_INVALID_ARGUMENT,
            "vertex_stride");
  CHECK_ERR(kdr_scene_add_triangles(s, quad_v, 4, 14, quad_i, 2, &id),
            KDR_ERROR_INVALID_ARGUMENT, "vertex_stride");
  CHECK_ERR(kdr_scene_add_triangles(s, quad_v, 4, 12, bad_i, 2, &id), KDR_ERROR_INVALID_GEOMETRY,
            "index 7 of triangle 1 is out of range (vertex_count 4)");
  CHECK(strstr(kdr_last_error_message(), "kdr_scene_add_triangles: ") == kdr_last_error_message());
  CHECK(id == 777);

  /* Unbuilt scene. */
  CHECK_ERR(kdr_intersect1(s, &r, &hit, 0), KDR_ERROR_INVALID_STATE, "built");
  CHECK_ERR(kdr_occluded1(s, &r, &occ, 0), KDR_ERROR_INVALID_STATE, "built");
  CHECK(occ == 5);
  CHECK_ERR(kdr_scene_get_info(s, &info), KDR_ERROR_INVALID_STATE, "built");

  /* Empty meshes may pass NULL arrays. */
  CHECK_OK(kdr_scene_add_triangles(s, NULL, 0, 12, NULL, 0, &id));
  CHECK(id == 0);
  CHECK_OK(kdr_scene_build(s, NULL));
  CHECK_ERR(kdr_intersect1(s, &r, NULL, 0), KDR_ERROR_NULL_POINTER, "hit");
  CHECK_ERR(kdr_intersect1(s, NULL, &hit, 0), KDR_ERROR_NULL_POINTER, "ray");
  CHECK_ERR(kdr_intersect1(s, &r, &hit, 0x80u), KDR_ERROR_INVALID_ARGUMENT, "flags");
  CHECK_ERR(kdr_occluded1(s, &r, &occ, 0x4u), KDR_ERROR_INVALID_ARGUMENT, "flags");
  CHECK_ERR(kdr_scene_get_info(s, NULL), KDR_ERROR_NULL_POINTER, "out_info");

  /* The empty scene never hits. */
  CHECK_OK(kdr_intersect1(s, &r, &hit, KDR_TRACE_DEFAULT));
  CHECK(hit.geom_id == KDR_INVALID_ID);
  CHECK_OK(kdr_occluded1(s, &r, &occ, KDR_TRACE_NO_MAILBOX));
  CHECK(occ == 0);
  CHECK_OK(kdr_scene_get_info(s, &info));
  CHECK(info.triangles == 0 && info.references == 0);
  kdr_scene_destroy(s);
}

/* Contract v3: the structures a scene is built with, and the extensible structs' rule, seen by a
   caller compiled against a later header (a struct with a field this library does not know). */
static void test_structures(KdrScene *s, uint32_t id) {
  const uint32_t sets[3] = {KDR_STRUCTURE_KD_TREE | KDR_STRUCTURE_WIDE_BVH, KDR_STRUCTURE_KD_TREE,
                            KDR_STRUCTURE_WIDE_BVH};
  KdrBuildOptions o;
  KdrSceneInfo info;
  struct {
    KdrBuildOptions v3;
    uint64_t later;
  } newer;
  struct {
    KdrSceneInfo v3;
    uint64_t later;
  } newer_info;
  int k, lane;

  for (k = 0; k < 3; k++) {
    KdrRay r = ray(0.75f, 0.25f, 1, 0, 0, -1);
    KdrHit hit, stream[2];
    KdrRay rays[2];
    KDR_ALIGNED(64) KdrRayPacket16 packet;
    KDR_ALIGNED(64) KdrHitPacket16 hits;
    int32_t valid[16] = {0};
    kdr_build_options_init(&o);
    o.structures = sets[k];
    CHECK_OK(kdr_scene_build(s, &o));
    CHECK_OK(kdr_scene_get_info(s, &info));
    CHECK(info.size == sizeof(KdrSceneInfo) && info.structures == sets[k]);
    CHECK((info.bytes_kd_tree > 0) == ((sets[k] & KDR_STRUCTURE_KD_TREE) != 0));
    CHECK((info.bytes_wide_bvh > 0) == ((sets[k] & KDR_STRUCTURE_WIDE_BVH) != 0));
    CHECK(info.bytes_nodes >= info.bytes_wide_bvh);
    /* Every call serves a scene of either structure, with the same hit. */
    CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
    CHECK(hit.geom_id == id && hit.t == 1.0f && hit.prim_id == 0);
    rays[0] = r;
    rays[1] = ray(0.25f, 0.75f, 1, 0, 0, -1);
    CHECK_OK(kdr_intersect_stream(s, rays, stream, 2, 0));
    CHECK(stream[0].prim_id == 0 && stream[1].prim_id == 1);
    for (lane = 0; lane < 16; lane++) {
      packet.org_x[lane] = lane % 2 ? 0.25f : 0.75f;
      packet.org_y[lane] = lane % 2 ? 0.75f : 0.25f;
      packet.org_z[lane] = 1;
      packet.dir_x[lane] = packet.dir_y[lane] = 0;
      packet.dir_z[lane] = -1;
      packet.tnear[lane] = 0;
      packet.tfar[lane] = INFINITY;
      valid[lane] = -1;
    }
    CHECK_OK(kdr_intersect16(s, valid, &packet, &hits, 0));
    CHECK(hits.prim_id[0] == 0 && hits.prim_id[1] == 1 && hits.t[15] == 1.0f);
  }

  /* A later header's struct: its init zeroes what this library does not know, a build with it
     takes it, and a field set there is refused, not ignored. */
  memset(&newer, 0x5A, sizeof newer);
  CHECK_OK(kdr_build_options_init_sized(&newer.v3, sizeof newer));
  CHECK(newer.v3.size == sizeof newer && newer.later == 0);
  kdr_build_options_init(&o);
  CHECK(memcmp((char *)&o + 4, (char *)&newer.v3 + 4, sizeof o - 4) == 0);
  CHECK_OK(kdr_scene_build(s, &newer.v3));
  newer.later = 1;
  CHECK_ERR(kdr_scene_build(s, &newer.v3), KDR_ERROR_INVALID_ARGUMENT, "byte 56");
  CHECK_ERR(kdr_build_options_init_sized(&o, 48), KDR_ERROR_INVALID_ARGUMENT, "size");
  CHECK_ERR(kdr_build_options_init_sized(NULL, sizeof o), KDR_ERROR_NULL_POINTER, "options");

  memset(&newer_info, 0x5A, sizeof newer_info);
  CHECK_OK(kdr_scene_get_info_sized(s, &newer_info.v3, sizeof newer_info));
  CHECK(newer_info.v3.size == sizeof(KdrSceneInfo) && newer_info.later == 0);
  CHECK(newer_info.v3.triangles == 2);
  CHECK_ERR(kdr_scene_get_info_sized(s, &info, 8), KDR_ERROR_INVALID_ARGUMENT, "size");
  CHECK_OK(kdr_scene_build(s, NULL));
}

static void test_options(void) {
  KdrScene *s = NULL;
  KdrBuildOptions o;
  uint32_t id;
  KdrSceneInfo info;
  int calls = 0;

  CHECK_OK(kdr_scene_create(&s));
  CHECK_OK(kdr_scene_add_triangles(s, quad_v, 4, 12, quad_i, 2, &id));

  kdr_build_options_init(&o);
  CHECK(o.intersector == KDR_INTERSECTOR_TRIACCEL_PLUECKER);
  CHECK(o.axis_aligned_path == 1 && o.threads == 0);
  CHECK(o.traversal_cost > 0 && o.intersection_cost > 0);
  CHECK(o.progress == NULL && o.progress_user == NULL);
  CHECK(o.size == sizeof(KdrBuildOptions));
  {
    /* Both structures unless the environment asks for one (the suite's kd-tree run). */
    const char *v = getenv("KDRAY_STRUCTURES");
    uint32_t want = KDR_STRUCTURE_KD_TREE | KDR_STRUCTURE_WIDE_BVH;
    if (v != NULL && strcmp(v, "kd") == 0) want = KDR_STRUCTURE_KD_TREE;
    if (v != NULL && strcmp(v, "wide") == 0) want = KDR_STRUCTURE_WIDE_BVH;
    CHECK(o.structures == want);
  }
  {
    /* HIGH unless the environment asks for the other build (the suite's FAST run). */
    const char *q = getenv("KDRAY_BUILD_QUALITY");
    int fast = q != NULL && (strcmp(q, "fast") == 0 || strcmp(q, "FAST") == 0);
    CHECK(o.quality == (fast ? KDR_BUILD_QUALITY_FAST : KDR_BUILD_QUALITY_HIGH));
  }

  o.traversal_cost = NAN;
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "traversal_cost");
  kdr_build_options_init(&o);
  o.intersection_cost = -1.0f;
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "intersection_cost");
  kdr_build_options_init(&o);
  o.traversal_cost = INFINITY;
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "traversal_cost");
  kdr_build_options_init(&o);
  o.intersector = (KdrIntersector)99;
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "intersector");
  kdr_build_options_init(&o);
  o.axis_aligned_path = 2;
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "axis_aligned_path");
  kdr_build_options_init(&o);
  o.quality = (KdrBuildQuality)3;
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "quality");
  kdr_build_options_init(&o);
  o.max_depth = 1000;
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "max_depth");
  kdr_build_options_init(&o);
  o.structures = 0;
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "structures");
  o.structures = KDR_STRUCTURE_KD_TREE | 4u;
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "structures");
  kdr_build_options_init(&o);
  o.size = 48; /* not a layout with a size field: never written by kdr_build_options_init */
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "size");
  o.size = 60;
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "size");
  o.size = 1u << 20;
  CHECK_ERR(kdr_scene_build(s, &o), KDR_ERROR_INVALID_ARGUMENT, "size");
  /* None of those built it. */
  CHECK_ERR(kdr_scene_get_info(s, &info), KDR_ERROR_INVALID_STATE, "built");

  kdr_build_options_init(&o);
  o.threads = 1;
  o.max_leaf_size = 0; /* library default */
  o.progress = on_progress;
  o.progress_user = &calls;
  CHECK_OK(kdr_scene_build(s, &o));
  CHECK(progress_calls >= 1 && calls == progress_calls);
  CHECK(monotone);
  CHECK(last_fraction == 1.0f);
  CHECK_OK(kdr_scene_get_info(s, &info));
  CHECK(info.intersector == (uint32_t)KDR_INTERSECTOR_TRIACCEL_PLUECKER);

  /* Every intersector builds and reports the same hit on the quad. */
  {
    const KdrIntersector all[4] = {KDR_INTERSECTOR_TRIACCEL_PLUECKER, KDR_INTERSECTOR_WATERTIGHT,
                                   KDR_INTERSECTOR_MOLLER_TRUMBORE,
                                   KDR_INTERSECTOR_TRIACCEL_PROJECTION};
    const uint64_t bytes[4] = {48, 44, 44, 48};
    KdrRay r = ray(0.75f, 0.25f, 1, 0, 0, -1);
    KdrHit hit;
    int k;
    for (k = 0; k < 4; k++) {
      kdr_build_options_init(&o);
      o.intersector = all[k];
      CHECK_OK(kdr_scene_build(s, &o));
      CHECK_OK(kdr_scene_get_info(s, &info));
      CHECK(info.intersector == (uint32_t)all[k]);
      /* Two records, and the unused ones of their blocks (TRIACCEL_PLUECKER's wide leaves start
         blocks of four records; every array is rounded up to 16 bytes). */
      CHECK(info.bytes_triangles >= 2 * bytes[k] && info.bytes_triangles <= 4 * bytes[k]);
      CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
      CHECK(hit.geom_id == id && hit.t == 1.0f && hit.ng[2] > 0.0f);
    }
  }

  /* kdr_scene_update_vertices: the quad moved to z = 1 (stride 16: a padding float), rebuilt. */
  {
    const float moved[16] = {0, 0, 1, -7, 1, 0, 1, -7, 1, 1, 1, -7, 0, 1, 1, -7};
    KdrRay r = ray(0.75f, 0.25f, 2, 0, 0, -1);
    KdrHit hit;
    CHECK_ERR(kdr_scene_update_vertices(s, id + 1, moved, 4, 16), KDR_ERROR_INVALID_ARGUMENT,
              "geom_id");
    CHECK_ERR(kdr_scene_update_vertices(s, id, moved, 3, 16), KDR_ERROR_INVALID_ARGUMENT,
              "vertex_count");
    CHECK_ERR(kdr_scene_update_vertices(s, id, NULL, 4, 16), KDR_ERROR_NULL_POINTER, "vertices");
    CHECK_ERR(kdr_scene_update_vertices(NULL, id, moved, 4, 16), KDR_ERROR_NULL_POINTER, "scene");
    CHECK_OK(kdr_scene_get_info(s, &info)); /* still built: the failed calls changed nothing */
    CHECK_OK(kdr_scene_update_vertices(s, id, moved, 4, 16));
    CHECK_ERR(kdr_intersect1(s, &r, &hit, 0), KDR_ERROR_INVALID_STATE, "built");
    kdr_build_options_init(&o);
    o.quality = KDR_BUILD_QUALITY_FAST;
    o.structures = KDR_STRUCTURE_KD_TREE | KDR_STRUCTURE_WIDE_BVH;
    CHECK_OK(kdr_scene_build(s, &o));
    CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
    CHECK(hit.geom_id == id && hit.t == 1.0f && hit.prim_id == 0);
    /* Back, refit [v5]: the build before's shape, its boxes made again (both structures, as
       KDRAY_STRUCTURES=kd would leave nothing to refit). */
    CHECK_OK(kdr_scene_update_vertices(s, id, quad_v, 4, 12));
    o.quality = KDR_BUILD_QUALITY_REFIT;
    o.structures = KDR_STRUCTURE_KD_TREE | KDR_STRUCTURE_WIDE_BVH;
    CHECK_OK(kdr_scene_build(s, &o));
    CHECK_OK(kdr_scene_get_info(s, &info));
    CHECK(info.quality == KDR_BUILD_QUALITY_REFIT);
    CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
    CHECK(hit.geom_id == id && hit.t == 2.0f && hit.prim_id == 0);
    /* Nothing moved since: a refit has nothing to refit and builds as FAST. */
    CHECK_OK(kdr_scene_build(s, &o));
    CHECK_OK(kdr_scene_get_info(s, &info));
    CHECK(info.quality == KDR_BUILD_QUALITY_FAST);
    CHECK_OK(kdr_scene_build(s, NULL));
  }

  /* Both builds, reported by kdr_scene_get_info, trace the same hit. */
  {
    const KdrBuildQuality q[2] = {KDR_BUILD_QUALITY_HIGH, KDR_BUILD_QUALITY_FAST};
    KdrRay r = ray(0.75f, 0.25f, 1, 0, 0, -1);
    KdrHit hit;
    int k;
    for (k = 0; k < 2; k++) {
      kdr_build_options_init(&o);
      o.quality = q[k];
      CHECK_OK(kdr_scene_build(s, &o));
      CHECK_OK(kdr_scene_get_info(s, &info));
      CHECK(info.quality == (uint32_t)q[k]);
      CHECK(info.references <= 12 * (info.triangles - info.invalid_triangles));
      CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
      CHECK(hit.geom_id == id && hit.t == 1.0f && hit.prim_id == 0);
    }
  }
  test_structures(s, id);
  kdr_scene_destroy(s);
}

static void test_obj(const char *dir) {
  char good[1024], bad[1024], missing[1024], short_v[1024], no_faces[1024];
  KdrScene *s = NULL;
  uint32_t id = 777;
  KdrSceneInfo info;
  KdrHit hit;
  KdrRay r = ray(0.75f, 0.25f, 1, 0, 0, -1);

  sprintf(good, "%s/kdray_c_quad.obj", dir);
  sprintf(bad, "%s/kdray_c_bad.obj", dir);
  sprintf(missing, "%s/kdray_c_no_such_file.obj", dir);
  sprintf(short_v, "%s/kdray_c_short_v.obj", dir);
  sprintf(no_faces, "%s/kdray_c_no_faces.obj", dir);
  CHECK(write_file(good, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n"));
  CHECK(write_file(bad, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n"));
  CHECK(write_file(short_v, "v 0 0 0\nv 1 0\n"));
  CHECK(write_file(no_faces, "v 0 0 0\nv 1 0 0\nv 0 1 0\n"));

  CHECK_OK(kdr_scene_create(&s));
  CHECK_ERR(kdr_scene_add_obj(s, missing, &id), KDR_ERROR_IO, missing);
  CHECK_ERR(kdr_scene_add_obj(s, bad, &id), KDR_ERROR_PARSE, bad);
  /* Parse errors name the line and what was expected there. */
  CHECK_ERR(kdr_scene_add_obj(s, bad, &id), KDR_ERROR_PARSE, "line 4: 'x'");
  CHECK_ERR(kdr_scene_add_obj(s, short_v, &id), KDR_ERROR_PARSE, "line 2: expected 3 numbers");
  /* A file without faces is refused like an empty one. */
  CHECK_ERR(kdr_scene_add_obj(s, no_faces, &id), KDR_ERROR_PARSE, "holds no triangle");
  CHECK(id == 777);
  CHECK_ERR(kdr_scene_add_obj(s, "\xff\xfe.obj", &id), KDR_ERROR_INVALID_ARGUMENT, "UTF-8");
  CHECK_OK(kdr_scene_add_obj(s, good, &id));
  CHECK(id == 0);
  CHECK_OK(kdr_scene_build(s, NULL));
  CHECK_OK(kdr_scene_get_info(s, &info));
  CHECK(info.triangles == 2);
  CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
  CHECK(hit.geom_id == 0 && near(hit.t, 1.0f));
  kdr_scene_destroy(s);
  remove(good);
  remove(bad);
  remove(short_v);
  remove(no_faces);
}

/* Two quads (z = 0 packed, z = 2 strided) plus a mesh of invalid triangles. */
static KdrScene *quads(void) {
  KdrScene *s = NULL;
  uint32_t id = 777;
  const float bad_v[12] = {0, 0, 1, 1, 1, 1, 2, 2, 1, 0.5f, 0.5f, NAN};
  const uint32_t bad_i[6] = {0, 1, 2, 0, 1, 3}; /* collinear; a NaN vertex */
  CHECK_OK(kdr_scene_create(&s));
  CHECK_OK(kdr_scene_add_triangles(s, quad_v, 4, 12, quad_i, 2, &id));
  CHECK(id == 0);
  CHECK_OK(kdr_scene_add_triangles(s, quad2_v, 4, 16, quad_i, 2, &id));
  CHECK(id == 1);
  CHECK_OK(kdr_scene_add_triangles(s, bad_v, 4, 12, bad_i, 2, &id));
  CHECK(id == 2);
  CHECK_OK(kdr_scene_build(s, NULL));
  return s;
}

static void test_hits(void) {
  KdrScene *s = quads();
  KdrHit h;
  KdrRay r;
  int32_t occ = 5;
  KdrSceneInfo info;
  float nan = NAN, inf = INFINITY;
  uint32_t id;

  /* From below: the z = 0 quad, triangle 0, at t = 1. */
  r = ray(0.75f, 0.25f, -1, 0, 0, 1);
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == 0 && h.prim_id == 0);
  CHECK(near(h.t, 1) && near(h.u, 0.5f) && near(h.v, 0.25f));
  CHECK(h.ng[2] > 0 && near(h.ng[0], 0) && near(h.ng[1], 0));
  /* Triangle 1 of the same quad. */
  r = ray(0.25f, 0.75f, -1, 0, 0, 1);
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == 0 && h.prim_id == 1);
  CHECK(near(h.t, 1) && near(h.u, 0.25f) && near(h.v, 0.5f));
  /* From above: the strided quad at z = 2 first, two-sided. */
  r = ray(0.75f, 0.25f, 3, 0, 0, -1);
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == 1 && h.prim_id == 0 && near(h.t, 1) && h.ng[2] > 0);
  CHECK_OK(kdr_occluded1(s, &r, &occ, 0));
  CHECK(occ == 1);

  /* Closed interval [tnear, tfar]. */
  r = ray(0.75f, 0.25f, -1, 0, 0, 1);
  r.tfar = 1.0f;
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == 0 && near(h.t, 1));
  r.tnear = 1.0f;
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == 0);
  r.tnear = 0.0f;
  r.tfar = 0.999f;
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == KDR_INVALID_ID);
  CHECK_OK(kdr_occluded1(s, &r, &occ, 0));
  CHECK(occ == 0);
  r.tnear = 1.001f;
  r.tfar = 2.5f;
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == KDR_INVALID_ID);
  r.tnear = 1.5f;
  r.tfar = 10.0f;
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == 1 && near(h.t, 3));

  /* Invalid rays miss. */
  r = ray(nan, 0.25f, -1, 0, 0, 1);
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == KDR_INVALID_ID);
  r = ray(0.75f, 0.25f, -1, 0, inf, 1);
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == KDR_INVALID_ID);
  r = ray(0.75f, 0.25f, -1, 0, 0, 0);
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == KDR_INVALID_ID);
  CHECK_OK(kdr_occluded1(s, &r, &occ, 0));
  CHECK(occ == 0);
  r = ray(0.75f, 0.25f, -1, 0, 0, 1);
  r.tnear = 2.0f;
  r.tfar = 1.0f;
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == KDR_INVALID_ID);

  /* Invalid triangles: counted, never hit (a ray through where they lie). */
  r = ray(1.2f, 1.2f, 0.5f, 0, 0, 1);
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK(h.geom_id == KDR_INVALID_ID);
  CHECK_OK(kdr_scene_get_info(s, &info));
  CHECK(info.triangles == 6 && info.invalid_triangles == 2);
  CHECK(info.axis_aligned_triangles == 4);
  CHECK(info.nodes >= info.leaves && info.leaves >= 1 && info.references >= 4);
  CHECK(info.bytes_total >= info.bytes_triangles + info.bytes_nodes + info.bytes_references);
  CHECK(info.build_seconds >= 0);

  /* Adding a mesh unbuilds the scene until the next build. */
  CHECK_OK(kdr_scene_add_triangles(s, quad_v, 4, 12, quad_i, 2, &id));
  CHECK(id == 3);
  r = ray(0.75f, 0.25f, -1, 0, 0, 1);
  CHECK_ERR(kdr_intersect1(s, &r, &h, 0), KDR_ERROR_INVALID_STATE, "built");
  CHECK_OK(kdr_scene_build(s, NULL));
  CHECK_OK(kdr_intersect1(s, &r, &h, 0));
  CHECK((h.geom_id == 0 || h.geom_id == 3) && near(h.t, 1));
  kdr_scene_destroy(s);
}

static void set_lane(KdrRayPacket16 *p, int i, const KdrRay *r) {
  p->org_x[i] = r->org[0]; p->org_y[i] = r->org[1]; p->org_z[i] = r->org[2];
  p->dir_x[i] = r->dir[0]; p->dir_y[i] = r->dir[1]; p->dir_z[i] = r->dir[2];
  p->tnear[i] = r->tnear; p->tfar[i] = r->tfar;
}

/* Lane i: rays over the quads, from below or above, some invalid. */
static KdrRay lane_ray(int i) {
  float x = 0.05f + 0.06f * (float)i, y = 0.9f - 0.05f * (float)i;
  KdrRay r = (i % 3 == 0) ? ray(x, y, 3, 0, 0, -1) : ray(x, y, -1, 0.01f, 0, 1);
  if (i == 5) r.dir[2] = NAN;
  if (i == 7) r.org[0] = 5; /* outside: miss */
  return r;
}

static int same_hit(const KdrHit *a, const KdrHitPacket16 *p, int i) {
  if (a->geom_id != p->geom_id[i]) return 0;
  if (a->geom_id == KDR_INVALID_ID) return 1;
  return a->prim_id == p->prim_id[i] && near(a->t, p->t[i]) && near(a->u, p->u[i]) &&
         near(a->v, p->v[i]);
}

static void test_packets_and_streams(void) {
  KdrScene *s = quads();
  KdrRayPacket16 rays;
  KdrHitPacket16 hits;
  KdrHit single[16];
  int32_t valid[16], occ[16], occ1;
  int i, ok_active = 1, untouched = 1;
  KdrRay stream_rays[37];
  KdrHit stream_hits[37];
  int32_t stream_occ[37];
  int stream_same = 1;
  KdrScene *unbuilt = NULL;
  uint32_t id;

  for (i = 0; i < 16; i++) {
    KdrRay r = lane_ray(i);
    valid[i] = (i % 4 != 1); /* lanes 1, 5, 9, 13 inactive */
    if (valid[i]) {
      set_lane(&rays, i, &r);
    } else {
      KdrRay junk = ray(NAN, NAN, NAN, NAN, NAN, NAN);
      set_lane(&rays, i, &junk);
    }
    CHECK_OK(kdr_intersect1(s, &r, &single[i], 0));
    hits.t[i] = -7.0f; hits.u[i] = -7.0f; hits.v[i] = -7.0f;
    hits.ng_x[i] = -7.0f; hits.ng_y[i] = -7.0f; hits.ng_z[i] = -7.0f;
    hits.prim_id[i] = 12345u; hits.geom_id[i] = 54321u;
    occ[i] = 9;
  }
  CHECK_OK(kdr_intersect16(s, valid, &rays, &hits, 0));
  for (i = 0; i < 16; i++) {
    if (valid[i]) {
      if (!same_hit(&single[i], &hits, i)) ok_active = 0;
    } else if (hits.t[i] != -7.0f || hits.u[i] != -7.0f || hits.v[i] != -7.0f ||
               hits.ng_x[i] != -7.0f || hits.ng_y[i] != -7.0f || hits.ng_z[i] != -7.0f ||
               hits.prim_id[i] != 12345u || hits.geom_id[i] != 54321u) {
      untouched = 0;
    }
  }
  CHECK(ok_active);
  CHECK(untouched);
  CHECK(hits.geom_id[0] == 1 && hits.geom_id[2] == 0 && hits.geom_id[7] == KDR_INVALID_ID);

  CHECK_OK(kdr_occluded16(s, valid, &rays, occ, KDR_TRACE_MAILBOX));
  ok_active = 1;
  untouched = 1;
  for (i = 0; i < 16; i++) {
    if (valid[i]) {
      if (occ[i] != (single[i].geom_id != KDR_INVALID_ID)) ok_active = 0;
    } else if (occ[i] != 9) {
      untouched = 0;
    }
  }
  CHECK(ok_active);
  CHECK(untouched);

  CHECK_ERR(kdr_intersect16(s, NULL, &rays, &hits, 0), KDR_ERROR_NULL_POINTER, "valid");
  CHECK_ERR(kdr_intersect16(s, valid, NULL, &hits, 0), KDR_ERROR_NULL_POINTER, "rays");
  CHECK_ERR(kdr_intersect16(s, valid, &rays, NULL, 0), KDR_ERROR_NULL_POINTER, "hits");
  CHECK_ERR(kdr_occluded16(s, valid, &rays, NULL, 0), KDR_ERROR_NULL_POINTER, "occluded");
  CHECK_ERR(kdr_intersect16(s, valid, &rays, &hits, 0x10u), KDR_ERROR_INVALID_ARGUMENT, "flags");
  CHECK_ERR(kdr_occluded16(s, valid, &rays, occ, 0x10u), KDR_ERROR_INVALID_ARGUMENT, "flags");

  /* Streams: a count that is not a multiple of 16, the same hits as single rays. */
  for (i = 0; i < 37; i++) {
    stream_rays[i] = lane_ray(i % 16);
    stream_rays[i].org[1] += 0.001f * (float)(i / 16);
  }
  CHECK_OK(kdr_intersect_stream(s, stream_rays, stream_hits, 37, 0));
  CHECK_OK(kdr_occluded_stream(s, stream_rays, stream_occ, 37, 0));
  for (i = 0; i < 37; i++) {
    KdrHit h;
    KdrStatus st = kdr_intersect1(s, &stream_rays[i], &h, 0);
    KdrStatus st2 = kdr_occluded1(s, &stream_rays[i], &occ1, 0);
    if (st != KDR_OK || st2 != KDR_OK || h.geom_id != stream_hits[i].geom_id ||
        occ1 != stream_occ[i] ||
        (h.geom_id != KDR_INVALID_ID &&
         (h.prim_id != stream_hits[i].prim_id || !near(h.t, stream_hits[i].t))))
      stream_same = 0;
  }
  CHECK(stream_same);
  CHECK_OK(kdr_intersect_stream(s, NULL, NULL, 0, 0));
  CHECK_OK(kdr_occluded_stream(s, NULL, NULL, 0, 0));
  CHECK_ERR(kdr_intersect_stream(s, NULL, stream_hits, 3, 0), KDR_ERROR_NULL_POINTER, "rays");
  CHECK_ERR(kdr_intersect_stream(s, stream_rays, NULL, 3, 0), KDR_ERROR_NULL_POINTER, "hits");
  CHECK_ERR(kdr_occluded_stream(s, stream_rays, NULL, 3, 0), KDR_ERROR_NULL_POINTER, "occluded");
  CHECK_ERR(kdr_intersect_stream(s, stream_rays, stream_hits, 3, 0x4u),
            KDR_ERROR_INVALID_ARGUMENT, "flags");
  CHECK_ERR(kdr_occluded_stream(s, stream_rays, stream_occ, 3, 0x4u), KDR_ERROR_INVALID_ARGUMENT,
            "flags");

  /* Unbuilt: every trace call refuses. */
  CHECK_OK(kdr_scene_create(&unbuilt));
  CHECK_OK(kdr_scene_add_triangles(unbuilt, quad_v, 4, 12, quad_i, 2, &id));
  CHECK_ERR(kdr_intersect16(unbuilt, valid, &rays, &hits, 0), KDR_ERROR_INVALID_STATE, "built");
  CHECK_ERR(kdr_occluded16(unbuilt, valid, &rays, occ, 0), KDR_ERROR_INVALID_STATE, "built");
  CHECK_ERR(kdr_intersect_stream(unbuilt, stream_rays, stream_hits, 37, 0),
            KDR_ERROR_INVALID_STATE, "built");
  CHECK_ERR(kdr_occluded_stream(unbuilt, stream_rays, stream_occ, 37, 0), KDR_ERROR_INVALID_STATE,
            "built");
  kdr_scene_destroy(unbuilt);
  kdr_scene_destroy(s);
}

/* Secondary-ray origins: on the normal's side, by a few hundred ulps of the point's magnitude;
 * a shadow ray from there does not hit its own surface; bad inputs are refused and change
 * nothing. */
static void test_offset(void) {
  const float p[3] = {1000.0f, 0.0f, 0.0f};
  const float ng[3] = {0.0f, 0.0f, 0.0f};
  const float up[3] = {2.0f, 0.0f, 0.0f};
  const float bad[3] = {0.0f, NAN, 1.0f};
  const float inf[3] = {INFINITY, 0.0f, 1.0f};
  float out[3] = {7.0f, 7.0f, 7.0f};
  float q[3] = {0.0f, 0.0f, 0.02f};
  float step;
  KdrScene *s = NULL;
  uint32_t id = 0;
  KdrRay r;
  int32_t occ = 7;

  CHECK_ERR(kdr_offset_ray_origin(NULL, up, out), KDR_ERROR_NULL_POINTER, "p");
  CHECK_ERR(kdr_offset_ray_origin(p, NULL, out), KDR_ERROR_NULL_POINTER, "ng");
  CHECK_ERR(kdr_offset_ray_origin(p, up, NULL), KDR_ERROR_NULL_POINTER, "out");
  CHECK_ERR(kdr_offset_ray_origin(p, ng, out), KDR_ERROR_INVALID_ARGUMENT, "zero");
  CHECK_ERR(kdr_offset_ray_origin(bad, up, out), KDR_ERROR_INVALID_ARGUMENT, "p[1]");
  CHECK_ERR(kdr_offset_ray_origin(p, inf, out), KDR_ERROR_INVALID_ARGUMENT, "ng[0]");
  CHECK(out[0] == 7.0f && out[1] == 7.0f && out[2] == 7.0f);

  /* 256 ulps of 1000 (ulp 2^-14) along +x; the other coordinates stay. */
  CHECK_OK(kdr_offset_ray_origin(p, up, out));
  step = out[0] - p[0];
  CHECK(step == 256.0f / 16384.0f);
  CHECK(out[1] == 0.0f && out[2] == 0.0f);
  /* Near the origin: a fixed 2^-16 along the unit normal; out may alias p. */
  CHECK_OK(kdr_offset_ray_origin(q, up, q));
  CHECK(q[0] == 1.0f / 65536.0f && q[1] == 0.0f && q[2] == 0.02f);

  /* The unit quad moved far from the origin (z = 3e4, ulp 2^-9): a hit point on it, offset
   * towards the viewer, casts a grazing shadow ray that does not hit the quad again. */
  {
    float far_v[12];
    float hit_p[3], n[3], o[3];
    KdrHit hit;
    int k;
    for (k = 0; k < 12; k++) far_v[k] = quad_v[k] * 100.0f + (k % 3 == 2 ? 3.0e4f : 0.0f);
    CHECK_OK(kdr_scene_create(&s));
    CHECK_OK(kdr_scene_add_triangles(s, far_v, 4, 12, quad_i, 2, &id));
    CHECK_OK(kdr_scene_build(s, NULL));
    r = ray(37.3f, 61.7f, 3.0e4f - 10.0f, 0.01f, 0.02f, 1.0f);
    CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
    CHECK(hit.geom_id == id);
    for (k = 0; k < 3; k++) {
      hit_p[k] = r.org[k] + hit.t * r.dir[k];
      n[k] = -hit.ng[k]; /* the viewer is on the -z side */
    }
    CHECK_OK(kdr_offset_ray_origin(hit_p, n, o));
    CHECK(o[2] < hit_p[2]);
    r = ray(o[0], o[1], o[2], 1.0f, 0.3f, -1e-4f);
    r.tfar = 50.0f;
    CHECK_OK(kdr_occluded1(s, &r, &occ, 0));
    CHECK(occ == 0);
    kdr_scene_destroy(s);
  }
}

/* What the filters below saw: up to 16 candidates, and what the filter answers. */
typedef struct Log {
  int count;
  int accept;           /* returned for every candidate */
  uint32_t reject_prim; /* ...except this prim_id, rejected (KDR_INVALID_ID: none) */
  KdrCandidate seen[16];
  KdrScene *scene;      /* for the reentrancy checks: a scene the filter tries to change */
  KdrStatus change;     /* what that attempt returned */
  int traced;           /* and whether a trace from inside the filter worked */
} Log;

static int32_t record(void *user, const KdrCandidate *c) {
  Log *log = (Log *)user;
  if (log->count < 16) log->seen[log->count] = *c;
  log->count++;
  if (c->prim_id == log->reject_prim) return 0;
  return log->accept;
}

static int32_t meddle(void *user, const KdrCandidate *c) {
  Log *log = (Log *)user;
  KdrRay r = ray(0.25f, 0.75f, -1.0f, 0.0f, 0.0f, 1.0f);
  KdrHit hit;
  (void)c;
  log->count++;
  log->change = kdr_scene_set_mesh_mask(log->scene, 0, 1u);
  /* Tracing is allowed; this scene's other mesh has no filter, so this does not recurse. */
  r.org[2] = 1.0f;
  log->traced = kdr_intersect1(log->scene, &r, &hit, 0) == KDR_OK && hit.geom_id == 1;
  return 1;
}

/* Masks, filters and all hits along a ray (additions to the contract), in every path. */
static void test_masks_and_filters(void) {
  KdrScene *s = NULL;
  uint32_t a = 0, b = 0;
  KdrRay r = ray(0.25f, 0.75f, -1.0f, 0.0f, 0.0f, 1.0f); /* hits prim 1 of both quads */
  KdrHit hit;
  KdrTraceArgs args;
  int32_t occ = 7;
  Log log;
  int k;

  CHECK(sizeof(KdrTraceArgs) == 8 && sizeof(KdrCandidate) == 64);
  CHECK_OK(kdr_scene_create(&s));
  CHECK_OK(kdr_scene_add_triangles(s, quad_v, 4, 12, quad_i, 2, &a));
  CHECK_OK(kdr_scene_add_triangles(s, quad2_v, 4, 16, quad_i, 2, &b));
  CHECK_OK(kdr_scene_build(s, NULL));

  /* Masks: the near quad seen by mask bit 2 only. */
  CHECK_ERR(kdr_scene_set_mesh_mask(NULL, a, 2u), KDR_ERROR_NULL_POINTER, "scene");
  CHECK_ERR(kdr_scene_set_mesh_mask(s, 2, 2u), KDR_ERROR_INVALID_ARGUMENT, "geom_id 2");
  CHECK_OK(kdr_scene_set_mesh_mask(s, a, 2u));
  CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
  CHECK(hit.geom_id == a && hit.t == 1.0f);
  CHECK_OK(kdr_intersect1_args(s, &r, &hit, NULL));
  CHECK(hit.geom_id == a);
  args.flags = KDR_TRACE_DEFAULT;
  args.mask = 1u;
  CHECK_OK(kdr_intersect1_args(s, &r, &hit, &args));
  CHECK(hit.geom_id == b && hit.t == 3.0f);
  args.mask = 0u;
  CHECK_OK(kdr_intersect1_args(s, &r, &hit, &args));
  CHECK(hit.geom_id == KDR_INVALID_ID);
  CHECK_OK(kdr_occluded1_args(s, &r, &occ, &args));
  CHECK(occ == 0);
  args.flags = 0x80u;
  CHECK_ERR(kdr_intersect1_args(s, &r, &hit, &args), KDR_ERROR_INVALID_ARGUMENT, "flags");
  CHECK_OK(kdr_scene_set_mesh_mask(s, a, 0xFFFFFFFFu));

  /* A filter on the near quad that rejects its prim 1: the ray goes on to the far quad. */
  memset(&log, 0, sizeof log);
  log.accept = 1;
  log.reject_prim = 1;
  CHECK_ERR(kdr_scene_set_mesh_filter(s, a, NULL, &log), KDR_ERROR_NULL_POINTER, "filter");
  CHECK_ERR(kdr_scene_set_mesh_filter(s, 9, record, &log), KDR_ERROR_INVALID_ARGUMENT, "geom_id");
  CHECK_OK(kdr_scene_set_mesh_filter(s, a, record, &log));
  CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
  CHECK(hit.geom_id == b && hit.prim_id == 1 && hit.t == 3.0f);
  CHECK(log.count >= 1 && log.seen[0].geom_id == a && log.seen[0].prim_id == 1);
  CHECK(log.seen[0].t == 1.0f && log.seen[0].ray_index == 0 && log.seen[0].occlusion == 0);
  CHECK(near(log.seen[0].org[0] + log.seen[0].t * log.seen[0].dir[0], 0.25f));
  log.count = 0;
  CHECK_OK(kdr_occluded1(s, &r, &occ, 0));
  /* Blocked by the far quad; the near one's filter is asked only if the walk meets it first (an
   * occlusion walk stops at the first hit it takes, in no particular order). */
  CHECK(occ == 1 && (log.count == 0 || log.seen[0].occlusion == 1));

  /* All hits: a filter on both meshes that rejects everything sees both quads; nothing is hit,
   * nothing blocks. */
  log.count = 0;
  log.accept = 0;
  CHECK_OK(kdr_scene_set_mesh_filter(s, b, record, &log));
  CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
  CHECK(hit.geom_id == KDR_INVALID_ID);
  CHECK(log.count >= 2);
  {
    int near_seen = 0, far_seen = 0;
    for (k = 0; k < log.count && k < 16; k++) {
      near_seen |= log.seen[k].geom_id == a && log.seen[k].t == 1.0f;
      far_seen |= log.seen[k].geom_id == b && log.seen[k].t == 3.0f;
    }
    CHECK(near_seen && far_seen);
  }
  CHECK_OK(kdr_occluded1(s, &r, &occ, 0));
  CHECK(occ == 0);

  /* Packets and streams number the candidates' rays by lane and by index. */
  {
    KDR_ALIGNED(64) KdrRayPacket16 p;
    KDR_ALIGNED(64) KdrHitPacket16 h;
    int32_t valid[16] = {0};
    int32_t o[16];
    KdrRay rs[3];
    KdrHit hs[3];
    memset(&p, 0, sizeof p);
    p.org_x[5] = 0.25f; p.org_y[5] = 0.75f; p.org_z[5] = -1.0f;
    p.dir_z[5] = 1.0f; p.tfar[5] = INFINITY;
    valid[5] = 1;
    log.count = 0;
    CHECK_OK(kdr_intersect16_args(s, valid, &p, &h, NULL));
    CHECK(h.geom_id[5] == KDR_INVALID_ID && log.count >= 2 && log.seen[0].ray_index == 5);
    log.count = 0;
    CHECK_OK(kdr_occluded16(s, valid, &p, o, 0));
    CHECK(o[5] == 0 && log.count >= 2 && log.seen[0].ray_index == 5 && log.seen[0].occlusion == 1);
    /* Both quads' prim 1 rejected (one filter on both), the rest accepted: still a miss;
     * nothing rejected: the near quad. */
    log.accept = 1;
    CHECK_OK(kdr_intersect16(s, valid, &p, &h, 0));
    CHECK(h.geom_id[5] == KDR_INVALID_ID);
    log.reject_prim = KDR_INVALID_ID;
    CHECK_OK(kdr_intersect16(s, valid, &p, &h, 0));
    CHECK(h.geom_id[5] == a && h.t[5] == 1.0f);
    rs[0] = ray(5.0f, 5.0f, -1.0f, 0.0f, 0.0f, 1.0f); /* misses both */
    rs[1] = ray(5.0f, 5.0f, -1.0f, 0.0f, 0.0f, 1.0f);
    rs[2] = r;
    log.count = 0;
    log.accept = 0;
    CHECK_OK(kdr_intersect_stream_args(s, rs, hs, 3, NULL));
    CHECK(hs[2].geom_id == KDR_INVALID_ID && log.count >= 2 && log.seen[0].ray_index == 2);
    log.count = 0;
    CHECK_OK(kdr_occluded_stream_args(s, rs, o, 3, NULL));
    CHECK(o[2] == 0 && log.count >= 2 && log.seen[0].ray_index == 2);
  }

  /* Removed with NULL, NULL: the kernel's hits again. */
  CHECK_OK(kdr_scene_set_mesh_filter(s, a, NULL, NULL));
  CHECK_OK(kdr_scene_set_mesh_filter(s, b, NULL, NULL));
  log.count = 0;
  CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
  CHECK(hit.geom_id == a && log.count == 0);

  /* From inside a filter a scene can be traced but not changed. */
  memset(&log, 0, sizeof log);
  log.scene = s;
  CHECK_OK(kdr_scene_set_mesh_filter(s, a, meddle, &log));
  CHECK_OK(kdr_intersect1(s, &r, &hit, 0));
  CHECK(log.count >= 1 && log.change == KDR_ERROR_INVALID_STATE && log.traced);
  CHECK(hit.geom_id == a);
  kdr_scene_destroy(s);
}

/* Instances (contract v2): a built scene under a transform, hits with inst_id, the rules. */
static void test_instances(void) {
  KdrScene *child = NULL, *parent = NULL, *grand = NULL, *empty = NULL;
  uint32_t own = 0, inst = 0, mirrored = 0, id = 777;
  /* Up by 5 in z; and mirrored in x (onto x in [4, 5]), up by 7: its winding, so ng, turns over. */
  const float up5[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 5};
  const float mirror7[12] = {-1, 0, 0, 5, 0, 1, 0, 0, 0, 0, 1, 7};
  float bad[12];
  KdrRay r = ray(0.25f, 0.75f, -1.0f, 0.0f, 0.0f, 1.0f);
  KdrRay far = ray(4.25f, 0.75f, -1.0f, 0.0f, 0.0f, 1.0f);
  KdrHit hit;
  KdrTraceArgs args = {KDR_TRACE_DEFAULT, 1u};
  KdrSceneInfo info;
  int32_t occ = 7;
  Log log;
  int k;

  CHECK(KDR_CONTRACT_VERSION == 5);
  CHECK_OK(kdr_scene_create(&child));
  CHECK_OK(kdr_scene_create(&parent));
  CHECK_OK(kdr_scene_add_triangles(child, quad_v, 4, 12, quad_i, 2, &id));
  id = 777;
  /* Not built yet. */
  CHECK_ERR(kdr_scene_add_instance(parent, child, up5, &id), KDR_ERROR_INVALID_STATE, "not built");
  CHECK_OK(kdr_scene_build(child, NULL));
  CHECK_ERR(kdr_scene_add_instance(parent, NULL, up5, &id), KDR_ERROR_NULL_POINTER, "child");
  CHECK_ERR(kdr_scene_add_instance(NULL, child, up5, &id), KDR_ERROR_NULL_POINTER, "scene");
  CHECK_ERR(kdr_scene_add_instance(parent, child, NULL, &id), KDR_ERROR_NULL_POINTER, "xfm");
  CHECK_ERR(kdr_scene_add_instance(parent, child, up5, NULL), KDR_ERROR_NULL_POINTER, "out_geom_id");
  CHECK_ERR(kdr_scene_add_instance(parent, parent, up5, &id), KDR_ERROR_INVALID_ARGUMENT, "itself");
  for (k = 0; k < 12; k++) bad[k] = up5[k];
  bad[6] = NAN;
  CHECK_ERR(kdr_scene_add_instance(parent, child, bad, &id), KDR_ERROR_INVALID_ARGUMENT, "xfm");
  bad[6] = 0.0f;
  bad[5] = 0.0f; /* the y row all zero: no inverse */
  CHECK_ERR(kdr_scene_add_instance(parent, child, bad, &id), KDR_ERROR_INVALID_ARGUMENT, "determinant");
  CHECK(id == 777);

  CHECK_OK(kdr_scene_add_triangles(parent, quad2_v, 4, 16, quad_i, 2, &own));
  CHECK_OK(kdr_scene_add_instance(parent, child, up5, &inst));
  CHECK_OK(kdr_scene_add_instance(parent, child, mirror7, &mirrored));
  CHECK(own == 0 && inst == 1 && mirrored == 2);
  CHECK_OK(kdr_scene_build(parent, NULL));
  CHECK_OK(kdr_scene_get_info(parent, &info));
  CHECK(info.instances == 2 && info.triangles == 2);

  /* The own quad (z = 2) is nearer than the instance (z = 5). */
  CHECK_OK(kdr_intersect1(parent, &r, &hit, 0));
  CHECK(hit.geom_id == own && hit.inst_id == KDR_INVALID_ID && hit.t == 3.0f);
  /* Hidden by a mask: the instance's quad, with the child's ids. */
  CHECK_OK(kdr_scene_set_mesh_mask(parent, own, 2u));
  CHECK_OK(kdr_intersect1_args(parent, &r, &hit, &args));
  CHECK(hit.inst_id == inst && hit.geom_id == 0 && hit.prim_id == 1 && hit.t == 6.0f);
  CHECK(hit.ng[2] > 0.0f);
  /* The mirrored one (z = 7): its normal points down. */
  CHECK_OK(kdr_intersect1_args(parent, &far, &hit, &args));
  CHECK(hit.inst_id == mirrored && hit.t == 8.0f && hit.ng[2] < 0.0f);
  /* The whole instance hidden by its mask. */
  CHECK_OK(kdr_scene_set_mesh_mask(parent, inst, 2u));
  CHECK_OK(kdr_intersect1_args(parent, &r, &hit, &args));
  CHECK(hit.geom_id == KDR_INVALID_ID && hit.inst_id == KDR_INVALID_ID);
  CHECK_OK(kdr_scene_set_mesh_mask(parent, inst, 0xFFFFFFFFu));
  {
    KDR_ALIGNED(64) KdrRayPacket16 p;
    KDR_ALIGNED(64) KdrHitPacket16 h;
    int32_t valid[16] = {0};
    int32_t o[16];
    KdrRay rs[2];
    KdrHit hs[2];
    memset(&p, 0, sizeof p);
    p.org_x[3] = 0.25f; p.org_y[3] = 0.75f; p.org_z[3] = -1.0f;
    p.dir_z[3] = 1.0f; p.tfar[3] = INFINITY;
    valid[3] = 1;
    CHECK_OK(kdr_intersect16_args(parent, valid, &p, &h, &args));
    CHECK(h.inst_id[3] == inst && h.t[3] == 6.0f);
    CHECK_OK(kdr_occluded16_args(parent, valid, &p, o, &args));
    CHECK(o[3] == 1);
    rs[0] = r;
    rs[1] = far;
    CHECK_OK(kdr_intersect_stream_args(parent, rs, hs, 2, &args));
    CHECK(hs[0].inst_id == inst && hs[1].inst_id == mirrored);
  }
  CHECK_OK(kdr_scene_set_mesh_mask(parent, own, 0xFFFFFFFFu));

  /* One level deep. */
  CHECK_OK(kdr_scene_create(&grand));
  CHECK_ERR(kdr_scene_add_instance(grand, parent, up5, &id), KDR_ERROR_INVALID_ARGUMENT, "one level");
  kdr_scene_destroy(grand);
  /* An empty built scene instances fine and is never hit. */
  CHECK_OK(kdr_scene_create(&empty));
  CHECK_OK(kdr_scene_build(empty, NULL));

  /* The child rebuilt: the parent refuses until it is built again. */
  CHECK_OK(kdr_scene_build(child, NULL));
  CHECK_ERR(kdr_intersect1(parent, &r, &hit, 0), KDR_ERROR_INVALID_STATE, "instance");
  CHECK_ERR(kdr_occluded1(parent, &r, &occ, 0), KDR_ERROR_INVALID_STATE, "instance");
  CHECK(occ == 7);
  CHECK_OK(kdr_scene_build(parent, NULL));
  CHECK_OK(kdr_intersect1(parent, &r, &hit, 0));
  CHECK(hit.t == 3.0f);
  /* [v4] The child's filter applies in its instances, told the instance and the ray in the
     child's space; setting it is a change of the child. */
  memset(&log, 0, sizeof log);
  log.accept = 1;
  log.reject_prim = 1;
  CHECK_OK(kdr_scene_set_mesh_filter(child, 0, record, &log));
  CHECK_ERR(kdr_intersect1(parent, &r, &hit, 0), KDR_ERROR_INVALID_STATE, "instance");
  CHECK_OK(kdr_scene_build(parent, NULL));
  CHECK_OK(kdr_scene_set_mesh_mask(parent, own, 2u));
  CHECK_OK(kdr_intersect1_args(parent, &r, &hit, &args));
  CHECK(hit.geom_id == KDR_INVALID_ID); /* prim 1, the only triangle r crosses, rejected */
  CHECK(log.count == 1 && log.seen[0].inst_id == inst && log.seen[0].geom_id == 0);
  CHECK(log.seen[0].prim_id == 1 && log.seen[0].t == 6.0f && log.seen[0].ray_index == 0);
  CHECK(log.seen[0].org[0] == 0.25f && log.seen[0].org[2] == -6.0f);
  /* Traced in the child itself, the same filter is told no instance. */
  CHECK_OK(kdr_intersect1(child, &r, &hit, 0));
  CHECK(hit.geom_id == KDR_INVALID_ID && log.count == 2 && log.seen[1].inst_id == KDR_INVALID_ID);
  /* A mask on the child's mesh hides it in the instances too. */
  log.reject_prim = KDR_INVALID_ID;
  CHECK_OK(kdr_intersect1_args(parent, &r, &hit, &args));
  CHECK(hit.inst_id == inst && hit.t == 6.0f);
  CHECK_OK(kdr_scene_set_mesh_mask(child, 0, 2u));
  CHECK_OK(kdr_scene_build(parent, NULL));
  CHECK_OK(kdr_intersect1_args(parent, &r, &hit, &args));
  CHECK(hit.geom_id == KDR_INVALID_ID);
  CHECK_OK(kdr_scene_set_mesh_mask(parent, own, 0xFFFFFFFFu));
  /* The child destroyed: refused to trace and to build (the memory stays valid). */
  kdr_scene_destroy(child);
  CHECK_ERR(kdr_intersect1(parent, &r, &hit, 0), KDR_ERROR_INVALID_STATE, "instance");
  CHECK_ERR(kdr_scene_build(parent, NULL), KDR_ERROR_INVALID_STATE, "not built");
  kdr_scene_destroy(parent);
  kdr_scene_destroy(empty);
}

/* A bumpy grid of n x n quads at stride 16 (a padding float per vertex), in malloc'd arrays. */
enum { GRID = 12, GRID_V = (GRID + 1) * (GRID + 1), GRID_T = 2 * GRID * GRID };

static void grid(float *v, uint32_t *idx, float z) {
  int x, y;
  for (y = 0; y <= GRID; y++)
    for (x = 0; x <= GRID; x++) {
      float *p = v + 4 * (y * (GRID + 1) + x);
      p[0] = (float)x / GRID;
      p[1] = (float)y / GRID;
      p[2] = z + 0.01f * (float)((x * 7 + y * 13) % 5); /* bumps; no libm: see install-test */
      p[3] = -9.0f;
    }
  for (y = 0; y < GRID; y++)
    for (x = 0; x < GRID; x++) {
      uint32_t a = (uint32_t)(y * (GRID + 1) + x), b = a + 1, c = a + GRID + 2, d = a + GRID + 1;
      uint32_t *t = idx + 6 * (y * GRID + x);
      t[0] = a; t[1] = b; t[2] = c; t[3] = a; t[4] = c; t[5] = d;
    }
}

/* Bit for bit the same hit. */
static int identical(const KdrHit *a, const KdrHit *b) {
  return memcmp(&a->t, &b->t, 4) == 0 && memcmp(&a->u, &b->u, 4) == 0 &&
         memcmp(&a->v, &b->v, 4) == 0 && a->prim_id == b->prim_id && a->geom_id == b->geom_id;
}

/* Rays over the grid, through its vertices and edges too (x, y on the 1/GRID lattice). */
static KdrRay grid_ray(int i) {
  float x = (float)(i % 13) / GRID, y = (float)((i * 7) % 13) / GRID;
  if (i % 3 == 1) { x += 0.37f / GRID; y += 0.11f / GRID; }
  return i % 2 ? ray(x, y, 2, 0.01f, -0.02f, -1) : ray(x, y, -1, 0, 0.005f, 1);
}

/* Whether the two scenes give the same hits to rays one at a time, in packets and in streams. */
static int same_hits(const KdrScene *a, const KdrScene *b) {
  enum { N = 64 };
  KdrRay rays[N];
  KdrHit ha[N], hb[N];
  KdrRayPacket16 p;
  KdrHitPacket16 pa, pb;
  int32_t valid[16], oa, ob;
  int i, same = 1;
  for (i = 0; i < N; i++) rays[i] = grid_ray(i);
  for (i = 0; i < N; i++) {
    if (kdr_intersect1(a, &rays[i], &ha[i], 0) != KDR_OK) return 0;
    if (kdr_intersect1(b, &rays[i], &hb[i], 0) != KDR_OK) return 0;
    same &= identical(&ha[i], &hb[i]);
    if (kdr_occluded1(a, &rays[i], &oa, 0) != KDR_OK) return 0;
    if (kdr_occluded1(b, &rays[i], &ob, 0) != KDR_OK) return 0;
    same &= oa == ob;
  }
  for (i = 0; i < 16; i++) {
    valid[i] = -1;
    set_lane(&p, i, &rays[i]);
  }
  if (kdr_intersect16(a, valid, &p, &pa, 0) != KDR_OK) return 0;
  if (kdr_intersect16(b, valid, &p, &pb, 0) != KDR_OK) return 0;
  same &= memcmp(&pa, &pb, sizeof pa) == 0;
  if (kdr_intersect_stream(a, rays, ha, N, 0) != KDR_OK) return 0;
  if (kdr_intersect_stream(b, rays, hb, N, 0) != KDR_OK) return 0;
  for (i = 0; i < N; i++) same &= identical(&ha[i], &hb[i]);
  return same;
}

/* kdr_scene_add_shared_triangles: the caller's arrays read in place, never copied, with the
   hits of a copy on every path; moved through kdr_scene_update_vertices (the same array, then
   another); indices checked again at each build; the bad inputs of kdr_scene_add_triangles. */
static void test_shared_buffers(void) {
  float *v = (float *)malloc(sizeof(float) * 4 * GRID_V);
  float *w = (float *)malloc(sizeof(float) * 4 * GRID_V);
  uint32_t *idx = (uint32_t *)malloc(sizeof(uint32_t) * 3 * GRID_T);
  uint32_t kept;
  KdrScene *copy = NULL, *shared = NULL;
  KdrSceneInfo ci, si;
  uint32_t cid = 99, sid = 99, bad = 77;
  KdrRay r = ray(0.5f, 0.5f, 3, 0, 0, -1);
  KdrHit hit;
  int k;
  grid(v, idx, 0.0f);
  CHECK_OK(kdr_scene_create(&copy));
  CHECK_OK(kdr_scene_create(&shared));
  CHECK_OK(kdr_scene_add_triangles(copy, v, GRID_V, 16, idx, GRID_T, &cid));
  CHECK_OK(kdr_scene_add_shared_triangles(shared, v, GRID_V, 16, idx, GRID_T, &sid));
  CHECK(cid == 0 && sid == 0);

  /* Every structure set: the same hits as the copy, and no mesh bytes. */
  for (k = 1; k <= 3; k++) {
    KdrBuildOptions o;
    kdr_build_options_init(&o);
    o.structures = (uint32_t)k;
    CHECK_OK(kdr_scene_build(copy, &o));
    CHECK_OK(kdr_scene_build(shared, &o));
    CHECK(same_hits(copy, shared));
    CHECK_OK(kdr_scene_get_info(copy, &ci));
    CHECK_OK(kdr_scene_get_info(shared, &si));
    CHECK(ci.triangles == GRID_T && si.triangles == GRID_T);
    CHECK(ci.bytes_total - si.bytes_total == 12 * (uint64_t)(GRID_V + GRID_T));
  }

  /* The caller moves its vertices up by 1 and says so: the shared scene follows. */
  for (k = 0; k < GRID_V; k++) v[4 * k + 2] += 1.0f;
  CHECK_OK(kdr_scene_update_vertices(shared, sid, v, GRID_V, 16));
  CHECK_ERR(kdr_intersect1(shared, &r, &hit, 0), KDR_ERROR_INVALID_STATE, "built");
  CHECK_OK(kdr_scene_update_vertices(copy, cid, v, GRID_V, 16));
  CHECK_OK(kdr_scene_build(shared, NULL));
  CHECK_OK(kdr_scene_build(copy, NULL));
  CHECK_OK(kdr_intersect1(shared, &r, &hit, 0));
  CHECK(hit.geom_id == sid && hit.t > 1.9f && hit.t < 2.1f);
  CHECK(same_hits(copy, shared));

  /* ... then onto another array (tightly packed): the old one is freed and never read again.
     Refit [v5]: both scenes keep their builds' shapes, the same in both. */
  for (k = 0; k < GRID_V; k++) {
    w[3 * k] = v[4 * k];
    w[3 * k + 1] = v[4 * k + 1];
    w[3 * k + 2] = v[4 * k + 2] + 0.5f;
  }
  free(v);
  v = NULL;
  CHECK_ERR(kdr_scene_update_vertices(shared, sid, w, GRID_V - 1, 12), KDR_ERROR_INVALID_ARGUMENT,
            "vertices");
  CHECK_OK(kdr_scene_update_vertices(shared, sid, w, GRID_V, 12));
  CHECK_OK(kdr_scene_update_vertices(copy, cid, w, GRID_V, 12));
  {
    KdrBuildOptions o;
    kdr_build_options_init(&o);
    o.quality = KDR_BUILD_QUALITY_REFIT;
    CHECK_OK(kdr_scene_build(shared, &o));
    CHECK_OK(kdr_scene_build(copy, &o));
  }
  CHECK_OK(kdr_scene_get_info(shared, &si));
  /* A refit where the build before has a wide BVH (not under KDRAY_STRUCTURES=kd). */
  CHECK(si.quality == ((si.structures & KDR_STRUCTURE_WIDE_BVH) ? KDR_BUILD_QUALITY_REFIT
                                                                : KDR_BUILD_QUALITY_FAST));
  CHECK_OK(kdr_intersect1(shared, &r, &hit, 0));
  CHECK(hit.t > 1.4f && hit.t < 1.6f);
  CHECK(same_hits(copy, shared));

  /* Indices are checked when the mesh is added, and again at each build. */
  kept = idx[4];
  idx[4] = GRID_V; /* in triangle 1 */
  CHECK_ERR(kdr_scene_add_shared_triangles(shared, w, GRID_V, 12, idx, GRID_T, &bad),
            KDR_ERROR_INVALID_GEOMETRY, "triangle 1 ");
  CHECK_ERR(kdr_scene_build(shared, NULL), KDR_ERROR_INVALID_GEOMETRY, "triangle 1 ");
  CHECK(strstr(kdr_last_error_message(), "mesh 0") != NULL);
  CHECK_OK(kdr_scene_get_info(shared, &si)); /* a failed build: the scene stays as built */
  idx[4] = kept;
  CHECK_OK(kdr_scene_build(shared, NULL));
  CHECK(same_hits(copy, shared));

  /* The bad inputs of kdr_scene_add_triangles, answered the same way; the id untouched. */
  CHECK_ERR(kdr_scene_add_shared_triangles(shared, NULL, GRID_V, 12, idx, GRID_T, &bad),
            KDR_ERROR_NULL_POINTER, "vertices");
  CHECK_ERR(kdr_scene_add_shared_triangles(shared, w, GRID_V, 12, NULL, GRID_T, &bad),
            KDR_ERROR_NULL_POINTER, "indices");
  CHECK_ERR(kdr_scene_add_shared_triangles(shared, w, GRID_V, 8, idx, GRID_T, &bad),
            KDR_ERROR_INVALID_ARGUMENT, "vertex_stride");
  CHECK_ERR(kdr_scene_add_shared_triangles(shared, w, GRID_V, 14, idx, GRID_T, &bad),
            KDR_ERROR_INVALID_ARGUMENT, "vertex_stride");
  CHECK_ERR(kdr_scene_add_shared_triangles(shared, (const float *)((const char *)w + 1), GRID_V,
                                           12, idx, GRID_T, &bad),
            KDR_ERROR_INVALID_ARGUMENT, "vertices");
  CHECK_ERR(kdr_scene_add_shared_triangles(shared, w, GRID_V, 12, idx, GRID_T, NULL),
            KDR_ERROR_NULL_POINTER, "out_geom_id");
  CHECK_ERR(kdr_scene_add_shared_triangles(NULL, w, GRID_V, 12, idx, GRID_T, &bad),
            KDR_ERROR_NULL_POINTER, "scene");
  CHECK(bad == 77);
  CHECK_OK(kdr_scene_add_shared_triangles(shared, NULL, 0, 12, NULL, 0, &bad));
  CHECK(bad == 1);

  /* Destroyed first, then the arrays freed: nothing reads them after (valgrind). */
  kdr_scene_destroy(shared);
  kdr_scene_destroy(copy);
  free(w);
  free(idx);
}

int main(int argc, char **argv) {
  const char *dir = argc > 1 ? argv[1] : ".";
  test_misc();
  test_errors();
  test_options();
  test_obj(dir);
  test_hits();
  test_packets_and_streams();
  test_offset();
  test_masks_and_filters();
  test_instances();
  test_shared_buffers();
  printf("%d passed, %d failed\n", passed, failed);
  return failed == 0 ? 0 : 1;
}
