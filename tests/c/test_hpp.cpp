// The C++ wrapper include/dsnet.hpp, checked against the C API it wraps (the reference: the same
// calls made directly through dsnet.h). Built by .ci/check-install with -std=c++17 -Wall -Wextra
// -Wpedantic -Werror and run under AddressSanitizer (with leak detection): every path, including
// the throwing ones, must free what it made.
// Usage: test_hpp KERAS_SMALL_DSNET_SAFETENSORS   (tests/fixtures/keras_small.dsnet.safetensors)
#include "dsnet.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <type_traits>
#include <vector>

static int checks = 0, failures = 0;
#define CHECK(cond)                                                                                  \
    do {                                                                                             \
        checks++;                                                                                    \
        if (!(cond)) {                                                                               \
            failures++;                                                                              \
            std::fprintf(stderr, "%s:%d: check failed: %s (last error: \"%s\")\n", __FILE__, __LINE__, \
                         #cond, dsnet_last_error());                                                 \
        }                                                                                            \
    } while (0)

// The call must throw dsnet::Error with `status` and a message containing `needle` that is the
// thread's last error (or, for checks the wrapper makes itself, just contains `needle`).
#define CHECK_THROWS(call, expected_status, needle)                                                  \
    do {                                                                                             \
        checks++;                                                                                    \
        try {                                                                                        \
            (void)(call);                                                                            \
            failures++;                                                                              \
            std::fprintf(stderr, "%s:%d: %s did not throw\n", __FILE__, __LINE__, #call);            \
        } catch (const dsnet::Error &e) {                                                            \
            if (e.status() != (expected_status) || e.message().find(needle) == std::string::npos) { \
                failures++;                                                                          \
                std::fprintf(stderr, "%s:%d: %s threw %s\n", __FILE__, __LINE__, #call, e.what());   \
            }                                                                                        \
        }                                                                                            \
    } while (0)

static_assert(!std::is_copy_constructible_v<dsnet::Model>, "move-only");
static_assert(!std::is_copy_assignable_v<dsnet::Character>, "move-only");
static_assert(std::is_nothrow_move_constructible_v<dsnet::Batch>, "noexcept moves");
static_assert(std::is_nothrow_move_assignable_v<dsnet::Network>, "noexcept moves");
static_assert(sizeof(dsnet::Model) == sizeof(dsnet_model *), "a Model is just its handle");

int main(int argc, char **argv) {
    if (argc != 2) {
        std::fprintf(stderr, "usage: test_hpp KERAS_SMALL_DSNET_SAFETENSORS\n");
        return 2;
    }

    // The params struct's defaults are the library's.
    {
        const dsnet_model_params c = dsnet_model_default_params();
        const dsnet_model_params w = dsnet::ModelParams{}.to_c();
        CHECK(std::memcmp(&c, &w, sizeof c) == 0);
        const dsnet::ModelParams back = dsnet::ModelParams::from_c(c);
        CHECK(back.isa == dsnet::Isa::Auto && back.threads == c.threads &&
              back.pose_blend_shapes == dsnet::WeightStorage::AsStored &&
              back.decoder_compute == dsnet::DecoderCompute::F32);
    }

    // Loads: a failure throws the status and the library's message, and leaves the target alone.
    CHECK_THROWS(dsnet::Model::load("/nonexistent/body.safetensors"), DSNET_STATUS_IO, "/nonexistent/body.safetensors");
    CHECK_THROWS(dsnet::Model::load_demo("no-such-demo"), DSNET_STATUS_INVALID_ARGUMENT, "no-such-demo");
    dsnet::Model model = dsnet::Model::load_demo("demo");
    {
        dsnet::Model kept = dsnet::Model::load_demo("");
        dsnet_model *before = kept.get();
        CHECK(dsnet::Model::try_load("/nonexistent", nullptr, {}, kept) == DSNET_STATUS_IO);
        CHECK(kept.get() == before && !kept.has_dynamics());
        CHECK(std::string(dsnet_last_error()).find("/nonexistent") != std::string::npos);
    }
    CHECK(model.num_vertices() == dsnet_model_num_vertices(model.get()) && model.num_vertices() == 6890);
    CHECK(model.num_joints() == 24 && model.has_dynamics() && model.frame_rate() > 0);
    const std::size_t V = model.num_vertices(), J = model.num_joints();
    {
        dsnet::Matrix<std::uint32_t> faces = model.faces();
        std::vector<std::uint32_t> c_faces(3 * dsnet_model_num_faces(model.get()));
        CHECK(dsnet_model_faces(model.get(), c_faces.data(), c_faces.size()) == DSNET_STATUS_OK);
        CHECK(faces.rows() == model.num_faces() && faces.cols() == 3 && faces.values() == c_faces);
        std::vector<std::string> names = model.joint_names();
        CHECK(names.size() == J && names[0] == "pelvis" && names[18] == "left_elbow");
        std::vector<std::int32_t> parents = model.joint_parents();
        CHECK(parents.size() == J && parents[0] == -1);
        CHECK(model.params().threads == 0);
    }

    // A character through the wrapper against one through the C API, same inputs: identical.
    const float betas[2] = {0.5f, -0.2f};
    dsnet::Character ch = model.character(betas);
    dsnet_character *raw = nullptr;
    CHECK(dsnet_character_new(model.get(), betas, 2, &raw) == DSNET_STATUS_OK);
    std::vector<float> pose(3 * J, 0.0f), c_vertices(3 * V), c_offsets(3 * V), c_transforms(16 * J);
    dsnet::Matrix<float> vertices;
    for (int frame = 0; frame < 20; frame++) {
        pose[3 * 18 + 2] = 0.4f * std::sin(static_cast<float>(frame) / 6.0f);
        const float transl[3] = {0.0f, 0.0f, static_cast<float>(frame) / 60.0f};
        vertices = ch.step(pose, transl);
        CHECK(dsnet_character_step(raw, pose.data(), pose.size(), transl, c_vertices.data(), c_vertices.size()) ==
              DSNET_STATUS_OK);
    }
    CHECK(vertices.rows() == V && vertices.cols() == 3 && vertices.values() == c_vertices);
    CHECK(ch.vertices().values() == c_vertices);
    CHECK(dsnet_character_get_dynamic_offsets(raw, c_offsets.data(), c_offsets.size()) == DSNET_STATUS_OK);
    dsnet::Matrix<float> offsets = ch.dynamic_offsets();
    CHECK(offsets.shape()[0] == V && offsets.shape()[1] == 3 && offsets.values() == c_offsets);
    CHECK(dsnet_character_get_skinning_transforms(raw, c_transforms.data(), c_transforms.size()) == DSNET_STATUS_OK);
    dsnet::Matrix<float> transforms = ch.skinning_transforms();
    CHECK(transforms.rows() == J && transforms.cols() == 16 && transforms.values() == c_transforms);
    CHECK(ch.joints().rows() == J && ch.normals().rows() == V && ch.rest_offsets().rows() == V);
    CHECK(ch.latent().size() == model.latent_width() && ch.frame_index() == 20);
    CHECK(vertices(0, 0) == c_vertices[0] && vertices.row(1)[2] == c_vertices[5]);

    // Errors: the library's (status + message = dsnet_last_error()), and the wrapper's own.
    CHECK_THROWS(ch.step(dsnet::span<const float>(pose.data(), pose.size() - 1), std::vector<float>(3, 0.0f)),
                 DSNET_STATUS_WRONG_LENGTH, "pose");
    CHECK_THROWS(ch.step(pose, std::vector<float>(2, 0.0f)), DSNET_STATUS_WRONG_LENGTH, "transl");
    {
        std::vector<float> bad = pose;
        bad[4] = NAN;
        const float zero[3] = {0, 0, 0};
        std::vector<float> out(3 * V);
        const dsnet_status s = ch.try_step(bad, zero, out);
        CHECK(s == DSNET_STATUS_NON_FINITE && ch.frame_index() == 20);  // refused, unchanged
        static_assert(noexcept(ch.try_step(bad, zero, out)), "the try_ forms do not throw");
        try {
            ch.step(bad, std::vector<float>(3, 0.0f));
            CHECK(false);
        } catch (const dsnet::Error &e) {
            CHECK(e.status() == DSNET_STATUS_NON_FINITE && e.message() == dsnet_last_error());
            CHECK(std::string(e.what()).rfind("DSNET_STATUS_NON_FINITE: ", 0) == 0);
        }
    }

    // State: save, step on, restore, step again: the same frame.
    {
        const std::vector<std::uint8_t> blob = ch.save_state();
        const float transl[3] = {0.0f, 0.0f, 0.5f};
        dsnet::Matrix<float> first = ch.step(pose, transl);
        ch.restore_state(blob);
        dsnet::Matrix<float> again = ch.step(pose, transl);
        CHECK(first.values() == again.values());
        dsnet::Character copy = ch.clone();
        CHECK(copy.frame_index() == ch.frame_index() && copy.get() != ch.get());
        CHECK_THROWS(ch.restore_state(dsnet::span<const std::uint8_t>(blob.data(), blob.size() / 2)),
                     DSNET_STATUS_MALFORMED_FILE, "truncated");
    }

    // Moves: ownership moves, the moved-from object is empty and frees nothing.
    {
        dsnet::Character moved = std::move(ch);
        CHECK(!ch && moved && moved.num_vertices() == V);
        ch = std::move(moved);
        CHECK(ch && !moved);
        dsnet_character *released = moved.release();
        CHECK(released == nullptr);
        dsnet::Character owner(raw, model);  // takes the C handle: freed at scope end
        raw = nullptr;
        CHECK(owner.frame_index() == 20 && owner.vertices().values() == c_vertices);
    }

    // Batch: two characters, against single steps (f32 rounding); a NaN pose is refused alone.
    {
        dsnet::Batch batch = dsnet::Batch::create(model, 2);
        CHECK(batch.capacity() == 2);
        dsnet::Character a = model.character(), b = model.character(betas), a1 = model.character(),
                         b1 = model.character(betas);
        std::vector<float> poses(2 * 3 * J, 0.0f), transls = {0, 0, 0, 1, 0, 0}, out(2 * 3 * V);
        poses[3 * J + 3 * 18 + 2] = 0.3f;
        std::vector<dsnet_status> statuses(2, DSNET_STATUS_PANIC);
        dsnet_character *handles[2] = {a.get(), b.get()};
        CHECK(batch.step(handles, poses, transls, statuses, out) == 2);
        CHECK(statuses[0] == DSNET_STATUS_OK && statuses[1] == DSNET_STATUS_OK);
        dsnet::Matrix<float> va = a1.step(dsnet::span<const float>(poses.data(), 3 * J), {transls.data(), 3});
        dsnet::Matrix<float> vb = b1.step(dsnet::span<const float>(poses.data() + 3 * J, 3 * J), {transls.data() + 3, 3});
        float worst = 0.0f;
        for (std::size_t i = 0; i < 3 * V; i++) {
            worst = std::fmax(worst, std::fabs(out[i] - va.data()[i]));
            worst = std::fmax(worst, std::fabs(out[3 * V + i] - vb.data()[i]));
        }
        CHECK(worst < 1e-4f);
        poses[0] = NAN;
        CHECK(batch.step(handles, poses, transls, statuses, out) == 1);
        CHECK(statuses[0] == DSNET_STATUS_NON_FINITE && statuses[1] == DSNET_STATUS_OK);
        CHECK(batch.error(0) != nullptr && batch.error(1) == nullptr);
        CHECK_THROWS(batch.step(handles, dsnet::span<const float>(poses.data(), 3), transls, statuses, out),
                     DSNET_STATUS_WRONG_LENGTH, "poses");
    }

    // Network: run over frames equals step after step.
    {
        CHECK_THROWS(dsnet::Network::load("/nonexistent.dsnet.safetensors"), DSNET_STATUS_IO, "/nonexistent");
        dsnet::Network net = dsnet::Network::load(argv[1]);
        dsnet::Network twin = net.clone();
        const std::size_t frames = 5, in = net.input_width(), outw = net.output_width();
        std::vector<float> inputs(frames * in);
        for (std::size_t i = 0; i < inputs.size(); i++) inputs[i] = 0.01f * static_cast<float>(i % 17) - 0.05f;
        dsnet::Matrix<float> all = net.run(inputs, frames);
        CHECK(all.rows() == frames && all.cols() == outw);
        bool same = true;
        for (std::size_t f = 0; f < frames; f++) {
            std::vector<float> y = twin.step(dsnet::span<const float>(inputs.data() + f * in, in));
            same = same && std::memcmp(y.data(), all.data() + f * outw, outw * sizeof(float)) == 0;
        }
        CHECK(same);
        CHECK(net.latent() == twin.latent());
        net.reset();
        CHECK_THROWS(net.step(dsnet::span<const float>(inputs.data(), in - 1)), DSNET_STATUS_WRONG_LENGTH, "input");
    }

    std::printf("C++ wrapper: %d checks, %d failed\n", checks, failures);
    return failures == 0 ? 0 : 1;
}
