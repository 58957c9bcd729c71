/*
 * A consumer of the installed libdsnet (.ci/check-install builds it with CMake and with
 * pkg-config, shared and static, and against the build tree as the reference): the demo body
 * with the demo dynamics through 60 frames of an elbow swing while walking; prints the last
 * frame's vertex 0 and the summed magnitude of the dynamic offsets. Every build must print the
 * same line.
 */
#include "dsnet.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

int main(void) {
    dsnet_model *model = NULL;
    dsnet_character *ch = NULL;
    float betas[2] = {0.5f, -0.2f}, transl[3] = {0.0f, 0.0f, 0.0f};
    float *pose, *vertices, *offsets;
    double total = 0.0;
    size_t J, V, i;
    int frame;

    if (dsnet_version_number() < DSNET_VERSION_NUMBER ||
        dsnet_model_load_demo("demo", NULL, &model) != DSNET_STATUS_OK) {
        fprintf(stderr, "load: %s\n", dsnet_last_error());
        return 1;
    }
    J = dsnet_model_num_joints(model);
    V = dsnet_model_num_vertices(model);
    pose = calloc(3 * J, sizeof *pose);
    vertices = malloc(3 * V * sizeof *vertices);
    offsets = malloc(3 * V * sizeof *offsets);
    if (!pose || !vertices || !offsets || dsnet_character_new(model, betas, 2, &ch) != DSNET_STATUS_OK) return 1;
    for (frame = 0; frame < 60; frame++) {
        pose[3 * 18 + 2] = 0.4f * sinf((float)frame / 6.0f);
        transl[2] = (float)frame / 60.0f;
        if (dsnet_character_step(ch, pose, 3 * J, transl, vertices, 3 * V) != DSNET_STATUS_OK) {
            fprintf(stderr, "step: %s\n", dsnet_last_error());
            return 1;
        }
    }
    if (dsnet_character_get_dynamic_offsets(ch, offsets, 3 * V) != DSNET_STATUS_OK) return 1;
    for (i = 0; i < V; i++)
        total += sqrt((double)offsets[3 * i] * offsets[3 * i] + (double)offsets[3 * i + 1] * offsets[3 * i + 1] +
                      (double)offsets[3 * i + 2] * offsets[3 * i + 2]);
    printf("libdsnet %s, %zu vertices: vertex 0 at (%.6f, %.6f, %.6f) m, sum |offset| %.6f m\n", dsnet_version(), V,
           vertices[0], vertices[1], vertices[2], total);
    dsnet_character_free(ch);
    dsnet_model_free(model);
    free(pose);
    free(vertices);
    free(offsets);
    return total > 0.0 ? 0 : 1; /* the demo dynamics move the soft tissue */
}
