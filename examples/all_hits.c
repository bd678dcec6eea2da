/* Every hit along a ray, and a mesh hidden by a mask: kdray's intersection filters and masks.
   Shown in the README; compiled and run by tests/c_api.rs.
   cc -std=c99 examples/all_hits.c -Iinclude target/release/libkdray.a -lpthread -ldl -lm */
#include <stdio.h>
#include "kdray.h"

/* Records each candidate and rejects it, so the ray goes on through every triangle. A filter may
   see one triangle more than once (a triangle in several cells of the tree): keep a set. */
typedef struct Hits {
  int count;
  uint32_t geom[8];
  float t[8];
} Hits;

static int32_t record_all(void *user, const KdrCandidate *c) {
  Hits *h = (Hits *)user;
  for (int i = 0; i < h->count; i++)
    if (h->geom[i] == c->geom_id && h->t[i] == c->t) return 0;
  if (h->count < 8) {
    h->geom[h->count] = c->geom_id;
    h->t[h->count] = c->t;
    h->count++;
  }
  return 0; /* reject: as if the triangle were not there */
}

int main(void) {
  const uint32_t indices[] = {0, 1, 2};
  KdrScene *scene = NULL;
  Hits hits = {0};
  int ok = kdr_scene_create(&scene) == KDR_OK;
  /* Three triangles at z = 1, 2, 3, one mesh each; mesh 1 is seen only by rays with mask bit 2. */
  for (int k = 0; ok && k < 3; k++) {
    const float z = (float)(k + 1);
    const float v[] = {0, 0, z, 1, 0, z, 0, 1, z};
    uint32_t geom;
    ok = kdr_scene_add_triangles(scene, v, 3, 12, indices, 1, &geom) == KDR_OK &&
         kdr_scene_set_mesh_filter(scene, geom, record_all, &hits) == KDR_OK;
  }
  ok = ok && kdr_scene_set_mesh_mask(scene, 1, 2u) == KDR_OK;
  ok = ok && kdr_scene_build(scene, NULL) == KDR_OK;
  KdrRay ray = {{0.25f, 0.25f, 0.0f}, 0.0f, {0.0f, 0.0f, 1.0f}, 1e30f};
  KdrHit hit;
  KdrTraceArgs camera = {KDR_TRACE_DEFAULT, 1u}; /* mask bit 1: mesh 1 is not there */
  ok = ok && kdr_intersect1_args(scene, &ray, &hit, &camera) == KDR_OK;
  if (!ok) {
    fprintf(stderr, "kdray: %s\n", kdr_last_error_message());
    kdr_scene_destroy(scene);
    return 1;
  }
  if (hit.geom_id == KDR_INVALID_ID)
    printf("closest: none;");
  else
    printf("closest: mesh %u;", hit.geom_id);
  printf(" all hits with mask 1:");
  for (int i = 0; i < hits.count; i++) printf(" mesh %u at t=%g", hits.geom[i], hits.t[i]);
  printf("\n");
  kdr_scene_destroy(scene);
  return hits.count == 2 ? 0 : 1;
}
