/* The smallest complete kdray program: one triangle, one ray. Shown in the README; compiled and run
   by tests/c_api.rs.
   cc -std=c99 examples/minimal.c -Iinclude target/release/libkdray.a -lpthread -ldl -lm */
#include <stdio.h>
#include "kdray.h"

int main(void) {
  const float vertices[] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  const uint32_t indices[] = {0, 1, 2};
  KdrScene *scene = NULL;
  uint32_t geom = 0;
  if (kdr_scene_create(&scene) != KDR_OK ||
      kdr_scene_add_triangles(scene, vertices, 3, 12, indices, 1, &geom) != KDR_OK ||
      kdr_scene_build(scene, NULL) != KDR_OK) {
    fprintf(stderr, "kdray: %s\n", kdr_last_error_message());
    kdr_scene_destroy(scene);
    return 1;
  }
  KdrRay ray = {{0.25f, 0.25f, -1.0f}, 0.0f, {0.0f, 0.0f, 1.0f}, 1e30f};
  KdrHit hit;
  if (kdr_intersect1(scene, &ray, &hit, KDR_TRACE_DEFAULT) != KDR_OK) {
    fprintf(stderr, "kdray: %s\n", kdr_last_error_message());
    kdr_scene_destroy(scene);
    return 1;
  }
  if (hit.geom_id == KDR_INVALID_ID) {
    printf("miss\n");
  } else {
    printf("hit mesh %u triangle %u at t=%g (u=%g v=%g), isa %s\n", hit.geom_id, hit.prim_id,
           hit.t, hit.u, hit.v, kdr_isa_name());
  }
  kdr_scene_destroy(scene);
  return hit.geom_id == geom ? 0 : 1;
}
