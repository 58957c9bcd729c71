/*
 * C test of libdsnet's C API (include/dsnet.h), compiled with the system C compiler against the
 * built shared library and run by tests/capi/capi_c.rs.
 *
 * Usage: test_dsnet FIXTURES_DIR DATA_DIR
 *   FIXTURES_DIR  tests/fixtures: body_small.body.safetensors, research_small.body.safetensors,
 *                 research_small.dsnet.safetensors, keras_small.dsnet.safetensors
 *   DATA_DIR      the golden cases, flattened by tests/capi/capi_c.rs to little-endian f32 (the
 *                 references are float64, rounded to f32; Keras float32):
 *     body_small.cases.bin  "DSNC" u32 n V J B, then per case betas[B] pose[3J] transl[3]
 *                           vertices[3V] joints[3J] (smplx)
 *     research_small.bin    "DSNR" u32 frames V J B Z first, then betas[B] poses[frames*3J]
 *                           transl[frames*3], then for frames first..: vertices[3V] and latents[Z]
 *                           (the research code's dynamics followed by smplx)
 *     keras_small.bin       "DSNK" u32 sequences frames in out, then inputs, outputs (Keras)
 *
 * Prints one line per failed check and a summary; exits 0 only if every check passed.
 */
#include "dsnet.h"

#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"

static float max_abs_diff(const float *a, const float *b, size_t n) {
    float m = 0.0f;
    size_t i;
    for (i = 0; i < n; i++) {
        float d = fabsf(a[i] - b[i]);
        if (d > m || d != d) m = d != d ? INFINITY : d;
    }
    return m;
}

static int all_equal(const float *a, float value, size_t n) {
    size_t i;
    for (i = 0; i < n; i++)
        if (a[i] != value) return 0;
    return 1;
}

static void *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    void *data;
    long n;
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    n = ftell(f);
    fseek(f, 0, SEEK_SET);
    data = malloc((size_t)n);
    if (data && fread(data, 1, (size_t)n, f) != (size_t)n) {
        free(data);
        data = NULL;
    }
    fclose(f);
    *len = (size_t)n;
    return data;
}

static void test_version_and_status(void) {
    char buf[8];
    size_t n;
    CHECK(strcmp(dsnet_version(), DSNET_VERSION_STRING) == 0);
    CHECK(dsnet_version_number() == DSNET_VERSION_NUMBER);
    CHECK(DSNET_VERSION_NUMBER ==
          DSNET_VERSION_MAJOR * 10000 + DSNET_VERSION_MINOR * 100 + DSNET_VERSION_PATCH);
    CHECK(DSNET_STATUS_OK == 0);
    CHECK(strcmp(dsnet_status_str(DSNET_STATUS_OK), "ok") == 0);
    CHECK(strcmp(dsnet_status_str(DSNET_STATUS_WRONG_LENGTH), "wrong length") == 0);
    CHECK(strcmp(dsnet_status_name(DSNET_STATUS_BUFFER_TOO_SMALL), "DSNET_STATUS_BUFFER_TOO_SMALL") == 0);
    CHECK(strcmp(dsnet_status_name(DSNET_STATUS_PANIC), "DSNET_STATUS_PANIC") == 0);
    CHECK(strcmp(dsnet_status_str(12345), "unknown status") == 0);
    CHECK(strcmp(dsnet_status_name(-1), "DSNET_STATUS_UNKNOWN") == 0);
    /* No call has failed on this thread yet. */
    CHECK(strcmp(dsnet_last_error(), "") == 0);
    CHECK(dsnet_last_error_copy(NULL, 0) == 0);

    /* Copy variant: snprintf semantics, never changes the last error. */
    CHECK_STATUS(dsnet_model_load(NULL, NULL, NULL), DSNET_STATUS_NULL_POINTER, "out_model is NULL");
    n = dsnet_last_error_copy(NULL, 0);
    CHECK(n == strlen("out_model is NULL"));
    CHECK(dsnet_last_error_copy(buf, sizeof buf) == n);
    CHECK(strcmp(buf, "out_mod") == 0);
    CHECK(strcmp(dsnet_last_error(), "out_model is NULL") == 0);
}

/* dsnet_model_params as a caller compiled against the first header has it. */
typedef struct {
    size_t struct_size;
    int isa;
} params_v1;

/* dsnet_model_params as a caller compiled against a newer header might have it. */
typedef struct {
    dsnet_model_params known;
    int future_field;
    int future_field2;
    size_t future_field3;
} params_newer;

static void test_params(void) {
    dsnet_model_params p = dsnet_model_default_params(), got;
    params_v1 v1;
    params_newer newer;
    dsnet_model *m = NULL;
    CHECK(p.struct_size == sizeof(dsnet_model_params));
    CHECK(p.isa == DSNET_ISA_AUTO);
    CHECK(p.pose_blend_shapes == DSNET_WEIGHT_STORAGE_AS_STORED);
    CHECK(p.dense_weights == DSNET_WEIGHT_STORAGE_AS_STORED);
    CHECK(p.decoder_compute == DSNET_DECODER_COMPUTE_F32);
    CHECK(p.threads == 0);
    /* Stable enumerator values. */
    CHECK(DSNET_WEIGHT_STORAGE_F32 == 1 && DSNET_WEIGHT_STORAGE_F16 == 2 && DSNET_WEIGHT_STORAGE_BF16 == 3);
    CHECK(DSNET_DECODER_COMPUTE_BF16 == 1 && DSNET_ISA_SCALAR == 1 && DSNET_ISA_AVX512 == 3);

    p.struct_size = 4;
    CHECK_STATUS(dsnet_model_load(NULL, &p, &m), DSNET_STATUS_INVALID_ARGUMENT, "struct_size is 4");
    CHECK(m == NULL);
    p = dsnet_model_default_params();
    p.struct_size = sizeof(dsnet_model_params) - 2; /* cuts the last field */
    CHECK_STATUS(dsnet_model_load(NULL, &p, &m), DSNET_STATUS_INVALID_ARGUMENT, "ends inside field reserved1");
    p = dsnet_model_default_params();
    p.parallel_step = 2;
    CHECK_STATUS(dsnet_model_load(NULL, &p, &m), DSNET_STATUS_INVALID_ARGUMENT, "parallel_step is 2");
    CHECK(m == NULL);
    p = dsnet_model_default_params();
    p.isa = 99;
    CHECK_STATUS(dsnet_model_load(NULL, &p, &m), DSNET_STATUS_INVALID_ARGUMENT, "isa");
    p = dsnet_model_default_params();
    p.pose_blend_shapes = 9;
    CHECK_STATUS(dsnet_model_load(NULL, &p, &m), DSNET_STATUS_INVALID_ARGUMENT, "pose_blend_shapes is 9");
    p = dsnet_model_default_params();
    p.decoder_compute = -3;
    CHECK_STATUS(dsnet_model_load(NULL, &p, &m), DSNET_STATUS_INVALID_ARGUMENT, "decoder_compute is -3");
    p = dsnet_model_default_params();
    p.threads = DSNET_MAX_THREADS + 1; /* refused at once, before any thread starts */
    CHECK_STATUS(dsnet_model_load(NULL, &p, &m), DSNET_STATUS_INVALID_ARGUMENT, "DSNET_MAX_THREADS");
    CHECK(m == NULL && DSNET_MAX_THREADS == 256);

    /* Every option set: the model reports what it was given. */
    p = dsnet_model_default_params();
    p.isa = DSNET_ISA_SCALAR;
    p.pose_blend_shapes = DSNET_WEIGHT_STORAGE_F32;
    p.dense_weights = DSNET_WEIGHT_STORAGE_BF16;
    p.decoder_compute = DSNET_DECODER_COMPUTE_BF16;
    p.threads = 2;
    CHECK_OK(dsnet_model_load(NULL, &p, &m));
    CHECK(m != NULL && strcmp(dsnet_model_isa(m), "scalar") == 0);
    CHECK(dsnet_model_pose_blend_shapes_storage(m) == DSNET_WEIGHT_STORAGE_F32);
    got = dsnet_model_default_params();
    CHECK_OK(dsnet_model_get_params(m, &got));
    CHECK(got.struct_size == sizeof got && got.isa == DSNET_ISA_SCALAR);
    CHECK(got.dense_weights == DSNET_WEIGHT_STORAGE_BF16 && got.decoder_compute == DSNET_DECODER_COMPUTE_BF16);
    CHECK(got.threads == 2 && got.pose_blend_shapes == DSNET_WEIGHT_STORAGE_F32);
    dsnet_model_free(m);
    m = NULL;

    /* An older caller: the first struct; the new fields take their defaults. */
    memset(&v1, 0x55, sizeof v1); /* its padding is garbage */
    v1.struct_size = sizeof v1;
    v1.isa = DSNET_ISA_SCALAR;
    CHECK_OK(dsnet_model_load(NULL, (const dsnet_model_params *)(const void *)&v1, &m));
    got = dsnet_model_default_params();
    CHECK_OK(dsnet_model_get_params(m, &got));
    CHECK(got.isa == DSNET_ISA_SCALAR && got.threads == 0 && got.decoder_compute == DSNET_DECODER_COMPUTE_F32);
    /* ... and reading them back into the old struct writes only what it holds. */
    memset(&v1, 0, sizeof v1);
    v1.struct_size = sizeof v1;
    CHECK_OK(dsnet_model_get_params(m, (dsnet_model_params *)(void *)&v1));
    CHECK(v1.struct_size == sizeof v1 && v1.isa == DSNET_ISA_SCALAR);
    dsnet_model_free(m);
    m = NULL;

    /* A newer caller: accepted while the fields this library does not know are zero. */
    memset(&newer, 0, sizeof newer);
    newer.known = dsnet_model_default_params();
    newer.known.struct_size = sizeof newer;
    newer.known.isa = DSNET_ISA_SCALAR;
    CHECK_OK(dsnet_model_load(NULL, &newer.known, &m));
    CHECK(m != NULL && strcmp(dsnet_model_isa(m), "scalar") == 0);
    dsnet_model_free(m);
    m = NULL;
    newer.future_field2 = 1;
    CHECK_STATUS(dsnet_model_load(NULL, &newer.known, &m), DSNET_STATUS_INVALID_ARGUMENT, "is not zero");
    CHECK(m == NULL);
    CHECK(strstr(dsnet_last_error(), "struct_size is") != NULL);
}

static void test_demo_body(void) {
    dsnet_model *m = NULL;
    dsnet_character *c = NULL;
    size_t v, j, f;
    uint32_t *faces;
    int32_t parents[24];
    float *verts, *normals;
    float pose[72], transl[3] = {0.1f, 0.2f, 0.3f};
    size_t i;

    CHECK_OK(dsnet_model_load(NULL, NULL, &m));
    if (!m) return;
    v = dsnet_model_num_vertices(m);
    j = dsnet_model_num_joints(m);
    f = dsnet_model_num_faces(m);
    CHECK(v == 6890);
    CHECK(j == 24);
    CHECK(f == 13776);
    CHECK(dsnet_model_num_betas(m) == 10);
    CHECK(strcmp(dsnet_model_joint_name(m, 0), "pelvis") == 0);
    CHECK(dsnet_model_joint_name(m, 24) == NULL);
    CHECK_OK(dsnet_model_joint_parents(m, parents, 24));
    CHECK(parents[0] == -1);
    for (i = 1; i < 24; i++) CHECK(parents[i] >= 0 && (size_t)parents[i] < i);

    faces = (uint32_t *)malloc(3 * f * sizeof(uint32_t));
    CHECK_STATUS(dsnet_model_faces(m, faces, 3 * f - 1), DSNET_STATUS_BUFFER_TOO_SMALL, "41328 needed");
    CHECK_OK(dsnet_model_faces(m, faces, 3 * f));
    for (i = 0; i < 3 * f; i++)
        if (faces[i] >= v) break;
    CHECK(i == 3 * f);
    free(faces);

    CHECK_OK(dsnet_character_new(m, NULL, 0, &c));
    verts = (float *)malloc(3 * v * sizeof(float));
    normals = (float *)malloc(3 * v * sizeof(float));
    for (i = 0; i < 72; i++) pose[i] = 0.05f * (float)((int)(i % 7) - 3);
    CHECK_OK(dsnet_character_step(c, pose, 72, transl, verts, 3 * v));
    CHECK_OK(dsnet_character_get_normals(c, normals, 3 * v));
    {
        float worst = 0.0f;
        for (i = 0; i < v; i++) {
            float *n3 = normals + 3 * i;
            float len = sqrtf(n3[0] * n3[0] + n3[1] * n3[1] + n3[2] * n3[2]);
            if (fabsf(len - 1.0f) > worst) worst = fabsf(len - 1.0f);
        }
        CHECK(worst < 1e-5f); /* unit length up to f32 rounding */
    }
    free(verts);
    free(normals);
    dsnet_character_free(c);
    dsnet_model_free(m);
}

typedef struct {
    uint32_t n, v, j, b;
    float *data;
} cases_t;

static float *case_part(const cases_t *k, uint32_t i, int part) {
    size_t per = k->b + 3 * k->j + 3 + 3 * k->v + 3 * k->j;
    float *base = k->data + i * per;
    switch (part) {
    case 0: return base;                                             /* betas */
    case 1: return base + k->b;                                      /* pose */
    case 2: return base + k->b + 3 * k->j;                           /* transl */
    case 3: return base + k->b + 3 * k->j + 3;                       /* vertices */
    default: return base + k->b + 3 * k->j + 3 + 3 * k->v;           /* joints */
    }
}

static const char *join(const char *dir, const char *name) {
    static char buf[8][4096];
    static int next = 0;
    char *b = buf[next++ % 8];
    snprintf(b, sizeof buf[0], "%s/%s", dir, name);
    return b;
}

static int load_cases(const char *path, cases_t *k) {
    size_t len;
    unsigned char *bytes = (unsigned char *)read_file(path, &len);
    if (!bytes || len < 20 || memcmp(bytes, "DSNC", 4) != 0) return 0;
    memcpy(&k->n, bytes + 4, 4);
    memcpy(&k->v, bytes + 8, 4);
    memcpy(&k->j, bytes + 12, 4);
    memcpy(&k->b, bytes + 16, 4);
    k->data = (float *)malloc(len - 20);
    memcpy(k->data, bytes + 20, len - 20);
    free(bytes);
    return (len - 20) == (size_t)k->n * (k->b + 6 * k->j + 3 + 3 * k->v) * sizeof(float);
}

/* Parity with the smplx float64 reference through the C API, 1e-5 m (the bound). */
static void test_parity(dsnet_model *m, const cases_t *k) {
    uint32_t i;
    float *verts = (float *)malloc(3 * k->v * sizeof(float));
    float *joints = (float *)malloc(3 * k->j * sizeof(float));
    float worst_v = 0.0f, worst_j = 0.0f;
    for (i = 0; i < k->n; i++) {
        dsnet_character *c = NULL;
        float dv, dj;
        CHECK_OK(dsnet_character_new(m, case_part(k, i, 0), k->b, &c));
        if (!c) continue;
        CHECK_OK(dsnet_character_step(c, case_part(k, i, 1), 3 * k->j, case_part(k, i, 2), verts,
                                      3 * k->v));
        CHECK_OK(dsnet_character_get_joints(c, joints, 3 * k->j));
        dv = max_abs_diff(verts, case_part(k, i, 3), 3 * k->v);
        dj = max_abs_diff(joints, case_part(k, i, 4), 3 * k->j);
        if (dv > worst_v) worst_v = dv;
        if (dj > worst_j) worst_j = dj;
        CHECK(dv <= 1e-5f);
        CHECK(dj <= 1e-5f);
        /* The getter returns what step wrote. */
        {
            float *again = (float *)malloc(3 * k->v * sizeof(float));
            CHECK_OK(dsnet_character_get_vertices(c, again, 3 * k->v));
            CHECK(memcmp(again, verts, 3 * k->v * sizeof(float)) == 0);
            free(again);
        }
        dsnet_character_free(c);
    }
    printf("parity over %u cases: max vertex error %.3g m, max joint error %.3g m\n", k->n,
           (double)worst_v, (double)worst_j);
    free(verts);
    free(joints);
}

/* The skinning transforms map rest-pose points to posed points: T_j applied to rest joint j gives
 * posed joint j; their rotation parts are orthonormal; their last row is 0 0 0 1. */
static void test_skinning_transforms(dsnet_model *m, const cases_t *k) {
    dsnet_character *c = NULL;
    size_t j = k->j, v = k->v, i;
    float *t = (float *)malloc(16 * j * sizeof(float));
    float *joints = (float *)malloc(3 * j * sizeof(float));
    float *rest = (float *)malloc(3 * j * sizeof(float));
    float *offsets = (float *)malloc(3 * v * sizeof(float));
    float *tmpl = (float *)malloc(3 * v * sizeof(float));
    float worst_joint = 0.0f, worst_ortho = 0.0f;
    CHECK_OK(dsnet_character_new(m, case_part(k, 3, 0), k->b, &c));
    CHECK_OK(dsnet_character_step(c, case_part(k, 3, 1), 3 * j, case_part(k, 3, 2), NULL, 0));
    CHECK_STATUS(dsnet_character_get_skinning_transforms(c, t, 16 * j - 1),
                 DSNET_STATUS_BUFFER_TOO_SMALL, "384 needed");
    CHECK_OK(dsnet_character_get_skinning_transforms(c, t, 16 * j));
    CHECK_OK(dsnet_character_get_joints(c, joints, 3 * j));
    CHECK_OK(dsnet_character_get_rest_joints(c, rest, 3 * j));
    CHECK_OK(dsnet_character_get_rest_offsets(c, offsets, 3 * v));
    CHECK_OK(dsnet_character_get_shaped_template(c, tmpl, 3 * v));
    CHECK(max_abs_diff(joints, case_part(k, 3, 4), 3 * j) <= 1e-5f);
    CHECK(!all_equal(offsets, 0.0f, 3 * v)); /* a non-zero pose has pose correctives */
    for (i = 0; i < j; i++) {
        const float *r = t + 16 * i, *p = rest + 3 * i;
        int a, b;
        CHECK(r[12] == 0.0f && r[13] == 0.0f && r[14] == 0.0f && r[15] == 1.0f);
        for (a = 0; a < 3; a++) {
            float posed = r[4 * a] * p[0] + r[4 * a + 1] * p[1] + r[4 * a + 2] * p[2] + r[4 * a + 3];
            float e = fabsf(posed - joints[3 * i + a]);
            if (e > worst_joint) worst_joint = e;
            for (b = 0; b < 3; b++) {
                float dot = r[a] * r[b] + r[4 + a] * r[4 + b] + r[8 + a] * r[8 + b];
                float e2 = fabsf(dot - (a == b ? 1.0f : 0.0f));
                if (e2 > worst_ortho) worst_ortho = e2;
            }
        }
    }
    CHECK(worst_joint < 1e-5f); /* f32 rounding of a 4x4 product at metre scale */
    CHECK(worst_ortho < 1e-5f);
    dsnet_character_free(c);
    free(t);
    free(joints);
    free(rest);
    free(offsets);
    free(tmpl);
}

/* Bad input: typed errors, messages naming the problem, nothing written, state unchanged. */
static void test_bad_input(dsnet_model *m, const cases_t *k) {
    dsnet_character *c = NULL, *c2 = NULL;
    size_t v = k->v, j = k->j;
    float *before = (float *)malloc(3 * v * sizeof(float));
    float *after = (float *)malloc(3 * v * sizeof(float));
    float *out = (float *)malloc(3 * v * sizeof(float));
    float pose[72], transl[3] = {0, 0, 0}, betas[11];
    dsnet_model *bad = (dsnet_model *)&k; /* never used: only checks that out-pointers stay untouched */
    size_t i;

    CHECK_OK(dsnet_character_new(m, case_part(k, 4, 0), k->b, &c));
    CHECK_OK(dsnet_character_step(c, case_part(k, 4, 1), 3 * j, case_part(k, 4, 2), NULL, 0));
    CHECK_OK(dsnet_character_get_vertices(c, before, 3 * v));

    memcpy(pose, case_part(k, 5, 1), sizeof pose);
    pose[7] = NAN;
    for (i = 0; i < 3 * v; i++) out[i] = -7.0f;
    CHECK_STATUS(dsnet_character_step(c, pose, 72, transl, out, 3 * v), DSNET_STATUS_NON_FINITE,
                 "pose: value 7");
    pose[7] = INFINITY;
    CHECK_STATUS(dsnet_character_step(c, pose, 72, transl, out, 3 * v), DSNET_STATUS_NON_FINITE, "pose");
    pose[7] = 0.0f;
    CHECK_STATUS(dsnet_character_step(c, pose, 71, transl, out, 3 * v), DSNET_STATUS_WRONG_LENGTH,
                 "expected 72 values, got 71");
    CHECK_STATUS(dsnet_character_step(c, pose, 72, transl, out, 3 * v - 1),
                 DSNET_STATUS_BUFFER_TOO_SMALL, "1716 needed");
    CHECK_STATUS(dsnet_character_step(c, NULL, 72, transl, out, 3 * v), DSNET_STATUS_NULL_POINTER, "pose");
    CHECK_STATUS(dsnet_character_step(c, pose, 72, NULL, out, 3 * v), DSNET_STATUS_NULL_POINTER, "transl");
    CHECK_STATUS(dsnet_character_step(NULL, pose, 72, transl, out, 3 * v), DSNET_STATUS_NULL_POINTER,
                 "character");
    CHECK_STATUS(dsnet_character_step(c, pose, 72, transl, NULL, 3 * v), DSNET_STATUS_NULL_POINTER,
                 "out_vertices");
    /* Output overlapping an input. */
    CHECK_STATUS(dsnet_character_step(c, out, 72, transl, out, 3 * v), DSNET_STATUS_INVALID_ARGUMENT,
                 "overlap");
    CHECK(all_equal(out, -7.0f, 3 * v)); /* nothing written by any failed call */
    transl[1] = NAN;
    CHECK_STATUS(dsnet_character_step(c, pose, 72, transl, out, 3 * v), DSNET_STATUS_NON_FINITE, "transl");
    transl[1] = 0.0f;
    CHECK(dsnet_character_frame_index(c) == 1);
    CHECK_OK(dsnet_character_get_vertices(c, after, 3 * v));
    CHECK(memcmp(before, after, 3 * v * sizeof(float)) == 0); /* state unchanged */

    /* Betas: too many, non-finite; the character keeps its shape. */
    for (i = 0; i < 11; i++) betas[i] = 0.1f;
    CHECK_STATUS(dsnet_character_set_betas(c, betas, 11), DSNET_STATUS_WRONG_LENGTH, "10");
    betas[3] = NAN;
    CHECK_STATUS(dsnet_character_set_betas(c, betas, 10), DSNET_STATUS_NON_FINITE, "betas");
    CHECK_STATUS(dsnet_character_new(m, betas, 10, &c2), DSNET_STATUS_NON_FINITE, "betas");
    CHECK(c2 == NULL);
    CHECK_STATUS(dsnet_character_new(m, NULL, 3, &c2), DSNET_STATUS_NULL_POINTER, "betas");
    CHECK_STATUS(dsnet_character_new(NULL, NULL, 0, &c2), DSNET_STATUS_NULL_POINTER, "model");
    CHECK(c2 == NULL);
    CHECK_OK(dsnet_character_step(c, case_part(k, 4, 1), 3 * j, case_part(k, 4, 2), after, 3 * v));
    CHECK(memcmp(before, after, 3 * v * sizeof(float)) == 0); /* same shape, same pose */

    /* Getters: NULL buffers and handles. */
    CHECK_STATUS(dsnet_character_get_joints(c, NULL, 72), DSNET_STATUS_NULL_POINTER, "out_joints");
    CHECK_STATUS(dsnet_character_get_joints(NULL, out, 72), DSNET_STATUS_NULL_POINTER, "character");
    CHECK_STATUS(dsnet_character_get_normals(c, out, 10), DSNET_STATUS_BUFFER_TOO_SMALL, "1716 needed");
    CHECK_STATUS(dsnet_character_reset(NULL), DSNET_STATUS_NULL_POINTER, "character");
    CHECK(dsnet_model_num_vertices(NULL) == 0);
    CHECK(dsnet_character_frame_index(NULL) == 0);

    /* Loading: missing file, garbage, truncated, NULL bytes; out-pointer untouched. */
    CHECK_STATUS(dsnet_model_load("/nonexistent/x.body.safetensors", NULL, &bad), DSNET_STATUS_IO,
                 "/nonexistent/x.body.safetensors");
    CHECK(bad == (dsnet_model *)&k);
    CHECK_STATUS(dsnet_model_load("", NULL, &bad), DSNET_STATUS_INVALID_ARGUMENT, "empty");
    {
        static const unsigned char garbage[] = "this is not a safetensors file at all";
        CHECK_STATUS(dsnet_model_load_from_memory(garbage, sizeof garbage, NULL, &bad),
                     DSNET_STATUS_MALFORMED_FILE, NULL);
        CHECK_STATUS(dsnet_model_load_from_memory(NULL, 10, NULL, &bad), DSNET_STATUS_NULL_POINTER,
                     "body_bytes");
        CHECK_STATUS(dsnet_model_load_from_memory(garbage, 3, NULL, &bad), DSNET_STATUS_MALFORMED_FILE,
                     "8-byte");
    }
    CHECK(bad == (dsnet_model *)&k);

    /* reset keeps the outputs and betas, restarts the frame count. */
    CHECK_OK(dsnet_character_reset(c));
    CHECK(dsnet_character_frame_index(c) == 0);
    CHECK_OK(dsnet_character_get_vertices(c, after, 3 * v));
    CHECK(memcmp(before, after, 3 * v * sizeof(float)) == 0);

    /* Free functions accept NULL. */
    dsnet_character_free(NULL);
    dsnet_model_free(NULL);
    dsnet_character_free(c);
    free(before);
    free(after);
    free(out);
}

/* A character outlives its model handle; a clone is independent of its original. */
static void test_lifetimes(const char *body_path, const cases_t *k) {
    dsnet_model *m = NULL;
    dsnet_character *c = NULL, *copy = NULL;
    float *a = (float *)malloc(3 * k->v * sizeof(float));
    float *b = (float *)malloc(3 * k->v * sizeof(float));
    CHECK_OK(dsnet_model_load(body_path, NULL, &m));
    CHECK_OK(dsnet_character_new(m, case_part(k, 1, 0), k->b, &c));
    dsnet_model_free(m); /* the character keeps the model alive */
    CHECK_OK(dsnet_character_step(c, case_part(k, 1, 1), 3 * k->j, case_part(k, 1, 2), a, 3 * k->v));
    CHECK(max_abs_diff(a, case_part(k, 1, 3), 3 * k->v) <= 1e-5f);
    CHECK_OK(dsnet_character_clone(c, &copy));
    CHECK_OK(dsnet_character_step(c, case_part(k, 2, 1), 3 * k->j, case_part(k, 2, 2), NULL, 0));
    CHECK_OK(dsnet_character_get_vertices(copy, b, 3 * k->v));
    CHECK(memcmp(a, b, 3 * k->v * sizeof(float)) == 0); /* the copy still shows case 1 */
    dsnet_character_free(c);
    CHECK_OK(dsnet_character_step(copy, case_part(k, 1, 1), 3 * k->j, case_part(k, 1, 2), b, 3 * k->v));
    CHECK(memcmp(a, b, 3 * k->v * sizeof(float)) == 0);
    dsnet_character_free(copy);
    free(a);
    free(b);
}

/* One model shared by threads, each stepping its own characters: same results as one thread. */
typedef struct {
    dsnet_model *model;
    const cases_t *cases;
    int failed;
} thread_arg;

static void *thread_main(void *p) {
    thread_arg *arg = (thread_arg *)p;
    const cases_t *k = arg->cases;
    float *verts = (float *)malloc(3 * k->v * sizeof(float));
    int round;
    uint32_t i;
    for (round = 0; round < 20; round++) {
        for (i = 0; i < k->n; i++) {
            dsnet_character *c = NULL;
            if (dsnet_character_new(arg->model, case_part(k, i, 0), k->b, &c) != DSNET_STATUS_OK ||
                dsnet_character_step(c, case_part(k, i, 1), 3 * k->j, case_part(k, i, 2), verts,
                                     3 * k->v) != DSNET_STATUS_OK ||
                max_abs_diff(verts, case_part(k, i, 3), 3 * k->v) > 1e-5f)
                arg->failed = 1;
            dsnet_character_free(c);
        }
        /* Errors are per thread: a failure here must not disturb other threads' messages. */
        if (dsnet_character_step(NULL, NULL, 0, NULL, NULL, 0) != DSNET_STATUS_NULL_POINTER ||
            strstr(dsnet_last_error(), "NULL") == NULL)
            arg->failed = 1;
    }
    free(verts);
    return NULL;
}

static void test_threads(dsnet_model *m, const cases_t *k) {
    pthread_t threads[4];
    thread_arg args[4];
    int i;
    for (i = 0; i < 4; i++) {
        args[i].model = m;
        args[i].cases = k;
        args[i].failed = 0;
        CHECK(pthread_create(&threads[i], NULL, thread_main, &args[i]) == 0);
    }
    for (i = 0; i < 4; i++) {
        pthread_join(threads[i], NULL);
        CHECK(!args[i].failed);
    }
}

/* ---- dynamics (issue 3) -------------------------------------------------------------------- */

typedef struct {
    uint32_t frames, v, j, b, z, first;
    float *betas, *poses, *transl, *vertices, *latents;
    void *bytes;
} research_t;

static int load_research(const char *path, research_t *r) {
    size_t len, need;
    uint32_t h[6];
    unsigned char *bytes = (unsigned char *)read_file(path, &len);
    float *f;
    if (!bytes || len < 28 || memcmp(bytes, "DSNR", 4) != 0) return 0;
    memcpy(h, bytes + 4, sizeof h);
    r->frames = h[0], r->v = h[1], r->j = h[2], r->b = h[3], r->z = h[4], r->first = h[5];
    f = (float *)malloc(len - 28);
    memcpy(f, bytes + 28, len - 28);
    free(bytes);
    r->bytes = f;
    r->betas = f;
    r->poses = r->betas + r->b;
    r->transl = r->poses + (size_t)r->frames * 3 * r->j;
    r->vertices = r->transl + (size_t)r->frames * 3;
    r->latents = r->vertices + (size_t)(r->frames - r->first) * 3 * r->v;
    need = r->b + (size_t)r->frames * (3 * r->j + 3) + (size_t)(r->frames - r->first) * (3 * r->v + r->z);
    return need * sizeof(float) == len - 28;
}

static dsnet_status research_step(dsnet_character *c, const research_t *r, uint32_t frame, float *out) {
    return dsnet_character_step(c, r->poses + (size_t)frame * 3 * r->j, 3 * r->j,
                                r->transl + (size_t)frame * 3, out, out ? 3 * r->v : 0);
}

/* Streaming the research sequence reproduces the research code within 1e-5 (m, latents);
 * a state saved mid-sequence restores into a new character that continues bit-identically. */
static void test_dynamics(const char *fixtures, const research_t *r) {
    dsnet_model *m = NULL;
    dsnet_character *c = NULL, *twin = NULL;
    size_t v3 = 3 * (size_t)r->v, size = 0, written = 0;
    float *verts = (float *)malloc(v3 * sizeof(float));
    float *offsets = (float *)malloc(v3 * sizeof(float));
    float *replay = (float *)malloc((size_t)r->frames * v3 * sizeof(float));
    float latent[64], features[256];
    float worst_v = 0.0f, worst_z = 0.0f;
    uint8_t *blob;
    uint32_t f;
    const uint32_t save_at = 20;

    CHECK_OK(dsnet_model_load_with_dynamics(join(fixtures, "research_small.body.safetensors"),
                                            join(fixtures, "research_small.dsnet.safetensors"),
                                            NULL, &m));
    if (!m) return;
    CHECK(dsnet_model_has_dynamics(m) == 1);
    CHECK(dsnet_model_feature_width(m) == 204);
    CHECK(dsnet_model_latent_width(m) == r->z && r->z <= 64);
    CHECK(dsnet_model_frame_rate(m) == 60.0);
    CHECK_OK(dsnet_character_new(m, r->betas, r->b, &c));
    blob = NULL;
    for (f = 0; f < r->frames; f++) {
        CHECK_OK(research_step(c, r, f, verts));
        CHECK_OK(dsnet_character_get_dynamic_offsets(c, offsets, v3));
        if (f < r->first) {
            /* Research start-up: no dynamic offsets, no features yet. */
            CHECK(all_equal(offsets, 0.0f, v3));
            CHECK_STATUS(dsnet_character_features(c, features, 204), DSNET_STATUS_INVALID_ARGUMENT, NULL);
            continue;
        }
        CHECK_OK(dsnet_character_get_latent(c, latent, r->z));
        CHECK_OK(dsnet_character_features(c, features, 204));
        {
            float dv = max_abs_diff(verts, r->vertices + (size_t)(f - r->first) * v3, v3);
            float dz = max_abs_diff(latent, r->latents + (size_t)(f - r->first) * r->z, r->z);
            if (dv > worst_v) worst_v = dv;
            if (dz > worst_z) worst_z = dz;
        }
        if (f == save_at) {
            size = dsnet_character_state_size(c);
            blob = (uint8_t *)malloc(size);
            CHECK_STATUS(dsnet_character_save_state(c, blob, size - 1, &written),
                         DSNET_STATUS_BUFFER_TOO_SMALL, "needed");
            CHECK_OK(dsnet_character_save_state(c, blob, size, &written));
            CHECK(written == size);
        }
        if (f > save_at) memcpy(replay + (size_t)f * v3, verts, v3 * sizeof(float));
    }
    printf("research_small through the C API: max vertex error %.3g m, max latent error %.3g\n",
           (double)worst_v, (double)worst_z);
    CHECK(worst_v <= 1e-5f);
    CHECK(worst_z <= 1e-5f);

    /* Restore into a fresh character and continue: bit-identical. */
    CHECK_OK(dsnet_character_new(m, NULL, 0, &twin));
    if (blob) {
        blob[size / 3] ^= 1;
        CHECK_STATUS(dsnet_character_restore_state(twin, blob, size), DSNET_STATUS_MALFORMED_FILE, "checksum");
        CHECK(dsnet_character_frame_index(twin) == 0);
        blob[size / 3] ^= 1;
        CHECK_STATUS(dsnet_character_restore_state(twin, blob, size - 8), DSNET_STATUS_MALFORMED_FILE, NULL);
        CHECK_OK(dsnet_character_restore_state(twin, blob, size));
        CHECK(dsnet_character_frame_index(twin) == save_at + 1);
        for (f = save_at + 1; f < r->frames; f++) {
            CHECK_OK(research_step(twin, r, f, verts));
            CHECK(memcmp(verts, replay + (size_t)f * v3, v3 * sizeof(float)) == 0);
        }
    }
    /* reset: the start-up policy applies again. */
    CHECK_OK(dsnet_character_reset(twin));
    CHECK_OK(research_step(twin, r, 0, NULL));
    CHECK_OK(dsnet_character_get_dynamic_offsets(twin, offsets, v3));
    CHECK(all_equal(offsets, 0.0f, v3));

    /* The embedded demo dynamics, by name. */
    {
        dsnet_model *demo = NULL;
        dsnet_character *dc = NULL;
        float pose[72] = {0}, zero[3] = {0, 0, 0};
        CHECK_OK(dsnet_model_load_demo("demo-z100", NULL, &demo));
        CHECK(dsnet_model_has_dynamics(demo) == 1 && dsnet_model_latent_width(demo) == 100);
        CHECK_OK(dsnet_character_new(demo, NULL, 0, &dc));
        CHECK_OK(dsnet_character_step(dc, pose, 72, zero, NULL, 0));
        CHECK_STATUS(dsnet_model_load_demo("no-such-demo", NULL, &m), DSNET_STATUS_INVALID_ARGUMENT, "no-such-demo");
        dsnet_character_free(dc);
        dsnet_model_free(demo);
    }

    /* A body the dynamics were not made for. */
    {
        dsnet_model *bad = NULL;
        CHECK_STATUS(dsnet_model_load_with_dynamics(NULL, join(fixtures, "research_small.dsnet.safetensors"),
                                                    NULL, &bad),
                     DSNET_STATUS_MISMATCH, NULL);
        CHECK_STATUS(dsnet_model_load_with_dynamics(join(fixtures, "research_small.body.safetensors"),
                                                    join(fixtures, "keras_small.dsnet.safetensors"), NULL, &bad),
                     DSNET_STATUS_MISMATCH, "raw");
        CHECK(bad == NULL);
    }
    free(blob);
    free(verts);
    free(offsets);
    free(replay);
    dsnet_character_free(c);
    dsnet_character_free(twin);
    dsnet_model_free(m);
}

/* The network handle reproduces Keras within 1e-5 over both sequences; step equals run. */
static void test_network(const char *fixtures, const char *keras_bin) {
    size_t len, per_in, per_out;
    uint32_t h[4], s, f;
    unsigned char *bytes = (unsigned char *)read_file(keras_bin, &len);
    float *inputs, *outputs, *ys, *y;
    float worst = 0.0f;
    dsnet_network *n = NULL;
    CHECK(bytes != NULL && memcmp(bytes, "DSNK", 4) == 0);
    if (!bytes) return;
    memcpy(h, bytes + 4, sizeof h);
    per_in = (size_t)h[1] * h[2];
    per_out = (size_t)h[1] * h[3];
    CHECK(len == 20 + (size_t)h[0] * (per_in + per_out) * sizeof(float));
    inputs = (float *)malloc(len - 20);
    memcpy(inputs, bytes + 20, len - 20);
    free(bytes);
    outputs = inputs + h[0] * per_in;
    ys = (float *)malloc(per_out * sizeof(float));
    y = (float *)malloc(h[3] * sizeof(float));

    CHECK_OK(dsnet_network_load(join(fixtures, "keras_small.dsnet.safetensors"), NULL, &n));
    if (!n) return;
    CHECK(dsnet_network_input_width(n) == h[2]);
    CHECK(dsnet_network_output_width(n) == h[3]);
    CHECK(dsnet_network_is_raw(n) == 1);
    for (s = 0; s < h[0]; s++) {
        float d;
        CHECK_OK(dsnet_network_reset(n));
        CHECK_OK(dsnet_network_run(n, inputs + s * per_in, per_in, h[1], ys, per_out));
        d = max_abs_diff(ys, outputs + s * per_out, per_out);
        if (d > worst) worst = d;
        CHECK_OK(dsnet_network_reset(n));
        for (f = 0; f < h[1]; f++) {
            CHECK_OK(dsnet_network_step(n, inputs + s * per_in + (size_t)f * h[2], h[2], y, h[3]));
            CHECK(memcmp(y, ys + (size_t)f * h[3], h[3] * sizeof(float)) == 0);
        }
    }
    printf("keras_small through dsnet_network: max output error %.3g\n", (double)worst);
    CHECK(worst <= 1e-5f);
    CHECK_STATUS(dsnet_network_step(n, inputs, h[2] - 1, y, h[3]), DSNET_STATUS_WRONG_LENGTH, NULL);
    CHECK_STATUS(dsnet_network_run(n, inputs, per_in, h[1], ys, per_out - 1), DSNET_STATUS_BUFFER_TOO_SMALL,
                 "needed");
    dsnet_network_free(n);
    dsnet_network_free(NULL);
    free(inputs);
    free(ys);
    free(y);
}

/* Batch steps of the demo model with dynamics: agree with single steps, report refused characters
 * one by one (the others stepped), and fail as a whole on bad calls. */
static void test_batch(void) {
    enum { N = 3, FRAMES = 4 };
    dsnet_model_params p = dsnet_model_default_params();
    dsnet_model *m = NULL, *other = NULL;
    dsnet_character *batched[N + 1] = {NULL, NULL, NULL, NULL}, *single[N] = {NULL, NULL, NULL};
    dsnet_character *repeated[N];
    dsnet_batch *b = NULL;
    dsnet_status st[N + 1];
    size_t v, j, i, k, stepped = 0;
    float *poses, *transls, *verts, *ref, worst = 0.0f;
    int f;
    p.threads = 2;
    CHECK_OK(dsnet_model_load_demo("demo", &p, &m));
    CHECK_OK(dsnet_model_load_demo("demo", NULL, &other));
    if (!m || !other) return;
    CHECK(dsnet_model_threads(m) == 2 && dsnet_model_threads(other) == 1);
    v = dsnet_model_num_vertices(m);
    j = dsnet_model_num_joints(m);
    for (i = 0; i < N; i++) {
        float betas[2];
        betas[0] = 0.4f * (float)i - 0.4f;
        betas[1] = 0.1f;
        CHECK_OK(dsnet_character_new(m, betas, 2, &batched[i]));
        CHECK_OK(dsnet_character_new(m, betas, 2, &single[i]));
    }
    CHECK_OK(dsnet_character_new(other, NULL, 0, &batched[N]));
    CHECK_OK(dsnet_batch_new(m, 2, &b));
    CHECK(dsnet_batch_capacity(b) == 2);
    poses = malloc((N + 1) * 3 * j * sizeof *poses);
    transls = malloc((N + 1) * 3 * sizeof *transls);
    verts = malloc((N + 1) * 3 * v * sizeof *verts);
    ref = malloc(3 * v * sizeof *ref);
    if (!poses || !transls || !verts || !ref || !b) return;
    for (f = 0; f < FRAMES; f++) {
        for (i = 0; i < N + 1; i++) {
            for (k = 0; k < 3 * j; k++) poses[i * 3 * j + k] = 0.3f * sinf(0.4f * (float)f + 0.7f * (float)k + 1.3f * (float)i);
            transls[3 * i] = 0.1f * (float)i;
            transls[3 * i + 1] = 0.0f;
            transls[3 * i + 2] = 0.05f * (float)f;
        }
        CHECK_OK(dsnet_batch_step(b, batched, N, poses, N * 3 * j, transls, N * 3, st, N, verts, N * 3 * v, &stepped));
        CHECK(stepped == N && st[0] == DSNET_STATUS_OK && st[N - 1] == DSNET_STATUS_OK);
        for (i = 0; i < N; i++) {
            float d;
            CHECK_OK(dsnet_character_step(single[i], poses + i * 3 * j, 3 * j, transls + 3 * i, ref, 3 * v));
            d = max_abs_diff(verts + i * 3 * v, ref, 3 * v);
            if (d > worst) worst = d;
        }
    }
    /* f32 rounding only (the batched sums run in another order): 1e-6 of the body's 1.7 m. */
    CHECK(worst <= 1.7e-6f);
    CHECK(dsnet_batch_capacity(b) >= N);
    CHECK(dsnet_character_frame_index(batched[0]) == FRAMES);

    /* A NaN pose for character 1 and a character of another model in slot 3: both refused and
     * unchanged, the others stepped. */
    poses[3 * j + 4] = NAN;
    for (k = 0; k < 3 * v; k++) verts[1 * 3 * v + k] = -7.0f;
    CHECK_STATUS(dsnet_batch_step(b, batched, N + 1, poses, (N + 1) * 3 * j, transls, (N + 1) * 3, st, N + 1,
                                  verts, (N + 1) * 3 * v, &stepped),
                 DSNET_STATUS_BATCH_PARTIAL, "characters[1]: pose");
    CHECK(strstr(dsnet_last_error(), "characters[3]") != NULL);
    CHECK(stepped == 2);
    CHECK(st[0] == DSNET_STATUS_OK && st[1] == DSNET_STATUS_NON_FINITE && st[2] == DSNET_STATUS_OK &&
          st[3] == DSNET_STATUS_MISMATCH);
    CHECK(all_equal(verts + 1 * 3 * v, -7.0f, 3 * v));
    CHECK(dsnet_character_frame_index(batched[1]) == FRAMES && dsnet_character_frame_index(batched[0]) == FRAMES + 1);
    CHECK(dsnet_character_frame_index(batched[3]) == 0);
    CHECK(dsnet_batch_error(b, 0) == NULL);
    CHECK(dsnet_batch_error(b, 1) != NULL && strstr(dsnet_batch_error(b, 1), "pose") != NULL);
    CHECK(dsnet_batch_error(b, 3) != NULL && strstr(dsnet_batch_error(b, 3), "another model") != NULL);
    CHECK(strcmp(dsnet_status_name(DSNET_STATUS_BATCH_PARTIAL), "DSNET_STATUS_BATCH_PARTIAL") == 0);

    /* Bad calls: nothing stepped. */
    poses[3 * j + 4] = 0.0f;
    repeated[0] = batched[0];
    repeated[1] = batched[1];
    repeated[2] = batched[0];
    CHECK_STATUS(dsnet_batch_step(b, repeated, N, poses, N * 3 * j, transls, N * 3, st, N, NULL, 0, NULL),
                 DSNET_STATUS_INVALID_ARGUMENT, "characters[2] is characters[0] again");
    CHECK_STATUS(dsnet_batch_step(b, batched, N, poses, N * 3 * j - 1, transls, N * 3, st, N, NULL, 0, NULL),
                 DSNET_STATUS_WRONG_LENGTH, "poses");
    CHECK_STATUS(dsnet_batch_step(b, batched, N, poses, N * 3 * j, transls, N * 3, st, N - 1, NULL, 0, NULL),
                 DSNET_STATUS_BUFFER_TOO_SMALL, "out_statuses");
    CHECK_STATUS(dsnet_batch_step(NULL, batched, N, poses, N * 3 * j, transls, N * 3, st, N, NULL, 0, NULL),
                 DSNET_STATUS_NULL_POINTER, "batch");
    CHECK(dsnet_character_frame_index(batched[0]) == FRAMES + 1);
    /* ... and the characters are usable afterwards. */
    CHECK_OK(dsnet_batch_step(b, batched, N, poses, N * 3 * j, transls, N * 3, st, N, NULL, 0, NULL));
    CHECK(dsnet_character_frame_index(batched[0]) == FRAMES + 2);

    dsnet_batch_free(b);
    dsnet_batch_free(NULL);
    for (i = 0; i < N; i++) {
        dsnet_character_free(batched[i]);
        dsnet_character_free(single[i]);
    }
    dsnet_character_free(batched[N]);
    dsnet_model_free(m);
    dsnet_model_free(other);
    free(poses);
    free(transls);
    free(verts);
    free(ref);
}

int main(int argc, char **argv) {
    dsnet_model *m = NULL, *from_memory = NULL;
    cases_t cases;
    research_t research;
    const char *body;
    void *bytes;
    size_t len;
    if (argc != 3) {
        fprintf(stderr, "usage: %s FIXTURES_DIR DATA_DIR\n", argv[0]);
        return 2;
    }
    body = join(argv[1], "body_small.body.safetensors");
    test_version_and_status();
    test_params();
    test_demo_body();

    if (!load_cases(join(argv[2], "body_small.cases.bin"), &cases)) {
        fprintf(stderr, "cannot read %s\n", join(argv[2], "body_small.cases.bin"));
        return 2;
    }
    CHECK_OK(dsnet_model_load(body, NULL, &m));
    if (m) {
        CHECK(dsnet_model_num_vertices(m) == cases.v);
        CHECK(dsnet_model_num_joints(m) == cases.j);
        CHECK(dsnet_model_num_betas(m) == cases.b);
        CHECK(dsnet_model_has_dynamics(m) == 0);
        test_parity(m, &cases);
        test_skinning_transforms(m, &cases);
        test_bad_input(m, &cases);
        test_threads(m, &cases);
    }
    bytes = read_file(body, &len);
    CHECK(bytes != NULL);
    CHECK_OK(dsnet_model_load_from_memory((const uint8_t *)bytes, len, NULL, &from_memory));
    free(bytes); /* the model copied what it needs */
    if (from_memory) {
        CHECK(dsnet_model_num_vertices(from_memory) == cases.v);
        test_parity(from_memory, &cases);
    }
    test_lifetimes(body, &cases);
    dsnet_model_free(m);
    dsnet_model_free(from_memory);
    free(cases.data);

    if (!load_research(join(argv[2], "research_small.bin"), &research)) {
        fprintf(stderr, "cannot read %s\n", join(argv[2], "research_small.bin"));
        return 2;
    }
    test_dynamics(argv[1], &research);
    free(research.bytes);
    test_network(argv[1], join(argv[2], "keras_small.bin"));
    test_batch();

    printf("C API test: %d passed, %d failed\n", checks - failures, failures);
    return failures == 0 ? 0 : 1;
}
