// Many characters stepped on the engine's own worker threads, as a game engine's job system
// would: libdsnet starts no thread (params.threads = 0); one shared, immutable dsnet::Model; each
// frame, the workers take characters from a shared counter, so a character is stepped by whichever
// worker picks it up (it moves between threads, one at a time); a barrier ends the frame. Every
// character's result is then checked bit for bit against the same character stepped on one
// thread (steps are deterministic).
//
// Build (after bindings/c/install.sh, or against the build tree with -I include -L target/release):
//   c++ -std=c++17 -O2 -pthread examples/engine_threads.cpp -I include -L target/release -ldsnet -o engine_threads
//   LD_LIBRARY_PATH=target/release ./engine_threads [characters=32] [workers=4] [frames=30]
// .ci/check-install builds and runs it under ThreadSanitizer.
#include "dsnet.hpp"

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <thread>
#include <vector>

namespace {

// A reusable barrier for `count` threads (std::barrier is C++20).
class Barrier {
  public:
    explicit Barrier(std::size_t count) : count_(count) {}
    void wait() {
        std::unique_lock<std::mutex> lock(mutex_);
        const std::size_t generation = generation_;
        if (++waiting_ == count_) {
            waiting_ = 0;
            generation_++;
            cv_.notify_all();
        } else {
            cv_.wait(lock, [&] { return generation != generation_; });
        }
    }

  private:
    std::mutex mutex_;
    std::condition_variable cv_;
    std::size_t count_, waiting_ = 0, generation_ = 0;
};

// Character c's pose and translation at `frame`: a different swing per character.
void motion(std::size_t c, int frame, std::size_t joints, std::vector<float> &pose, float transl[3]) {
    std::fill(pose.begin(), pose.end(), 0.0f);
    const float t = static_cast<float>(frame) / 60.0f, phase = 0.37f * static_cast<float>(c);
    pose[3 * 18 + 2] = 0.5f * std::sin(6.0f * t + phase);   // left elbow
    pose[3 * 19 + 2] = -0.5f * std::sin(5.0f * t + phase);  // right elbow
    pose[3 * 1 + 0] = 0.3f * std::sin(4.0f * t + phase);    // left hip
    (void)joints;
    transl[0] = static_cast<float>(c);
    transl[1] = 0.05f * std::fabs(std::sin(8.0f * t + phase));
    transl[2] = t;
}

}  // namespace

int main(int argc, char **argv) {
    const std::size_t num_characters = argc > 1 ? std::strtoul(argv[1], nullptr, 10) : 32;
    const std::size_t num_workers = argc > 2 ? std::strtoul(argv[2], nullptr, 10) : 4;
    const int frames = argc > 3 ? std::atoi(argv[3]) : 30;
    if (num_characters == 0 || num_workers == 0 || frames <= 0) {
        std::fprintf(stderr, "usage: engine_threads [characters>0] [workers>0] [frames>0]\n");
        return 2;
    }
    try {
        dsnet::ModelParams params;
        params.threads = 0;  // no libdsnet threads: the engine's workers do all the work
        const dsnet::Model model = dsnet::Model::load_demo("demo", params);
        const std::size_t J = model.num_joints(), V = model.num_vertices();
        std::vector<dsnet::Character> characters;
        for (std::size_t c = 0; c < num_characters; c++) {
            const float betas[2] = {0.1f * static_cast<float>(c % 5), -0.1f * static_cast<float>(c % 3)};
            characters.push_back(model.character(betas));
        }
        std::vector<std::vector<float>> vertices(num_characters, std::vector<float>(3 * V));

        // The frame loop on the workers: jobs (characters) handed out by an atomic counter.
        Barrier start(num_workers + 1), done(num_workers + 1);
        std::atomic<std::size_t> next{0};
        std::atomic<int> failures{0};
        int frame = 0;  // written by the main thread between barriers only
        std::vector<std::thread> workers;
        for (std::size_t w = 0; w < num_workers; w++) {
            workers.emplace_back([&] {
                std::vector<float> pose(3 * J);  // per worker, allocated once
                float transl[3];
                for (;;) {
                    start.wait();
                    if (frame < 0) return;
                    for (std::size_t c; (c = next.fetch_add(1)) < num_characters;) {
                        motion(c, frame, J, pose, transl);
                        if (characters[c].try_step(pose, transl, vertices[c]) != DSNET_STATUS_OK) {
                            std::fprintf(stderr, "character %zu: %s\n", c, dsnet_last_error());
                            failures++;
                        }
                    }
                    done.wait();
                }
            });
        }
        const auto t0 = std::chrono::steady_clock::now();
        for (int f = 0; f < frames; f++) {
            frame = f;
            next = 0;
            start.wait();
            done.wait();
        }
        const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        frame = -1;
        start.wait();
        for (std::thread &t : workers) t.join();
        if (failures != 0) return 1;

        // The reference: the same characters stepped one after the other on this thread.
        std::size_t mismatches = 0;
        std::vector<float> pose(3 * J), reference(3 * V);
        float transl[3];
        for (std::size_t c = 0; c < num_characters; c++) {
            const float betas[2] = {0.1f * static_cast<float>(c % 5), -0.1f * static_cast<float>(c % 3)};
            dsnet::Character alone = model.character(betas);
            for (int f = 0; f < frames; f++) {
                motion(c, f, J, pose, transl);
                alone.step(pose, {transl, 3}, reference);
            }
            if (std::memcmp(reference.data(), vertices[c].data(), reference.size() * sizeof(float)) != 0) mismatches++;
        }
        std::printf("engine_threads: %zu characters x %d frames on %zu worker threads (libdsnet threads: %zu): "
                    "%.1f character-frames/s; %zu of %zu characters differ from single-thread stepping\n",
                    num_characters, frames, num_workers, model.threads(),
                    static_cast<double>(num_characters) * frames / seconds, mismatches, num_characters);
        return mismatches == 0 ? 0 : 1;
    } catch (const dsnet::Error &e) {
        std::fprintf(stderr, "engine_threads: %s\n", e.what());
        return 1;
    }
}
