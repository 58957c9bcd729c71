/*
 * The game-loop calls through the C API (docs/C_API.md "The game loop"): advance at the model
 * rate equals step bit for bit, at 120 Hz every second call lands on a model frame, bad time
 * steps and arguments are refused with the character unchanged, teleport equals a fresh
 * character, gain 2 doubles the offsets exactly, vertex weights zero their vertices, the decode
 * interval keeps the latent exact, dynamics off zero the offsets, the batch advance agrees with
 * single advances, and dsnet_pose_interpolate() keeps its ends exactly.
 */
#include "check.h"

#include <math.h>
#include <stdlib.h>

#define J 24

static void walk(double t, float *pose, float *transl) {
    int i;
    for (i = 0; i < 3 * J; i++) pose[i] = 0.0f;
    pose[3] = (float)(0.5 * sin(6.0 * t));
    pose[6] = (float)(-0.5 * sin(6.0 * t));
    pose[3 * 16 + 2] = (float)(-1.0 + 0.3 * cos(6.0 * t));
    transl[0] = 0.0f;
    transl[1] = (float)(0.05 * fabs(sin(12.0 * t)));
    transl[2] = (float)(1.2 * t);
}

static int same(const float *a, const float *b, size_t n) { return memcmp(a, b, n * sizeof *a) == 0; }

int main(void) {
    dsnet_model_params p = dsnet_model_default_params();
    dsnet_model *m = NULL;
    dsnet_character *a = NULL, *b = NULL, *c = NULL, *d = NULL, *chars[3];
    dsnet_batch *batch = NULL;
    dsnet_status st[3];
    float pose[3 * J], transl[3], *va, *vb, *oa, *ob, *w, *poses, *transls, *out;
    float za[8], zb[8], x[6] = {0.3f, -0.2f, 0.1f, 0.0f, 0.0f, 0.0f}, y[6] = {1.2f, 0.4f, -0.7f, 0.0f, 2.5f, 0.0f}, mid[6];
    unsigned char *blob, *blob2;
    size_t V, size, written, i, stepped;
    int f, ok;

    p.isa = DSNET_ISA_SCALAR;
    CHECK_OK(dsnet_model_load_demo("demo", &p, &m));
    if (!m) return 1;
    V = dsnet_model_num_vertices(m);
    va = malloc(3 * V * sizeof *va);
    vb = malloc(3 * V * sizeof *vb);
    oa = malloc(3 * V * sizeof *oa);
    ob = malloc(3 * V * sizeof *ob);
    w = malloc(V * sizeof *w);
    poses = malloc(3 * 3 * J * sizeof *poses);
    transls = malloc(9 * sizeof *transls);
    out = malloc(3 * 3 * V * sizeof *out);
    if (!va || !vb || !oa || !ob || !w || !poses || !transls || !out) return 1;

    /* advance at the model rate is step, bit for bit. */
    CHECK_OK(dsnet_character_new(m, NULL, 0, &a));
    CHECK_OK(dsnet_character_new(m, NULL, 0, &b));
    ok = 1;
    for (f = 0; f < 12; f++) {
        walk(f / 60.0, pose, transl);
        CHECK_OK(dsnet_character_step(a, pose, 3 * J, transl, va, 3 * V));
        CHECK_OK(dsnet_character_advance(b, pose, 3 * J, transl, 1.0 / 60.0, vb, 3 * V));
        ok &= same(va, vb, 3 * V);
    }
    CHECK(ok);
    /* 120 Hz: a model frame every second call. */
    dsnet_character_reset(a);
    dsnet_character_reset(b);
    ok = 1;
    for (f = 0; f < 12; f++) {
        walk(f / 120.0, pose, transl);
        CHECK_OK(dsnet_character_advance(b, pose, 3 * J, transl, 1.0 / 120.0, vb, 3 * V));
        if (f % 2 == 0) {
            CHECK_OK(dsnet_character_step(a, pose, 3 * J, transl, va, 3 * V));
            ok &= same(va, vb, 3 * V);
        } else {
            ok &= fabs(dsnet_character_time_since_model_frame(b) - 1.0 / 120.0) < 1e-12;
        }
    }
    CHECK(ok);

    /* Bad time steps and arguments change nothing. */
    size = dsnet_character_state_size(b);
    blob = malloc(size);
    blob2 = malloc(size);
    if (!blob || !blob2) return 1;
    CHECK_OK(dsnet_character_save_state(b, blob, size, &written));
    CHECK_STATUS(dsnet_character_advance(b, pose, 3 * J, transl, 0.0, NULL, 0), DSNET_STATUS_INVALID_ARGUMENT, "dt is 0");
    CHECK_STATUS(dsnet_character_advance(b, pose, 3 * J, transl, -1.0, NULL, 0), DSNET_STATUS_INVALID_ARGUMENT, "dt");
    CHECK_STATUS(dsnet_character_advance(b, pose, 3 * J, transl, NAN, NULL, 0), DSNET_STATUS_INVALID_ARGUMENT, "dt");
    CHECK_STATUS(dsnet_character_advance(b, pose, 3 * J, NULL, 0.01, NULL, 0), DSNET_STATUS_NULL_POINTER, "transl");
    CHECK_STATUS(dsnet_character_advance(b, pose, 3 * J - 1, transl, 0.01, NULL, 0), DSNET_STATUS_WRONG_LENGTH, "pose");
    CHECK_STATUS(dsnet_character_advance(NULL, pose, 3 * J, transl, 0.01, NULL, 0), DSNET_STATUS_NULL_POINTER, "character");
    CHECK_STATUS(dsnet_character_teleport(b, NULL, 3 * J, transl), DSNET_STATUS_NULL_POINTER, "pose");
    CHECK_STATUS(dsnet_character_set_gain(b, NAN), DSNET_STATUS_INVALID_ARGUMENT, "gain");
    CHECK_STATUS(dsnet_character_set_gain(b, 11.0f), DSNET_STATUS_INVALID_ARGUMENT, "gain");
    CHECK_STATUS(dsnet_character_set_decode_interval(b, 0), DSNET_STATUS_INVALID_ARGUMENT, "decode interval");
    CHECK_STATUS(dsnet_character_set_decode_interval(b, 65), DSNET_STATUS_INVALID_ARGUMENT, "decode interval");
    CHECK_STATUS(dsnet_character_set_vertex_weights(b, w, V - 1), DSNET_STATUS_WRONG_LENGTH, "vertex weights");
    CHECK_STATUS(dsnet_character_set_vertex_weights(b, NULL, V), DSNET_STATUS_NULL_POINTER, "weights");
    CHECK_OK(dsnet_character_save_state(b, blob2, size, &written));
    CHECK(memcmp(blob, blob2, size) == 0);
    CHECK(dsnet_character_gain(b) == 1.0f && dsnet_character_decode_interval(b) == 1);
    CHECK(dsnet_character_gain(NULL) == 0.0f && dsnet_character_decode_interval(NULL) == 0);

    /* Teleport: a fresh character at the new place. */
    CHECK_OK(dsnet_character_new(m, NULL, 0, &c));
    walk(1.0, pose, transl);
    transl[0] += 100.0f;
    CHECK_OK(dsnet_character_teleport(b, pose, 3 * J, transl));
    CHECK_OK(dsnet_character_step(c, pose, 3 * J, transl, NULL, 0));
    ok = 1;
    for (f = 1; f < 8; f++) {
        walk(1.0 + f / 60.0, pose, transl);
        transl[0] += 100.0f;
        CHECK_OK(dsnet_character_advance(b, pose, 3 * J, transl, 1.0 / 60.0, vb, 3 * V));
        CHECK_OK(dsnet_character_step(c, pose, 3 * J, transl, va, 3 * V));
        ok &= same(va, vb, 3 * V);
    }
    CHECK(ok);

    /* Gain 2 doubles the offsets; weights 0 keep vertices still; interval 3 keeps the latent. */
    dsnet_character_free(a);
    dsnet_character_free(b);
    dsnet_character_free(c);
    CHECK_OK(dsnet_character_new(m, NULL, 0, &a));
    CHECK_OK(dsnet_character_new(m, NULL, 0, &b));
    CHECK_OK(dsnet_character_new(m, NULL, 0, &c));
    CHECK_OK(dsnet_character_new(m, NULL, 0, &d));
    CHECK_OK(dsnet_character_set_gain(b, 2.0f));
    for (i = 0; i < V; i++) w[i] = i < 500 ? 0.0f : 1.0f;
    CHECK_OK(dsnet_character_set_vertex_weights(c, w, V));
    CHECK_OK(dsnet_character_set_decode_interval(d, 3));
    for (f = 0; f < 10; f++) {
        walk(f / 60.0, pose, transl);
        CHECK_OK(dsnet_character_step(a, pose, 3 * J, transl, NULL, 0));
        CHECK_OK(dsnet_character_step(b, pose, 3 * J, transl, NULL, 0));
        CHECK_OK(dsnet_character_step(c, pose, 3 * J, transl, NULL, 0));
        CHECK_OK(dsnet_character_step(d, pose, 3 * J, transl, NULL, 0));
    }
    CHECK_OK(dsnet_character_get_dynamic_offsets(a, oa, 3 * V));
    CHECK_OK(dsnet_character_get_dynamic_offsets(b, ob, 3 * V));
    ok = 1;
    for (i = 0; i < 3 * V; i++) ok &= ob[i] == 2.0f * oa[i];
    CHECK(ok);
    CHECK_OK(dsnet_character_get_dynamic_offsets(c, ob, 3 * V));
    ok = 1;
    for (i = 0; i < 3 * V; i++) ok &= i < 1500 ? ob[i] == 0.0f : ob[i] == oa[i];
    CHECK(ok);
    CHECK_OK(dsnet_character_get_latent(a, za, 8));
    CHECK_OK(dsnet_character_get_latent(d, zb, 8));
    CHECK(same(za, zb, 8));
    CHECK_OK(dsnet_character_set_dynamics_enabled(a, 0));
    for (f = 10; f < 20; f++) {
        walk(f / 60.0, pose, transl);
        CHECK_OK(dsnet_character_step(a, pose, 3 * J, transl, NULL, 0));
    }
    CHECK_OK(dsnet_character_get_dynamic_offsets(a, oa, 3 * V));
    ok = 1;
    for (i = 0; i < 3 * V; i++) ok &= oa[i] == 0.0f;
    CHECK(ok);

    /* The batch advance agrees with single advances (batched sums: within 1e-6 m). */
    chars[0] = b;
    chars[1] = c;
    chars[2] = d;
    dsnet_character_free(a);
    CHECK_OK(dsnet_character_clone(b, &a));
    CHECK_OK(dsnet_batch_new(m, 3, &batch));
    for (f = 0; f < 6; f++) {
        float worst = 0.0f;
        for (i = 0; i < 3; i++) walk(0.2 + f / 45.0 + 0.1 * (double)i, poses + 3 * J * i, transls + 3 * i);
        CHECK_OK(dsnet_batch_advance(batch, chars, 3, poses, 3 * 3 * J, transls, 9, 1.0 / 45.0, st, 3, out, 3 * 3 * V, &stepped));
        CHECK(stepped == 3 && st[0] == DSNET_STATUS_OK);
        CHECK_OK(dsnet_character_advance(a, poses, 3 * J, transls, 1.0 / 45.0, va, 3 * V));
        for (i = 0; i < 3 * V; i++) worst = fmaxf(worst, fabsf(out[i] - va[i]));
        CHECK(worst <= 1e-6f);
    }
    CHECK_STATUS(dsnet_batch_advance(batch, chars, 3, poses, 3 * 3 * J, transls, 9, INFINITY, st, 3, NULL, 0, NULL), DSNET_STATUS_INVALID_ARGUMENT, "dt");

    /* dsnet_pose_interpolate: exact ends, the halfway rotation, argument checks. */
    CHECK_OK(dsnet_pose_interpolate(x, y, 6, 0.0, mid, 6));
    CHECK(same(mid, x, 6));
    CHECK_OK(dsnet_pose_interpolate(x, y, 6, 1.0, mid, 6));
    CHECK(same(mid, y, 6));
    CHECK_OK(dsnet_pose_interpolate(x, y, 6, 0.5, mid, 6));
    CHECK(fabsf(mid[4] - 1.25f) < 1e-6f && mid[3] == 0.0f && mid[5] == 0.0f);
    CHECK_STATUS(dsnet_pose_interpolate(x, y, 5, 0.5, mid, 6), DSNET_STATUS_INVALID_ARGUMENT, "multiple of 3");
    CHECK_STATUS(dsnet_pose_interpolate(x, y, 6, 1.5, mid, 6), DSNET_STATUS_INVALID_ARGUMENT, "t is 1.5");
    CHECK_STATUS(dsnet_pose_interpolate(x, y, 6, 0.5, mid, 5), DSNET_STATUS_BUFFER_TOO_SMALL, "out");
    CHECK_STATUS(dsnet_pose_interpolate(x, NULL, 6, 0.5, mid, 6), DSNET_STATUS_NULL_POINTER, "b");

    dsnet_batch_free(batch);
    dsnet_character_free(a);
    dsnet_character_free(b);
    dsnet_character_free(c);
    dsnet_character_free(d);
    dsnet_model_free(m);
    free(va); free(vb); free(oa); free(ob); free(w); free(poses); free(transls); free(out);
    free(blob); free(blob2);
    printf("C playback test: %d passed, %d failed\n", checks - failures, failures);
    return failures == 0 ? 0 : 1;
}
