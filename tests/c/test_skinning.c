/*
 * C test of the GPU skinning recipe of docs/C_API.md ("GPU skinning"), compiled with the system C
 * compiler against the built shared library and run by tests/capi_c.rs.
 *
 * A demo character with the demo dynamics is stepped through a few frames of a non-trivial pose.
 * After each step the vertices are skinned again here, on the CPU, with only what the API hands
 * out (the model's skinning weights, padded and sparse; the character's shaped template, rest
 * offsets and skinning transforms), the way a vertex shader would: in float, joint by joint,
 * v = sum_k w_k M_{j_k} [rest; 1]. They must match dsnet_character_step()'s vertices to 1e-6 m.
 * The step blends the transforms first and then applies the blend (and adds the translation
 * last), so the two differ by f32 rounding in a different summation order: a few ulps of metre
 * scale coordinates (ulp(1 m) = 1.2e-7 m), well below 1e-6 m; a wrong weight, joint, transform
 * or rest shape gives errors of millimetres or more.
 *
 * Then the weights' checks (padding, the cut to fewer influences) and the error paths.
 *
 * Usage: test_skinning. Prints one line per failed check, the measured differences and a
 * summary; exits 0 only if every check passed.
 */
#include "dsnet.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"


/* The tolerance of the recipe against the step, metres (see the top of the file). */
#define RECIPE_TOLERANCE_M 1e-6f

/* out = M [p; 1] for a row-major 4x4 M (the bottom row is checked to be 0 0 0 1 elsewhere). */
static void transform_point(const float *m, const float *p, float *out) {
    int a;
    for (a = 0; a < 3; a++) out[a] = m[4 * a] * p[0] + m[4 * a + 1] * p[1] + m[4 * a + 2] * p[2] + m[4 * a + 3];
}

/* Linear blend skinning as a shader does it: vertex i is sum over its `count` pairs of w M_j [rest_i; 1]. */
static void skin_vertex(const float *transforms, const uint32_t *joints, const float *weights, size_t count,
                        const float *rest, float *out) {
    size_t k;
    out[0] = out[1] = out[2] = 0.0f;
    for (k = 0; k < count; k++) {
        float q[3];
        transform_point(transforms + 16 * (size_t)joints[k], rest, q);
        out[0] += weights[k] * q[0];
        out[1] += weights[k] * q[1];
        out[2] += weights[k] * q[2];
    }
}

typedef struct {
    size_t v, j, max_k, n;
    uint32_t *indptr, *sparse_joints;
    float *sparse_weights;
    uint32_t *joints; /* padded, V * max_k */
    float *weights;
} weights_t;

/* The model's weights in both forms, with the structural checks of the sparse form. */
static int get_weights(dsnet_model *m, weights_t *w) {
    size_t i, longest = 0;
    w->v = dsnet_model_num_vertices(m);
    w->j = dsnet_model_num_joints(m);
    w->max_k = dsnet_model_max_influences(m);
    w->n = dsnet_model_num_skinning_weights(m);
    CHECK(w->max_k >= 1 && w->max_k <= 4); /* the demo body: at most 4 per vertex */
    CHECK(w->n >= w->v && w->n <= 4 * w->v);
    if (w->max_k < 1 || w->max_k > 8) return 0; /* test_other_widths ranks at most 8 per vertex */
    w->indptr = (uint32_t *)malloc((w->v + 1) * sizeof(uint32_t));
    w->sparse_joints = (uint32_t *)malloc(w->n * sizeof(uint32_t));
    w->sparse_weights = (float *)malloc(w->n * sizeof(float));
    w->joints = (uint32_t *)malloc(w->v * w->max_k * sizeof(uint32_t));
    w->weights = (float *)malloc(w->v * w->max_k * sizeof(float));
    CHECK_OK(dsnet_model_get_skinning_weights_sparse(m, w->indptr, w->v + 1, w->sparse_joints, w->n,
                                                     w->sparse_weights, w->n));
    CHECK_OK(dsnet_model_get_skinning_weights(m, w->max_k, w->joints, w->v * w->max_k, w->weights,
                                              w->v * w->max_k));
    CHECK(w->indptr[0] == 0 && w->indptr[w->v] == w->n);
    for (i = 0; i < w->v; i++) {
        size_t a = w->indptr[i], b = w->indptr[i + 1], k;
        double sum = 0.0;
        if (b < a || b > w->n) return 0;
        if (b - a > longest) longest = b - a;
        for (k = a; k < b; k++) {
            CHECK(w->sparse_joints[k] < w->j);
            sum += w->sparse_weights[k];
        }
        if (fabs(sum - 1.0) > 1e-5) {
            CHECK(fabs(sum - 1.0) <= 1e-5);
            return 0;
        }
    }
    CHECK(longest == w->max_k); /* the max is the longest row of the sparse form */
    return 1;
}

/* The padded form at the max: each vertex's sparse entries in order, then (0, 0) pairs. */
static void test_padded_matches_sparse(const weights_t *w) {
    size_t i, k, bad = 0, padded = 0;
    for (i = 0; i < w->v; i++) {
        size_t a = w->indptr[i], count = w->indptr[i + 1] - a;
        for (k = 0; k < w->max_k; k++) {
            uint32_t jk = w->joints[i * w->max_k + k];
            float wk = w->weights[i * w->max_k + k];
            if (k < count) {
                bad += jk != w->sparse_joints[a + k] || wk != w->sparse_weights[a + k];
            } else {
                bad += jk != 0 || wk != 0.0f;
                padded++;
            }
        }
    }
    CHECK(bad == 0);
    CHECK(padded > 0); /* the demo body has vertices with fewer influences than the max */
}

/* Asking for more than the max pads more; fewer keeps the largest, renormalized. */
static void test_other_widths(dsnet_model *m, const weights_t *w) {
    size_t wide = w->max_k + 2, i, k, bad = 0, cut = 0, kk;
    uint32_t *joints = (uint32_t *)malloc(w->v * wide * sizeof(uint32_t));
    float *weights = (float *)malloc(w->v * wide * sizeof(float));
    CHECK_OK(dsnet_model_get_skinning_weights(m, wide, joints, w->v * wide, weights, w->v * wide));
    for (i = 0; i < w->v; i++)
        for (k = 0; k < wide; k++) {
            int inside = k < w->max_k;
            uint32_t ej = inside ? w->joints[i * w->max_k + k] : 0;
            float ew = inside ? w->weights[i * w->max_k + k] : 0.0f;
            bad += joints[i * wide + k] != ej || weights[i * wide + k] != ew;
        }
    CHECK(bad == 0);

    /* Each narrower width, against a selection made here: mark the `kk` largest entries of each
       vertex (ties: the lower joint), keep them in stored order, divide by their sum. */
    for (kk = 1; kk < w->max_k; kk++) {
        float worst = 0.0f;
        bad = 0;
        cut = 0;
        CHECK_OK(dsnet_model_get_skinning_weights(m, kk, joints, w->v * kk, weights, w->v * kk));
        for (i = 0; i < w->v; i++) {
            size_t a = w->indptr[i], count = w->indptr[i + 1] - a, slot = 0, e, o;
            int keep[8] = {0};
            double sum = 0.0, total = 0.0;
            for (e = 0; e < count; e++) {
                size_t better = 0; /* entries ranked before e */
                for (o = 0; o < count; o++) {
                    float we = w->sparse_weights[a + e], wo = w->sparse_weights[a + o];
                    if (wo > we || (wo == we && w->sparse_joints[a + o] < w->sparse_joints[a + e])) better++;
                }
                keep[e] = better < kk;
                if (keep[e]) sum += w->sparse_weights[a + e];
            }
            cut += count > kk;
            for (e = 0; e < count; e++) {
                if (!keep[e]) continue;
                float expected = count > kk ? (float)(w->sparse_weights[a + e] / sum) : w->sparse_weights[a + e];
                float d = fabsf(weights[i * kk + slot] - expected);
                if (d > worst) worst = d;
                bad += joints[i * kk + slot] != w->sparse_joints[a + e];
                total += weights[i * kk + slot];
                slot++;
            }
            for (; slot < kk; slot++) bad += joints[i * kk + slot] != 0 || weights[i * kk + slot] != 0.0f;
            if (fabs(total - 1.0) > 1e-6) bad++;
        }
        CHECK(bad == 0);
        CHECK(cut > 0);         /* some vertices were cut down */
        CHECK(worst <= 1e-7f);  /* the renormalized weights, to f32 rounding of a quotient */
        if (kk == 1) {
            /* one influence: the largest, weight exactly 1 */
            for (i = 0, bad = 0; i < w->v; i++) bad += weights[i] != 1.0f;
            CHECK(bad == 0);
        }
    }
    free(joints);
    free(weights);
}

/* The recipe against the step over a few frames, with the padded and the sparse weights. */
static void test_recipe(dsnet_model *m, const weights_t *w) {
    dsnet_character *c = NULL;
    const float betas[4] = {0.8f, -0.5f, 0.3f, 0.2f};
    size_t v = w->v, j = w->j, i, frame, q;
    float *pose = (float *)malloc(3 * j * sizeof(float));
    float *verts = (float *)malloc(3 * v * sizeof(float));
    float *tmpl = (float *)malloc(3 * v * sizeof(float));
    float *offsets = (float *)malloc(3 * v * sizeof(float));
    float *dyn = (float *)malloc(3 * v * sizeof(float));
    float *rest = (float *)malloc(3 * v * sizeof(float));
    float *t = (float *)malloc(16 * j * sizeof(float));
    float worst_padded = 0.0f, worst_sparse = 0.0f, moved = 0.0f, dynamic = 0.0f;
    CHECK_OK(dsnet_character_new(m, betas, 4, &c));
    if (!c) return;
    for (frame = 0; frame < 8; frame++) {
        float transl[3];
        float phase = 0.7f * (float)frame;
        int bottom_ok = 1;
        for (q = 0; q < 3 * j; q++) pose[q] = 0.35f * sinf(phase + 0.9f * (float)q) + 0.05f * (float)(q % 3);
        transl[0] = 0.05f * (float)frame;
        transl[1] = 0.9f + 0.02f * sinf(phase);
        transl[2] = -0.3f + 0.04f * (float)frame;
        CHECK_OK(dsnet_character_step(c, pose, 3 * j, transl, verts, 3 * v));
        CHECK_OK(dsnet_character_get_shaped_template(c, tmpl, 3 * v));
        CHECK_OK(dsnet_character_get_rest_offsets(c, offsets, 3 * v));
        CHECK_OK(dsnet_character_get_dynamic_offsets(c, dyn, 3 * v));
        CHECK_OK(dsnet_character_get_skinning_transforms(c, t, 16 * j));
        for (q = 0; q < j; q++)
            bottom_ok &= t[16 * q + 12] == 0.0f && t[16 * q + 13] == 0.0f && t[16 * q + 14] == 0.0f &&
                         t[16 * q + 15] == 1.0f;
        CHECK(bottom_ok);
        /* The posed rest shape: shaped template + rest offsets (pose correctives + dynamic offsets). */
        for (q = 0; q < 3 * v; q++) rest[q] = tmpl[q] + offsets[q];
        for (i = 0; i < v; i++) {
            float p[3], s[3];
            size_t a = w->indptr[i];
            skin_vertex(t, w->joints + i * w->max_k, w->weights + i * w->max_k, w->max_k, rest + 3 * i, p);
            skin_vertex(t, w->sparse_joints + a, w->sparse_weights + a, w->indptr[i + 1] - a, rest + 3 * i, s);
            for (q = 0; q < 3; q++) {
                float dp = fabsf(p[q] - verts[3 * i + q]), ds = fabsf(s[q] - verts[3 * i + q]);
                float dm = fabsf(verts[3 * i + q] - (tmpl[3 * i + q] + transl[q]));
                if (dp > worst_padded || dp != dp) worst_padded = dp != dp ? INFINITY : dp;
                if (ds > worst_sparse || ds != ds) worst_sparse = ds != ds ? INFINITY : ds;
                if (dm > moved) moved = dm;
            }
        }
        for (q = 0; q < 3 * v; q++)
            if (fabsf(dyn[q]) > dynamic) dynamic = fabsf(dyn[q]);
    }
    printf("GPU skinning recipe vs dsnet_character_step, 8 frames, %zu vertices: max |diff| %.3g m "
           "(padded, %zu influences), %.3g m (sparse); largest pose displacement %.3g m, largest "
           "dynamic offset %.3g m\n",
           v, (double)worst_padded, w->max_k, (double)worst_sparse, (double)moved, (double)dynamic);
    CHECK(worst_padded <= RECIPE_TOLERANCE_M);
    CHECK(worst_sparse <= RECIPE_TOLERANCE_M);
    CHECK(moved > 0.1f);     /* the pose moves the body by decimetres: the check is not vacuous */
    CHECK(dynamic > 1e-4f);  /* the dynamic offsets are part of what is skinned */
    /* A wrong ingredient is caught: without the rest offsets the recipe misses by far more. */
    {
        float p[3], worst = 0.0f;
        for (i = 0; i < v; i++) {
            skin_vertex(t, w->joints + i * w->max_k, w->weights + i * w->max_k, w->max_k, tmpl + 3 * i, p);
            for (q = 0; q < 3; q++)
                if (fabsf(p[q] - verts[3 * i + q]) > worst) worst = fabsf(p[q] - verts[3 * i + q]);
        }
        CHECK(worst > 100 * RECIPE_TOLERANCE_M);
    }
    dsnet_character_free(c);
    free(pose);
    free(verts);
    free(tmpl);
    free(offsets);
    free(dyn);
    free(rest);
    free(t);
}

/* Refusals: typed statuses, messages naming the argument, and nothing written. */
static void test_errors(dsnet_model *m, const weights_t *w) {
    size_t v = w->v, k = w->max_k, n = w->n, i, untouched = 0;
    uint32_t *joints = (uint32_t *)malloc((v * k + 1) * sizeof(uint32_t));
    float *weights = (float *)malloc((v * k + 1) * sizeof(float));
    uint32_t *indptr = (uint32_t *)malloc((v + 1) * sizeof(uint32_t));
    char needed[128];
    for (i = 0; i < v * k + 1; i++) {
        joints[i] = 0xDEADu;
        weights[i] = -7.0f;
    }
    for (i = 0; i <= v; i++) indptr[i] = 0xDEADu;

    CHECK(dsnet_model_max_influences(NULL) == 0);
    CHECK(dsnet_model_num_skinning_weights(NULL) == 0);
    CHECK_STATUS(dsnet_model_get_skinning_weights(NULL, k, joints, v * k, weights, v * k),
                 DSNET_STATUS_NULL_POINTER, "model is NULL");
    CHECK_STATUS(dsnet_model_get_skinning_weights(m, 0, joints, v * k, weights, v * k),
                 DSNET_STATUS_INVALID_ARGUMENT, "influences is 0");
    CHECK_STATUS(dsnet_model_get_skinning_weights(m, SIZE_MAX, joints, v * k, weights, v * k),
                 DSNET_STATUS_INVALID_ARGUMENT, "too large");
    CHECK_STATUS(dsnet_model_get_skinning_weights(m, k, NULL, v * k, weights, v * k),
                 DSNET_STATUS_NULL_POINTER, "out_joints is NULL");
    CHECK_STATUS(dsnet_model_get_skinning_weights(m, k, joints, v * k, NULL, v * k),
                 DSNET_STATUS_NULL_POINTER, "out_weights is NULL");
    CHECK_STATUS(dsnet_model_get_skinning_weights(m, k, NULL, 0, NULL, 0), DSNET_STATUS_NULL_POINTER,
                 "out_joints is NULL");
    snprintf(needed, sizeof needed, "buffer holds %zu values, %zu needed", v * k - 1, v * k);
    CHECK_STATUS(dsnet_model_get_skinning_weights(m, k, joints, v * k - 1, weights, v * k),
                 DSNET_STATUS_BUFFER_TOO_SMALL, needed);
    CHECK(strstr(dsnet_last_error(), "out_joints") != NULL);
    CHECK_STATUS(dsnet_model_get_skinning_weights(m, k, joints, v * k, weights, v * k - 1),
                 DSNET_STATUS_BUFFER_TOO_SMALL, needed);
    CHECK(strstr(dsnet_last_error(), "out_weights") != NULL);
    /* one more influence than the buffers were sized for */
    CHECK_STATUS(dsnet_model_get_skinning_weights(m, k + 1, joints, v * k + 1, weights, v * k + 1),
                 DSNET_STATUS_BUFFER_TOO_SMALL, "out_joints");
    CHECK_STATUS(dsnet_model_get_skinning_weights(m, k, (uint32_t *)(void *)weights, v * k, weights, v * k),
                 DSNET_STATUS_INVALID_ARGUMENT, "overlap");
    CHECK_STATUS(dsnet_model_get_skinning_weights(m, k, (uint32_t *)(void *)((char *)joints + 1), v * k,
                                                  weights, v * k),
                 DSNET_STATUS_INVALID_ARGUMENT, "aligned");

    CHECK_STATUS(dsnet_model_get_skinning_weights_sparse(NULL, indptr, v + 1, joints, n, weights, n),
                 DSNET_STATUS_NULL_POINTER, "model is NULL");
    CHECK_STATUS(dsnet_model_get_skinning_weights_sparse(m, NULL, v + 1, joints, n, weights, n),
                 DSNET_STATUS_NULL_POINTER, "out_indptr is NULL");
    CHECK_STATUS(dsnet_model_get_skinning_weights_sparse(m, indptr, v + 1, NULL, n, weights, n),
                 DSNET_STATUS_NULL_POINTER, "out_joints is NULL");
    CHECK_STATUS(dsnet_model_get_skinning_weights_sparse(m, indptr, v + 1, joints, n, NULL, n),
                 DSNET_STATUS_NULL_POINTER, "out_weights is NULL");
    snprintf(needed, sizeof needed, "out_indptr: buffer holds %zu values, %zu needed", v, v + 1);
    CHECK_STATUS(dsnet_model_get_skinning_weights_sparse(m, indptr, v, joints, n, weights, n),
                 DSNET_STATUS_BUFFER_TOO_SMALL, needed);
    snprintf(needed, sizeof needed, "out_joints: buffer holds %zu values, %zu needed", n - 1, n);
    CHECK_STATUS(dsnet_model_get_skinning_weights_sparse(m, indptr, v + 1, joints, n - 1, weights, n),
                 DSNET_STATUS_BUFFER_TOO_SMALL, needed);
    snprintf(needed, sizeof needed, "out_weights: buffer holds %zu values, %zu needed", n - 1, n);
    CHECK_STATUS(dsnet_model_get_skinning_weights_sparse(m, indptr, v + 1, joints, n, weights, n - 1),
                 DSNET_STATUS_BUFFER_TOO_SMALL, needed);
    CHECK_STATUS(dsnet_model_get_skinning_weights_sparse(m, joints, v + 1, joints + 1, n, weights, n),
                 DSNET_STATUS_INVALID_ARGUMENT, "overlap");

    /* Every call above failed: no buffer was written. */
    for (i = 0; i < v * k + 1; i++) untouched += joints[i] == 0xDEADu && weights[i] == -7.0f;
    for (i = 0; i <= v; i++) untouched += indptr[i] == 0xDEADu;
    CHECK(untouched == v * k + 1 + v + 1);
    free(joints);
    free(weights);
    free(indptr);
}

int main(void) {
    dsnet_model *m = NULL;
    weights_t w;
    memset(&w, 0, sizeof w);
    CHECK_OK(dsnet_model_load_demo("demo", NULL, &m));
    if (!m) {
        fprintf(stderr, "cannot load the demo model\n");
        return 1;
    }
    CHECK(dsnet_model_has_dynamics(m) == 1);
    if (get_weights(m, &w)) {
        test_padded_matches_sparse(&w);
        test_other_widths(m, &w);
        test_recipe(m, &w);
        test_errors(m, &w);
    }
    free(w.indptr);
    free(w.sparse_joints);
    free(w.sparse_weights);
    free(w.joints);
    free(w.weights);
    dsnet_model_free(m);
    printf("C skinning test: %d passed, %d failed\n", checks - failures, failures);
    return failures == 0 ? 0 : 1;
}
