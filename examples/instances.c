/* A row of instances of one built scene, each moved and scaled: kdray's instancing.
   Shown in the README; compiled and run by tests/c_api.rs.
   cc -std=c99 examples/instances.c -Iinclude target/release/libkdray.a -lpthread -ldl -lm */
#include <stdio.h>
#include "kdray.h"

int main(void) {
  const float v[] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  const uint32_t idx[] = {0, 1, 2};
  KdrScene *tree = NULL, *forest = NULL;
  uint32_t geom, inst[3];
  int ok = kdr_scene_create(&tree) == KDR_OK && kdr_scene_create(&forest) == KDR_OK &&
           kdr_scene_add_triangles(tree, v, 3, 12, idx, 1, &geom) == KDR_OK &&
           kdr_scene_build(tree, NULL) == KDR_OK; /* the child is built first */
  for (int k = 0; ok && k < 3; k++) {
    const float s = (float)(k + 1); /* scaled by 1, 2, 3 and moved to x = 10 k, z = 5 */
    const float xfm[12] = {s, 0, 0, 10.0f * k, 0, s, 0, 0, 0, 0, s, 5};
    ok = kdr_scene_add_instance(forest, tree, xfm, &inst[k]) == KDR_OK;
  }
  ok = ok && kdr_scene_build(forest, NULL) == KDR_OK;
  for (int k = 0; ok && k < 3; k++) {
    KdrRay ray = {{10.0f * k + 0.25f, 0.25f, 0.0f}, 0.0f, {0.0f, 0.0f, 1.0f}, 1e30f};
    KdrHit hit;
    ok = kdr_intersect1(forest, &ray, &hit, KDR_TRACE_DEFAULT) == KDR_OK && hit.inst_id == inst[k];
    if (ok) printf("instance %u: mesh %u triangle %u at t=%g\n", hit.inst_id, hit.geom_id, hit.prim_id, hit.t);
  }
  if (!ok) fprintf(stderr, "kdray: %s\n", kdr_last_error_message());
  kdr_scene_destroy(forest); /* the instancing scene first: the child must outlive it */
  kdr_scene_destroy(tree);
  return ok ? 0 : 1;
}
