/* Bakes a motion through the C API into a PC2 point cache (Blender's Mesh Cache modifier,
 * 3ds Max, Maya read it), for engine people who do not use Python.
 *
 *   cc -std=c99 -I include examples/bake_pc2.c -L target/release -ldsnet -lm -o bake_pc2
 *   LD_LIBRARY_PATH=target/release ./bake_pc2 walk.pc2 [SECONDS]       # a procedural walk, default 4 s
 *   LD_LIBRARY_PATH=target/release ./bake_pc2 out.pc2 --raw motion.f32  # poses from a raw file
 *
 * The raw file holds float32 frames, each 3 J pose values (axis-angle, root first) and 3
 * translation values (metres), at the model's frame rate (dsnet_model_frame_rate(), 60 fps for
 * the demo); y up. The embedded demo body and demo dynamics are used; frames are baked in chunks
 * of 256 with dsnet_bake_run() (decoding and posing on both cores) and appended to the file;
 * the header's frame count is written at the end.
 */
#include "dsnet.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define CHUNK 256

/* The procedural walk of examples/quickstart.rs without the jump: legs and arms swing once a
 * second, every joint sways a little, forward along +z at 1.2 m/s. */
static void walk(float t, size_t joints, float *pose, float *transl) {
    size_t i;
    float s = sinf(6.2831853f * t);
    for (i = 0; i < 3 * joints; i++) pose[i] = 0.05f * sinf(3.0f * t + 0.9f * (float)i);
    pose[3 * 1 + 0] += 0.5f * s;                /* left_hip */
    pose[3 * 2 + 0] -= 0.5f * s;                /* right_hip */
    pose[3 * 4 + 0] += 0.6f * (0.5f + 0.5f * s); /* knees */
    pose[3 * 5 + 0] += 0.6f * (0.5f - 0.5f * s);
    pose[3 * 16 + 0] -= 0.4f * s;               /* shoulders counter-swing */
    pose[3 * 17 + 0] += 0.4f * s;
    pose[3 * 18 + 1] -= 0.3f;                   /* elbows bent */
    pose[3 * 19 + 1] += 0.3f;
    transl[0] = 0.0f;
    transl[1] = 0.0f;
    transl[2] = 1.2f * t;
}

static int write_header(FILE *f, int32_t vertices, int32_t frames) {
    /* PC2, little-endian (the machines libdsnet runs on are): magic, version, counts, start, sampling. */
    int32_t version = 1;
    float start = 0.0f, sampling = 1.0f;
    return fwrite("POINTCACHE2", 1, 12, f) == 12 && fwrite(&version, 4, 1, f) == 1 &&
           fwrite(&vertices, 4, 1, f) == 1 && fwrite(&start, 4, 1, f) == 1 &&
           fwrite(&sampling, 4, 1, f) == 1 && fwrite(&frames, 4, 1, f) == 1;
}

int main(int argc, char **argv) {
    dsnet_model_params params = dsnet_model_default_params();
    dsnet_model *model = NULL;
    dsnet_bake *bake = NULL;
    FILE *out, *raw = NULL;
    float *poses, *transls, *vertices, *offsets;
    float seconds = 4.0f, fps;
    size_t J, V, total, done = 0, f;
    float betas[2] = {0.8f, -0.4f};

    if (argc < 2) {
        fprintf(stderr, "usage: %s OUT.pc2 [SECONDS | --raw FILE]\n", argv[0]);
        return 2;
    }
    params.threads = 2; /* decoding and posing of a chunk's frames on both cores */
    if (dsnet_model_load_demo("demo", &params, &model) != DSNET_STATUS_OK) {
        fprintf(stderr, "load: %s\n", dsnet_last_error());
        return 1;
    }
    J = dsnet_model_num_joints(model);
    V = dsnet_model_num_vertices(model);
    fps = (float)dsnet_model_frame_rate(model);
    if (argc == 4 && strcmp(argv[2], "--raw") == 0) {
        long bytes;
        raw = fopen(argv[3], "rb");
        if (!raw || fseek(raw, 0, SEEK_END) != 0 || (bytes = ftell(raw)) < 0 || fseek(raw, 0, SEEK_SET) != 0) {
            fprintf(stderr, "cannot read %s\n", argv[3]);
            return 1;
        }
        if ((size_t)bytes % (4 * (3 * J + 3)) != 0) {
            fprintf(stderr, "%s: %ld bytes is not a whole number of frames of %zu floats\n", argv[3], bytes, 3 * J + 3);
            return 1;
        }
        total = (size_t)bytes / (4 * (3 * J + 3));
    } else {
        if (argc == 3) seconds = (float)atof(argv[2]);
        if (!(seconds > 0.0f)) {
            fprintf(stderr, "SECONDS must be > 0\n");
            return 2;
        }
        total = (size_t)(seconds * fps);
    }
    poses = malloc(CHUNK * 3 * J * sizeof *poses);
    transls = malloc(CHUNK * 3 * sizeof *transls);
    vertices = malloc((size_t)CHUNK * 3 * V * sizeof *vertices);
    offsets = malloc((size_t)CHUNK * 3 * V * sizeof *offsets);
    out = fopen(argv[1], "wb");
    if (!poses || !transls || !vertices || !offsets || !out || !write_header(out, (int32_t)V, 0)) {
        fprintf(stderr, "out of memory or cannot write %s\n", argv[1]);
        return 1;
    }
    if (dsnet_bake_new(model, betas, 2, 1.0f, CHUNK, &bake) != DSNET_STATUS_OK) {
        fprintf(stderr, "dsnet_bake_new: %s\n", dsnet_last_error());
        return 1;
    }
    while (done < total) {
        size_t n = total - done < CHUNK ? total - done : CHUNK;
        for (f = 0; f < n; f++) {
            if (raw) {
                float frame[3 * 64 + 3];
                size_t w = 3 * J + 3;
                if (w > sizeof frame / sizeof *frame || fread(frame, 4, w, raw) != w) {
                    fprintf(stderr, "%s: short read\n", argv[3]);
                    return 1;
                }
                memcpy(poses + f * 3 * J, frame, 3 * J * sizeof *frame);
                memcpy(transls + 3 * f, frame + 3 * J, 3 * sizeof *frame);
            } else {
                walk((float)(done + f) / fps, J, poses + f * 3 * J, transls + 3 * f);
            }
        }
        if (dsnet_bake_run(bake, poses, n * 3 * J, transls, n * 3, n, vertices, n * 3 * V, offsets, n * 3 * V,
                           NULL, 0) != DSNET_STATUS_OK) {
            fprintf(stderr, "dsnet_bake_run: %s\n", dsnet_last_error());
            return 1;
        }
        if (fwrite(vertices, sizeof *vertices, n * 3 * V, out) != n * 3 * V) {
            fprintf(stderr, "cannot write %s\n", argv[1]);
            return 1;
        }
        done += n;
    }
    /* The frame count, now that it is known. */
    if (fseek(out, 0, SEEK_SET) != 0 || !write_header(out, (int32_t)V, (int32_t)done) || fclose(out) != 0) {
        fprintf(stderr, "cannot finish %s\n", argv[1]);
        return 1;
    }
    printf("wrote %zu frames of %zu vertices (%.0f fps, y up, metres) to %s\n", done, V, fps, argv[1]);
    if (raw) fclose(raw);
    dsnet_bake_free(bake);
    dsnet_model_free(model);
    free(poses);
    free(transls);
    free(vertices);
    free(offsets);
    return 0;
}
