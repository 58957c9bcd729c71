// Proves include/dsnet.h compiles as C++ (extern "C" linkage, no C-only constructs) and links:
// compiled with the system C++ compiler by tests/capi/capi_c.rs, with -Wall -Wextra -Werror -pedantic.
#include "dsnet.h"

#include <cstdio>
#include <cstring>
#include <vector>

int main() {
    int failures = 0;
    if (std::strcmp(dsnet_version(), DSNET_VERSION_STRING) != 0) failures++;
    if (dsnet_version_number() != DSNET_VERSION_NUMBER) failures++;

    dsnet_model_params params = dsnet_model_default_params();
    params.isa = DSNET_ISA_SCALAR;
    dsnet_model *model = nullptr;
    dsnet_status status = dsnet_model_load(nullptr, &params, &model);
    if (status != DSNET_STATUS_OK) failures++;

    dsnet_character *character = nullptr;
    if (dsnet_character_new(model, nullptr, 0, &character) != DSNET_STATUS_OK) failures++;
    std::vector<float> pose(3 * dsnet_model_num_joints(model), 0.0f);
    std::vector<float> vertices(3 * dsnet_model_num_vertices(model));
    const float transl[3] = {0.0f, 0.0f, 0.0f};
    if (dsnet_character_step(character, pose.data(), pose.size(), transl, vertices.data(),
                             vertices.size()) != DSNET_STATUS_OK)
        failures++;
    // A typed status converts to int for the string functions.
    status = dsnet_character_step(character, pose.data(), pose.size() - 1, transl, vertices.data(),
                                  vertices.size());
    if (status != DSNET_STATUS_WRONG_LENGTH) failures++;
    if (std::strcmp(dsnet_status_name(status), "DSNET_STATUS_WRONG_LENGTH") != 0) failures++;
    if (std::strstr(dsnet_last_error(), "pose") == nullptr) failures++;

    // A batch of one, with the per-character statuses typed as dsnet_status.
    dsnet_batch *batch = nullptr;
    if (dsnet_batch_new(model, 1, &batch) != DSNET_STATUS_OK) failures++;
    dsnet_status statuses[1] = {DSNET_STATUS_PANIC};
    size_t stepped = 0;
    if (dsnet_batch_step(batch, &character, 1, pose.data(), pose.size(), transl, 3, statuses, 1,
                         vertices.data(), vertices.size(), &stepped) != DSNET_STATUS_OK ||
        statuses[0] != DSNET_STATUS_OK || stepped != 1 || dsnet_batch_error(batch, 0) != nullptr)
        failures++;
    dsnet_batch_free(batch);
    dsnet_model_params got = dsnet_model_default_params();
    if (dsnet_model_get_params(model, &got) != DSNET_STATUS_OK || got.isa != DSNET_ISA_SCALAR) failures++;
    if (dsnet_model_has_dynamics(model) != 0) failures++;
    dsnet_network *network = nullptr;
    if (dsnet_network_load(nullptr, nullptr, &network) != DSNET_STATUS_NULL_POINTER || network != nullptr)
        failures++;
    dsnet_network_free(network);

    dsnet_character_free(character);
    dsnet_model_free(model);
    std::printf("C++ header test: %s\n", failures == 0 ? "passed" : "FAILED");
    return failures == 0 ? 0 : 1;
}
