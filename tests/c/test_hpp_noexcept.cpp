// dsnet.hpp in a build without exceptions (-fno-exceptions, as some engines build): only the
// try_ forms exist, each returns the status, and the RAII classes still free everything.
// Built and run by .ci/check-install with -Wall -Wextra -Wpedantic -Werror -fno-exceptions.
#include "dsnet.hpp"

#include <cstdio>
#include <cstring>
#include <vector>

#if DSNET_HPP_EXCEPTIONS
#error "compile this test with -fno-exceptions"
#endif

int main() {
    int failures = 0;
    dsnet::Model model;
    if (dsnet::Model::try_load_demo("no-such-demo", {}, model) != DSNET_STATUS_INVALID_ARGUMENT || model) failures++;
    if (std::strstr(dsnet_last_error(), "no-such-demo") == nullptr) failures++;
    if (dsnet::Model::try_load_demo("demo", {}, model) != DSNET_STATUS_OK || !model) return 1;
    dsnet::Character ch;
    if (dsnet::Character::try_create(model, {}, ch) != DSNET_STATUS_OK) return 1;
    std::vector<float> pose(3 * model.num_joints(), 0.0f), vertices(3 * model.num_vertices());
    const float transl[3] = {0.0f, 0.0f, 0.0f};
    for (int frame = 0; frame < 5; frame++)
        if (ch.try_step(pose, transl, vertices) != DSNET_STATUS_OK) failures++;
    std::vector<float> direct(3 * model.num_vertices());
    if (ch.try_vertices(direct) != DSNET_STATUS_OK || direct != vertices) failures++;
    if (ch.try_step(dsnet::span<const float>(pose.data(), 3), transl, vertices) != DSNET_STATUS_WRONG_LENGTH) failures++;
    if (ch.frame_index() != 5) failures++;
    dsnet::Batch batch;
    if (dsnet::Batch::try_create(model, 4, batch) != DSNET_STATUS_OK || batch.capacity() != 4) failures++;
    std::printf("C++ wrapper without exceptions: %s\n", failures == 0 ? "passed" : "FAILED");
    return failures == 0 ? 0 : 1;
}
