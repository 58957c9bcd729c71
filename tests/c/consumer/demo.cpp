// The consumer demo (demo.c) through the C++ wrapper dsnet.hpp: must print the same line.
#include "dsnet.hpp"

#include <cmath>
#include <cstdio>
#include <vector>

int main() {
    try {
        dsnet::Model model = dsnet::Model::load_demo("demo");
        const float betas[2] = {0.5f, -0.2f};
        dsnet::Character ch = model.character(betas);
        std::vector<float> pose(3 * model.num_joints(), 0.0f), vertices(3 * model.num_vertices());
        for (int frame = 0; frame < 60; frame++) {
            pose[3 * 18 + 2] = 0.4f * std::sin(static_cast<float>(frame) / 6.0f);
            const std::vector<float> transl = {0.0f, 0.0f, static_cast<float>(frame) / 60.0f};
            ch.step(pose, transl, vertices);
        }
        const dsnet::Matrix<float> offsets = ch.dynamic_offsets();
        double total = 0.0;
        for (std::size_t i = 0; i < offsets.rows(); i++) {
            const double x = offsets(i, 0), y = offsets(i, 1), z = offsets(i, 2);
            total += std::sqrt(x * x + y * y + z * z);
        }
        std::printf("libdsnet %s, %zu vertices: vertex 0 at (%.6f, %.6f, %.6f) m, sum |offset| %.6f m\n",
                    dsnet_version(), model.num_vertices(), vertices[0], vertices[1], vertices[2], total);
        return total > 0.0 ? 0 : 1;
    } catch (const dsnet::Error &e) {
        std::fprintf(stderr, "%s\n", e.what());
        return 1;
    }
}
