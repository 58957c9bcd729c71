/*
 * C test of the engine-mesh calls (docs/C_API.md, "Engine meshes and output frames"), compiled
 * with the system C compiler against the built shared library and run by tests/capi/capi_c.rs.
 *
 * A demo character with the demo dynamics is stepped a few frames. Then: a vertex remap (the model's
 * vertices in reverse order plus copies of the first ones, as an engine's seam split makes) and the
 * remapped getters against the plain getters; an interleaved Unreal vertex buffer (unaligned f32
 * positions, f16 normals) against the plain outputs converted with the frame helpers; transforms,
 * winding and the root helpers; the error paths, each naming the argument or field.
 *
 * Usage: test_engine_mesh. Prints one line per failed check and a summary; exits 0 only if every
 * check passed.
 */
#include "dsnet.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"

/* IEEE half to float (normal, subnormal, zero; the test never writes inf or NaN). */
static float half_to_float(uint16_t h) {
    int sign = h >> 15, exp = (h >> 10) & 31, man = h & 1023;
    float v = exp == 0 ? ldexpf((float)man, -24) : ldexpf((float)(man + 1024), exp - 25);
    return sign ? -v : v;
}

static float read_f32(const uint8_t *p) {
    float f;
    memcpy(&f, p, sizeof f);
    return f;
}

static uint16_t read_u16(const uint8_t *p) {
    uint16_t h;
    memcpy(&h, p, sizeof h);
    return h;
}

#define STRIDE 29
#define COPIES 100

int main(void) {
    dsnet_model *model = NULL;
    dsnet_character *ch = NULL;
    dsnet_vertex_remap *remap = NULL, *untouched = (dsnet_vertex_remap *)&checks;
    size_t v, j, f, e, i, k, bad = 0;
    float pose[72], transl[3] = {0.2f, 0.0f, 0.5f};
    float *verts, *normals, *offsets, *rv, *rn, *ro, *conv_p, *conv_n;
    uint32_t *indices, *faces, *engine_faces;
    uint8_t *buffer;
    int frame;

    CHECK_OK(dsnet_model_load_demo("demo", NULL, &model));
    if (!model) return 1;
    v = dsnet_model_num_vertices(model);
    j = dsnet_model_num_joints(model);
    f = dsnet_model_num_faces(model);
    CHECK_OK(dsnet_character_new(model, NULL, 0, &ch));
    for (frame = 0; frame < 3; frame++) {
        for (i = 0; i < 72; i++) pose[i] = 0.3f * sinf(0.37f * (float)i + 0.21f * (float)frame);
        transl[2] = 0.3f * (float)frame;
        CHECK_OK(dsnet_character_step(ch, pose, 72, transl, NULL, 0));
    }
    e = v + COPIES;
    verts = malloc(3 * v * sizeof *verts);
    normals = malloc(3 * v * sizeof *normals);
    offsets = malloc(3 * v * sizeof *offsets);
    rv = malloc(3 * e * sizeof *rv);
    rn = malloc(3 * e * sizeof *rn);
    ro = malloc(3 * e * sizeof *ro);
    conv_p = malloc(3 * v * sizeof *conv_p);
    conv_n = malloc(3 * v * sizeof *conv_n);
    indices = malloc(e * sizeof *indices);
    faces = malloc(3 * f * sizeof *faces);
    engine_faces = malloc(3 * f * sizeof *engine_faces);
    buffer = malloc(e * STRIDE + 1);
    if (!verts || !normals || !offsets || !rv || !rn || !ro || !conv_p || !conv_n || !indices || !faces ||
        !engine_faces || !buffer)
        return 1;
    CHECK_OK(dsnet_character_get_vertices(ch, verts, 3 * v));
    CHECK_OK(dsnet_character_get_normals(ch, normals, 3 * v));
    CHECK_OK(dsnet_character_get_dynamic_offsets(ch, offsets, 3 * v));

    /* The remap: the model's vertices reversed, then copies of vertices 0, 1, ... */
    for (i = 0; i < v; i++) indices[i] = (uint32_t)(v - 1 - i);
    for (i = 0; i < COPIES; i++) indices[v + i] = (uint32_t)i;
    CHECK_OK(dsnet_vertex_remap_new(model, indices, e, &remap));
    CHECK(dsnet_vertex_remap_num_vertices(remap) == e);
    CHECK(dsnet_vertex_remap_num_vertices(NULL) == 0);
    CHECK_OK(dsnet_character_get_vertices_remapped(ch, remap, rv, 3 * e));
    CHECK_OK(dsnet_character_get_normals_remapped(ch, remap, rn, 3 * e));
    CHECK_OK(dsnet_character_get_dynamic_offsets_remapped(ch, remap, ro, 3 * e));
    for (i = 0; i < e; i++)
        for (k = 0; k < 3; k++) {
            size_t m = 3 * indices[i] + k;
            bad += rv[3 * i + k] != verts[m] || rn[3 * i + k] != normals[m] || ro[3 * i + k] != offsets[m];
        }
    CHECK(bad == 0);
    CHECK(ro[0] != 0.0f || ro[1] != 0.0f || ro[2] != 0.0f); /* the demo dynamics move the body */

    /* Remap errors: each names the problem; *out_remap is not written. */
    indices[2] = (uint32_t)v;
    CHECK_STATUS(dsnet_vertex_remap_new(model, indices, e, &untouched), DSNET_STATUS_INVALID_ARGUMENT,
                 "engine vertex 2 maps to model vertex 6890, out of range 0..6890");
    CHECK(untouched == (dsnet_vertex_remap *)&checks);
    indices[2] = (uint32_t)(v - 3);
    CHECK_STATUS(dsnet_vertex_remap_new(model, indices, 0, &untouched), DSNET_STATUS_INVALID_ARGUMENT, "empty");
    CHECK_STATUS(dsnet_vertex_remap_new(model, NULL, 5, &untouched), DSNET_STATUS_NULL_POINTER, "indices");
    CHECK_STATUS(dsnet_vertex_remap_new(NULL, indices, 5, &untouched), DSNET_STATUS_NULL_POINTER, "model");
    CHECK_STATUS(dsnet_character_get_vertices_remapped(ch, remap, rv, 3 * e - 1), DSNET_STATUS_BUFFER_TOO_SMALL,
                 "needed");
    CHECK_STATUS(dsnet_character_get_normals_remapped(ch, NULL, rn, 3 * e), DSNET_STATUS_NULL_POINTER, "remap");

    /* An Unreal vertex buffer: f32 position at byte 1 (unaligned), f16 normal at 13, bytes 19.. untouched. */
    {
        dsnet_vertex_layout layout = dsnet_vertex_layout_default();
        size_t bad_p = 0, bad_n = 0, bad_gap = 0;
        layout.stride = STRIDE;
        layout.position_offset = 1;
        layout.position_format = DSNET_VERTEX_FORMAT_F32;
        layout.normal_offset = 13;
        layout.normal_format = DSNET_VERTEX_FORMAT_F16;
        layout.frame = DSNET_OUTPUT_FRAME_UNREAL;
        memset(buffer, 0xAB, e * STRIDE + 1);
        CHECK_OK(dsnet_character_write_vertex_buffer(ch, &layout, remap, buffer, e * STRIDE + 1));
        CHECK_OK(dsnet_output_frame_convert_points(DSNET_OUTPUT_FRAME_UNREAL, verts, 3 * v, conv_p, 3 * v));
        CHECK_OK(dsnet_output_frame_convert_directions(DSNET_OUTPUT_FRAME_UNREAL, normals, 3 * v, conv_n, 3 * v));
        for (i = 0; i < e; i++) {
            const uint8_t *vx = buffer + i * STRIDE;
            size_t m = 3 * indices[i];
            for (k = 0; k < 3; k++) {
                bad_p += read_f32(vx + 1 + 4 * k) != conv_p[m + k];
                /* f16 rounding: half an ulp of a unit value, 2^-12 */
                bad_n += fabsf(half_to_float(read_u16(vx + 13 + 2 * k)) - conv_n[m + k]) > 2.5e-4f;
            }
            bad_gap += vx[0] != 0xAB;
            for (k = 19; k < STRIDE; k++) bad_gap += vx[k] != 0xAB;
        }
        CHECK(bad_p == 0);
        CHECK(bad_n == 0);
        CHECK(bad_gap == 0 && buffer[e * STRIDE] == 0xAB);
        /* Unreal: z up in centimetres; SMPL y up in metres. */
        CHECK(fabsf(conv_p[2] - 100.0f * verts[1]) < 1e-3f && conv_p[1] == -100.0f * verts[0]);

        /* Without a remap: the model's vertices; SMPL f32 positions only equal the plain vertices. */
        layout = dsnet_vertex_layout_default();
        CHECK_OK(dsnet_character_write_vertex_buffer(ch, &layout, NULL, buffer, 12 * v));
        CHECK(memcmp(buffer, verts, 12 * v) == 0);

        /* Layout and buffer errors name the field; the buffer is not written. */
        memset(buffer, 0x11, 12 * v);
        layout.struct_size = 8;
        CHECK_STATUS(dsnet_character_write_vertex_buffer(ch, &layout, NULL, buffer, 12 * v),
                     DSNET_STATUS_INVALID_ARGUMENT, "layout.struct_size is 8");
        layout = dsnet_vertex_layout_default();
        layout.stride = 0;
        CHECK_STATUS(dsnet_character_write_vertex_buffer(ch, &layout, NULL, buffer, 12 * v),
                     DSNET_STATUS_INVALID_ARGUMENT, "layout.stride is 0");
        layout = dsnet_vertex_layout_default();
        layout.position_format = 7;
        CHECK_STATUS(dsnet_character_write_vertex_buffer(ch, &layout, NULL, buffer, 12 * v),
                     DSNET_STATUS_INVALID_ARGUMENT, "layout.position_format is 7");
        layout = dsnet_vertex_layout_default();
        layout.frame = 9;
        CHECK_STATUS(dsnet_character_write_vertex_buffer(ch, &layout, NULL, buffer, 12 * v),
                     DSNET_STATUS_INVALID_ARGUMENT, "layout.frame is 9");
        layout = dsnet_vertex_layout_default();
        layout.normal_format = DSNET_VERTEX_FORMAT_F32;
        CHECK_STATUS(dsnet_character_write_vertex_buffer(ch, &layout, NULL, buffer, 12 * v),
                     DSNET_STATUS_INVALID_ARGUMENT, "layout.normal_offset 0 overlaps the position");
        layout = dsnet_vertex_layout_default();
        layout.stride = 13;
        layout.position_offset = 2;
        CHECK_STATUS(dsnet_character_write_vertex_buffer(ch, &layout, NULL, buffer, 12 * v),
                     DSNET_STATUS_INVALID_ARGUMENT, "layout.position_offset is 2");
        layout = dsnet_vertex_layout_default();
        CHECK_STATUS(dsnet_character_write_vertex_buffer(ch, &layout, NULL, buffer, 12 * v - 1),
                     DSNET_STATUS_BUFFER_TOO_SMALL, "bytes");
        CHECK_STATUS(dsnet_character_write_vertex_buffer(ch, NULL, NULL, buffer, 12 * v), DSNET_STATUS_NULL_POINTER,
                     "layout");
        for (i = 0, bad = 0; i < 12 * v; i++) bad += buffer[i] != 0x11;
        CHECK(bad == 0);
    }

    /* Transforms: T' maps converted rest joints to converted posed joints. Winding. */
    {
        float *t = malloc(16 * j * sizeof *t), *tc = malloc(16 * j * sizeof *tc);
        float *rest = malloc(3 * j * sizeof *rest), *joints = malloc(3 * j * sizeof *joints);
        float *rest_c = malloc(3 * j * sizeof *rest_c), *joints_c = malloc(3 * j * sizeof *joints_c);
        double worst = 0.0;
        if (!t || !tc || !rest || !joints || !rest_c || !joints_c) return 1;
        CHECK_OK(dsnet_character_get_skinning_transforms(ch, t, 16 * j));
        CHECK_OK(dsnet_character_get_rest_joints(ch, rest, 3 * j));
        CHECK_OK(dsnet_character_get_joints(ch, joints, 3 * j));
        CHECK_OK(dsnet_output_frame_convert_transforms(DSNET_OUTPUT_FRAME_UNITY, t, 16 * j, tc, 16 * j));
        CHECK_OK(dsnet_output_frame_convert_points(DSNET_OUTPUT_FRAME_UNITY, rest, 3 * j, rest_c, 3 * j));
        CHECK_OK(dsnet_output_frame_convert_points(DSNET_OUTPUT_FRAME_UNITY, joints, 3 * j, joints_c, 3 * j));
        for (i = 0; i < j; i++)
            for (k = 0; k < 3; k++) {
                const float *m = tc + 16 * i + 4 * k;
                double got = m[0] * rest_c[3 * i] + m[1] * rest_c[3 * i + 1] + m[2] * rest_c[3 * i + 2] + m[3];
                double d = fabs(got - joints_c[3 * i + k]);
                if (d > worst) worst = d;
            }
        CHECK(worst < 2e-5);
        CHECK_STATUS(dsnet_output_frame_convert_transforms(DSNET_OUTPUT_FRAME_UNITY, t, 15, tc, 16 * j),
                     DSNET_STATUS_WRONG_LENGTH, "not whole rows of 16");
        CHECK_STATUS(dsnet_output_frame_convert_points(3, rest, 3, rest_c, 3), DSNET_STATUS_INVALID_ARGUMENT,
                     "frame is 3");
        CHECK_STATUS(dsnet_output_frame_convert_points(DSNET_OUTPUT_FRAME_SMPL, rest, 6, rest + 3, 6),
                     DSNET_STATUS_INVALID_ARGUMENT, "overlap");
        free(t);
        free(tc);
        free(rest);
        free(joints);
        free(rest_c);
        free(joints_c);
    }
    CHECK(dsnet_output_frame_flips_winding(DSNET_OUTPUT_FRAME_SMPL) == 0);
    CHECK(dsnet_output_frame_flips_winding(DSNET_OUTPUT_FRAME_UNITY) == 1);
    CHECK(dsnet_output_frame_flips_winding(DSNET_OUTPUT_FRAME_UNREAL) == 1);
    CHECK(dsnet_output_frame_flips_winding(42) == -1);
    CHECK_OK(dsnet_model_faces(model, faces, 3 * f));
    CHECK_OK(dsnet_model_faces_in_frame(model, DSNET_OUTPUT_FRAME_UNREAL, engine_faces, 3 * f));
    for (i = 0, bad = 0; i < f; i++)
        bad += engine_faces[3 * i] != faces[3 * i] || engine_faces[3 * i + 1] != faces[3 * i + 2] ||
               engine_faces[3 * i + 2] != faces[3 * i + 1];
    CHECK(bad == 0);
    CHECK_OK(dsnet_output_frame_fix_winding(DSNET_OUTPUT_FRAME_UNREAL, engine_faces, 3 * f));
    CHECK(memcmp(engine_faces, faces, 3 * f * sizeof *faces) == 0); /* twice is the identity */
    CHECK_OK(dsnet_model_faces_in_frame(model, DSNET_OUTPUT_FRAME_SMPL, engine_faces, 3 * f));
    CHECK(memcmp(engine_faces, faces, 3 * f * sizeof *faces) == 0);
    CHECK_STATUS(dsnet_output_frame_fix_winding(DSNET_OUTPUT_FRAME_UNITY, engine_faces, 4),
                 DSNET_STATUS_WRONG_LENGTH, "not whole triangles");

    /* The root helpers: SMPL root -> engine pelvis transform -> SMPL root, and stepping with it. */
    {
        float rest[72], root[3] = {0.4f, -1.1f, 0.3f}, tr[3] = {1.0f, 0.05f, -2.0f};
        float rot[9], pos[3], back_root[3], back_tr[3], joints[72], q[4], qroot[3], qtr[3];
        float turn[9] = {0, -1, 0, 1, 0, 0, 0, 0, 1}, h = 0.70710678f;
        CHECK_OK(dsnet_character_get_rest_joints(ch, rest, 3 * j));
        CHECK_OK(dsnet_root_to_engine(DSNET_OUTPUT_FRAME_UNREAL, root, tr, rest, rot, pos));
        CHECK_OK(dsnet_root_from_engine(DSNET_OUTPUT_FRAME_UNREAL, rot, pos, rest, back_root, back_tr));
        for (k = 0; k < 3; k++) CHECK(fabsf(back_root[k] - root[k]) < 1e-5f && fabsf(back_tr[k] - tr[k]) < 1e-5f);
        memcpy(pose, back_root, sizeof back_root);
        CHECK_OK(dsnet_character_step(ch, pose, 72, back_tr, NULL, 0));
        CHECK_OK(dsnet_character_get_joints(ch, joints, 3 * j));
        /* The pelvis, in Unreal centimetres, is where the engine asked. */
        CHECK(fabsf(100.0f * joints[2] - pos[0]) < 1e-3f && fabsf(-100.0f * joints[0] - pos[1]) < 1e-3f &&
              fabsf(100.0f * joints[1] - pos[2]) < 1e-3f);
        q[0] = 0.0f; q[1] = 0.0f; q[2] = h; q[3] = h; /* 90 degrees about Unreal's up */
        CHECK_OK(dsnet_root_from_engine_quaternion(DSNET_OUTPUT_FRAME_UNREAL, q, pos, rest, qroot, qtr));
        CHECK_OK(dsnet_root_from_engine(DSNET_OUTPUT_FRAME_UNREAL, turn, pos, rest, back_root, back_tr));
        for (k = 0; k < 3; k++) CHECK(fabsf(qroot[k] - back_root[k]) < 1e-6f && qtr[k] == back_tr[k]);
        CHECK(fabsf(qroot[1] + 1.5707963f) < 1e-5f); /* about SMPL's up, mirrored: -90 degrees */
        turn[0] = 2.0f;
        CHECK_STATUS(dsnet_root_from_engine(DSNET_OUTPUT_FRAME_UNITY, turn, pos, rest, back_root, back_tr),
                     DSNET_STATUS_INVALID_ARGUMENT, "rotation: not a rotation matrix");
        CHECK_STATUS(dsnet_root_from_engine(DSNET_OUTPUT_FRAME_UNITY, NULL, pos, rest, back_root, back_tr),
                     DSNET_STATUS_NULL_POINTER, "rotation");
        q[0] = q[1] = q[2] = q[3] = 0.0f;
        CHECK_STATUS(dsnet_root_from_engine_quaternion(DSNET_OUTPUT_FRAME_UNITY, q, pos, rest, qroot, qtr),
                     DSNET_STATUS_INVALID_ARGUMENT, "quaternion");
    }

    dsnet_vertex_remap_free(remap);
    dsnet_vertex_remap_free(NULL);
    dsnet_character_free(ch);
    dsnet_model_free(model);
    free(verts);
    free(normals);
    free(offsets);
    free(rv);
    free(rn);
    free(ro);
    free(conv_p);
    free(conv_n);
    free(indices);
    free(faces);
    free(engine_faces);
    free(buffer);
    printf("C engine mesh test: %d checks, %d failed\n", checks, failures);
    return failures == 0 ? 0 : 1;
}
