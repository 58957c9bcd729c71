/*
 * libdsnet C++17 wrapper: header-only RAII classes over the C API of dsnet.h.
 *
 *   dsnet::Model      dsnet_model      (shared, immutable; copyable handle is NOT offered: move-only)
 *   dsnet::Character  dsnet_character  (per-character streaming state)
 *   dsnet::Batch      dsnet_batch      (many characters of one model stepped together)
 *   dsnet::Network    dsnet_network    (a dynamics file run on given inputs)
 *
 * Every class is move-only and frees its handle in its destructor. Each fallible call comes in two
 * forms: `f(...)`, which throws dsnet::Error (the status and the library's message) and returns
 * its result, and `try_f(...) noexcept`, which returns the dsnet_status (the message is then in
 * dsnet_last_error()) and writes into caller buffers. With exceptions disabled (-fno-exceptions)
 * only the try_ forms exist. Outputs are std::vector-backed dsnet::Matrix values with their shape
 * (rows x cols: V x 3 vertices, J x 16 skinning transforms, ...) or dsnet::span views of caller
 * memory. docs/C_API.md, "C++", is the guide.
 */
#ifndef DSNET_HPP
#define DSNET_HPP

#include "dsnet.h"

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#if defined(__cpp_exceptions) || defined(__EXCEPTIONS) || defined(_CPPUNWIND)
#define DSNET_HPP_EXCEPTIONS 1
#include <stdexcept>
#else
#define DSNET_HPP_EXCEPTIONS 0
#endif

namespace dsnet {

/* ---- spans and matrices ---- */

/** A view of `size()` contiguous values owned by someone else (std::span for C++17). */
template <class T>
class span {
  public:
    constexpr span() noexcept = default;
    constexpr span(T *data, std::size_t size) noexcept : data_(data), size_(size) {}
    template <std::size_t N>
    constexpr span(T (&array)[N]) noexcept : data_(array), size_(N) {}
    template <class U, std::size_t N>
    constexpr span(std::array<U, N> &array) noexcept : data_(array.data()), size_(N) {}
    template <class U, std::size_t N>
    constexpr span(const std::array<U, N> &array) noexcept : data_(array.data()), size_(N) {}
    template <class U>
    span(std::vector<U> &v) noexcept : data_(v.data()), size_(v.size()) {}
    template <class U>
    span(const std::vector<U> &v) noexcept : data_(v.data()), size_(v.size()) {}

    constexpr T *data() const noexcept { return data_; }
    constexpr std::size_t size() const noexcept { return size_; }
    constexpr bool empty() const noexcept { return size_ == 0; }
    constexpr T &operator[](std::size_t i) const noexcept { return data_[i]; }
    constexpr T *begin() const noexcept { return data_; }
    constexpr T *end() const noexcept { return data_ + size_; }

  private:
    T *data_ = nullptr;
    std::size_t size_ = 0;
};

/** A row-major rows x cols array of values, owning its storage (a std::vector). */
template <class T>
class Matrix {
  public:
    Matrix() = default;
    Matrix(std::size_t rows, std::size_t cols) : values_(rows * cols), rows_(rows), cols_(cols) {}

    std::size_t rows() const noexcept { return rows_; }
    std::size_t cols() const noexcept { return cols_; }
    /** {rows, cols}. */
    std::array<std::size_t, 2> shape() const noexcept { return {rows_, cols_}; }
    std::size_t size() const noexcept { return values_.size(); }
    T *data() noexcept { return values_.data(); }
    const T *data() const noexcept { return values_.data(); }
    T &operator()(std::size_t row, std::size_t col) noexcept { return values_[row * cols_ + col]; }
    const T &operator()(std::size_t row, std::size_t col) const noexcept { return values_[row * cols_ + col]; }
    span<const T> row(std::size_t r) const noexcept { return {values_.data() + r * cols_, cols_}; }
    /** The values, row after row. */
    const std::vector<T> &values() const noexcept { return values_; }
    std::vector<T> &values() noexcept { return values_; }
    operator span<T>() noexcept { return {values_.data(), values_.size()}; }
    operator span<const T>() const noexcept { return {values_.data(), values_.size()}; }

  private:
    std::vector<T> values_;
    std::size_t rows_ = 0, cols_ = 0;
};

/* ---- errors ---- */

/** The status's enumerator name, e.g. "DSNET_STATUS_WRONG_LENGTH". */
inline const char *status_name(dsnet_status status) noexcept { return dsnet_status_name(status); }

/** A copy of the calling thread's last-error message. */
inline std::string last_error() { return dsnet_last_error(); }

#if DSNET_HPP_EXCEPTIONS
/** A failed call: its status and the library's message (what dsnet_last_error() said). */
class Error : public std::runtime_error {
  public:
    Error(dsnet_status status, const std::string &message)
        : std::runtime_error(std::string(dsnet_status_name(status)) + ": " + message),
          status_(status), message_(message) {}
    /** The status the call returned. */
    dsnet_status status() const noexcept { return status_; }
    /** The library's message, without the status name. */
    const std::string &message() const noexcept { return message_; }

  private:
    dsnet_status status_;
    std::string message_;
};

/** Throws Error for any status but DSNET_STATUS_OK, with the thread's last-error message. */
inline void check(dsnet_status status) {
    if (status != DSNET_STATUS_OK) throw Error(status, dsnet_last_error());
}
#endif

/* ---- parameters ---- */

/** Kernel instruction-set level (dsnet_isa). */
enum class Isa : int {
    Auto = DSNET_ISA_AUTO,
    Scalar = DSNET_ISA_SCALAR,
    Avx2 = DSNET_ISA_AVX2,
    Avx512 = DSNET_ISA_AVX512,
    Neon = DSNET_ISA_NEON,
};

/** In-memory storage of large weight tensors (dsnet_weight_storage). */
enum class WeightStorage : int {
    AsStored = DSNET_WEIGHT_STORAGE_AS_STORED,
    F32 = DSNET_WEIGHT_STORAGE_F32,
    F16 = DSNET_WEIGHT_STORAGE_F16,
    Bf16 = DSNET_WEIGHT_STORAGE_BF16,
};

/** Arithmetic of the decoder's convolutions (dsnet_decoder_compute). */
enum class DecoderCompute : int {
    F32 = DSNET_DECODER_COMPUTE_F32,
    Bf16 = DSNET_DECODER_COMPUTE_BF16,
};

/** dsnet_model_params with its defaults (those of dsnet_model_default_params()). */
struct ModelParams {
    Isa isa = Isa::Auto;
    WeightStorage pose_blend_shapes = WeightStorage::AsStored;
    WeightStorage dense_weights = WeightStorage::AsStored;
    DecoderCompute decoder_compute = DecoderCompute::F32;
    /** Threads for batch steps (0 or 1: the calling thread only). */
    std::uint32_t threads = 0;

    /** The C struct (struct_size set by the library's defaults, then these fields). */
    dsnet_model_params to_c() const noexcept {
        dsnet_model_params p = dsnet_model_default_params();
        p.isa = static_cast<int>(isa);
        p.pose_blend_shapes = static_cast<int>(pose_blend_shapes);
        p.dense_weights = static_cast<int>(dense_weights);
        p.decoder_compute = static_cast<int>(decoder_compute);
        p.threads = threads;
        return p;
    }
    /** The fields of a C struct. */
    static ModelParams from_c(const dsnet_model_params &p) noexcept {
        ModelParams m;
        m.isa = static_cast<Isa>(p.isa);
        m.pose_blend_shapes = static_cast<WeightStorage>(p.pose_blend_shapes);
        m.dense_weights = static_cast<WeightStorage>(p.dense_weights);
        m.decoder_compute = static_cast<DecoderCompute>(p.decoder_compute);
        m.threads = p.threads;
        return m;
    }
};

/* ---- the handle base ---- */

namespace detail {

/** Owns one C handle of type H, released with Free; move-only. */
template <class H, void (*Free)(H *)>
class Handle {
  public:
    Handle() noexcept = default;
    explicit Handle(H *raw) noexcept : raw_(raw) {}
    Handle(const Handle &) = delete;
    Handle &operator=(const Handle &) = delete;
    Handle(Handle &&other) noexcept : raw_(std::exchange(other.raw_, nullptr)) {}
    Handle &operator=(Handle &&other) noexcept {
        if (this != &other) adopt(std::exchange(other.raw_, nullptr));
        return *this;
    }
    ~Handle() { adopt(nullptr); }

    /** The C handle (NULL for an empty object), still owned by this object. */
    H *get() const noexcept { return raw_; }
    explicit operator bool() const noexcept { return raw_ != nullptr; }
    /** Gives up ownership: the caller frees the returned handle. */
    H *release() noexcept { return std::exchange(raw_, nullptr); }
    /** Frees the current handle (if any) and takes ownership of `raw` (may be NULL). */
    void adopt(H *raw) noexcept {
        if (raw_ != nullptr) Free(raw_);
        raw_ = raw;
    }

  protected:
    H *raw_ = nullptr;
};

/*
 * The two call shapes the C API repeats; a new C function of either shape is wrapped by one line
 * in each form (see Character::skinning_transforms / try_skinning_transforms):
 *   read(f, h, rows, cols):  dsnet_status f(h, float *out, size_t out_len) into a Matrix (throws);
 *   f(h, ..., out.data(), out.size()) directly in the try_ form.
 */
#if DSNET_HPP_EXCEPTIONS
template <class T, class F, class H>
Matrix<T> read(F f, H h, std::size_t rows, std::size_t cols) {
    Matrix<T> out(rows, cols);
    check(f(h, out.data(), out.size()));
    return out;
}
#endif

}  // namespace detail

class Character;
class Batch;

/* ---- Model ---- */

/** A loaded body with optional dynamics (dsnet_model): immutable, shareable between threads. */
class Model : public detail::Handle<dsnet_model, dsnet_model_free> {
  public:
    Model() noexcept = default;
    /** Takes ownership of a C handle. */
    explicit Model(dsnet_model *raw) noexcept : Handle(raw) {}

    /** dsnet_model_load_with_dynamics: body file (empty: the demo body), dynamics file (empty: none). */
    static dsnet_status try_load(const char *body_path, const char *dynamics_path, const ModelParams &params,
                                 Model &out) noexcept {
        dsnet_model_params p = params.to_c();
        dsnet_model *raw = nullptr;
        dsnet_status s = dsnet_model_load_with_dynamics(body_path, dynamics_path, &p, &raw);
        if (s == DSNET_STATUS_OK) out.adopt(raw);
        return s;
    }
    /** dsnet_model_load_demo: the embedded demo body with demo dynamics `dynamics` (NULL: none). */
    static dsnet_status try_load_demo(const char *dynamics, const ModelParams &params, Model &out) noexcept {
        dsnet_model_params p = params.to_c();
        dsnet_model *raw = nullptr;
        dsnet_status s = dsnet_model_load_demo(dynamics, &p, &raw);
        if (s == DSNET_STATUS_OK) out.adopt(raw);
        return s;
    }
    /** dsnet_model_load_with_dynamics_from_memory (empty spans: the demo body / no dynamics). */
    static dsnet_status try_load_from_memory(span<const std::uint8_t> body, span<const std::uint8_t> dynamics,
                                             const ModelParams &params, Model &out) noexcept {
        dsnet_model_params p = params.to_c();
        dsnet_model *raw = nullptr;
        dsnet_status s = dsnet_model_load_with_dynamics_from_memory(body.data(), body.size(), dynamics.data(),
                                                                    dynamics.size(), &p, &raw);
        if (s == DSNET_STATUS_OK) out.adopt(raw);
        return s;
    }
#if DSNET_HPP_EXCEPTIONS
    /** Loads a body file ("" : the demo body) with a dynamics file ("" : none). */
    static Model load(const std::string &body_path, const std::string &dynamics_path = "",
                      const ModelParams &params = {}) {
        Model m;
        check(try_load(body_path.empty() ? nullptr : body_path.c_str(),
                       dynamics_path.empty() ? nullptr : dynamics_path.c_str(), params, m));
        return m;
    }
    /** The demo body with the demo dynamics `dynamics` ("demo", "demo-z8", "demo-z100"; "": none). */
    static Model load_demo(const std::string &dynamics = "demo", const ModelParams &params = {}) {
        Model m;
        check(try_load_demo(dynamics.empty() ? nullptr : dynamics.c_str(), params, m));
        return m;
    }
    /** From file bytes (copied). */
    static Model load_from_memory(span<const std::uint8_t> body, span<const std::uint8_t> dynamics = {},
                                  const ModelParams &params = {}) {
        Model m;
        check(try_load_from_memory(body, dynamics, params, m));
        return m;
    }
    /** The parameters the model was loaded with. */
    ModelParams params() const {
        dsnet_model_params p = dsnet_model_default_params();
        check(dsnet_model_get_params(get(), &p));
        return ModelParams::from_c(p);
    }
    /** The triangles, F x 3 vertex indices. */
    Matrix<std::uint32_t> faces() const { return detail::read<std::uint32_t>(dsnet_model_faces, get(), num_faces(), 3); }
    /** Each joint's parent (-1 for the root). */
    std::vector<std::int32_t> joint_parents() const {
        std::vector<std::int32_t> out(num_joints());
        check(dsnet_model_joint_parents(get(), out.data(), out.size()));
        return out;
    }
    /** Every joint's name, in order. */
    std::vector<std::string> joint_names() const {
        std::vector<std::string> out;
        for (std::size_t j = 0; j < num_joints(); j++) {
            const char *name = dsnet_model_joint_name(get(), j);
            out.emplace_back(name != nullptr ? name : "");
        }
        return out;
    }
    /** A new character with shape coefficients `betas` (at most num_betas(), the rest zero). */
    inline Character character(span<const float> betas = {}) const;
#endif
    dsnet_status try_faces(span<std::uint32_t> out) const noexcept { return dsnet_model_faces(get(), out.data(), out.size()); }
    dsnet_status try_joint_parents(span<std::int32_t> out) const noexcept {
        return dsnet_model_joint_parents(get(), out.data(), out.size());
    }

    std::size_t num_vertices() const noexcept { return dsnet_model_num_vertices(get()); }
    std::size_t num_joints() const noexcept { return dsnet_model_num_joints(get()); }
    std::size_t num_betas() const noexcept { return dsnet_model_num_betas(get()); }
    std::size_t num_faces() const noexcept { return dsnet_model_num_faces(get()); }
    bool has_dynamics() const noexcept { return dsnet_model_has_dynamics(get()) != 0; }
    std::size_t feature_width() const noexcept { return dsnet_model_feature_width(get()); }
    std::size_t latent_width() const noexcept { return dsnet_model_latent_width(get()); }
    double frame_rate() const noexcept { return dsnet_model_frame_rate(get()); }
    std::size_t threads() const noexcept { return dsnet_model_threads(get()); }
    /** The kernel level in use, e.g. "avx2". */
    const char *isa() const noexcept { return dsnet_model_isa(get()); }
    /** The joint's name, or NULL out of range. */
    const char *joint_name(std::size_t joint) const noexcept { return dsnet_model_joint_name(get(), joint); }
};

/* ---- Character ---- */

/** One character's streaming state (dsnet_character): use from one thread at a time. */
class Character : public detail::Handle<dsnet_character, dsnet_character_free> {
  public:
    Character() noexcept = default;
    /** Takes ownership of a C handle of a character of `model` (which gives the output shapes). */
    Character(dsnet_character *raw, const Model &model) noexcept
        : Handle(raw), vertices_(model.num_vertices()), joints_(model.num_joints()), latent_(model.latent_width()) {}
    /** Takes ownership of a C handle without its model: the shapes are unknown (0), so use the
     * forms writing into caller buffers (try_*, step(pose, transl, out)). */
    explicit Character(dsnet_character *raw) noexcept : Handle(raw) {}

    /** dsnet_character_new. */
    static dsnet_status try_create(const Model &model, span<const float> betas, Character &out) noexcept {
        dsnet_character *raw = nullptr;
        dsnet_status s = dsnet_character_new(model.get(), betas.data(), betas.size(), &raw);
        if (s == DSNET_STATUS_OK) {
            out.adopt(raw);
            out.vertices_ = dsnet_model_num_vertices(model.get());
            out.joints_ = dsnet_model_num_joints(model.get());
            out.latent_ = dsnet_model_latent_width(model.get());
        }
        return s;
    }
    /** dsnet_character_clone: an independent copy of this character's whole state. */
    dsnet_status try_clone(Character &out) const noexcept {
        dsnet_character *raw = nullptr;
        dsnet_status s = dsnet_character_clone(get(), &raw);
        if (s == DSNET_STATUS_OK) {
            out.adopt(raw);
            out.vertices_ = vertices_;
            out.joints_ = joints_;
            out.latent_ = latent_;
        }
        return s;
    }

    /** Vertex count V, joint count J, latent width of the character's model. */
    std::size_t num_vertices() const noexcept { return vertices_; }
    std::size_t num_joints() const noexcept { return joints_; }
    std::size_t latent_width() const noexcept { return latent_; }
    std::uint64_t frame_index() const noexcept { return dsnet_character_frame_index(get()); }
    std::size_t state_size() const noexcept { return dsnet_character_state_size(get()); }

    /* The try_ forms: statuses, caller buffers, no allocation. */
    /** One frame: pose (3 J values), transl (3 values, metres) into out_vertices (3 V values). */
    dsnet_status try_step(span<const float> pose, const float transl[3], span<float> out_vertices) noexcept {
        return dsnet_character_step(get(), pose.data(), pose.size(), transl, out_vertices.data(), out_vertices.size());
    }
    dsnet_status try_set_betas(span<const float> betas) noexcept {
        return dsnet_character_set_betas(get(), betas.data(), betas.size());
    }
    dsnet_status try_reset() noexcept { return dsnet_character_reset(get()); }
    dsnet_status try_vertices(span<float> out) const noexcept { return dsnet_character_get_vertices(get(), out.data(), out.size()); }
    dsnet_status try_joints(span<float> out) const noexcept { return dsnet_character_get_joints(get(), out.data(), out.size()); }
    dsnet_status try_rest_joints(span<float> out) const noexcept {
        return dsnet_character_get_rest_joints(get(), out.data(), out.size());
    }
    dsnet_status try_rest_offsets(span<float> out) const noexcept {
        return dsnet_character_get_rest_offsets(get(), out.data(), out.size());
    }
    dsnet_status try_shaped_template(span<float> out) const noexcept {
        return dsnet_character_get_shaped_template(get(), out.data(), out.size());
    }
    dsnet_status try_skinning_transforms(span<float> out) const noexcept {
        return dsnet_character_get_skinning_transforms(get(), out.data(), out.size());
    }
    dsnet_status try_normals(span<float> out) noexcept { return dsnet_character_get_normals(get(), out.data(), out.size()); }
    dsnet_status try_dynamic_offsets(span<float> out) const noexcept {
        return dsnet_character_get_dynamic_offsets(get(), out.data(), out.size());
    }
    dsnet_status try_latent(span<float> out) const noexcept { return dsnet_character_get_latent(get(), out.data(), out.size()); }
    /** Saves the state into `out`; `*written` gets its size in bytes. */
    dsnet_status try_save_state(span<std::uint8_t> out, std::size_t *written) const noexcept {
        return dsnet_character_save_state(get(), out.data(), out.size(), written);
    }
    dsnet_status try_restore_state(span<const std::uint8_t> blob) noexcept {
        return dsnet_character_restore_state(get(), blob.data(), blob.size());
    }
    dsnet_status try_features(span<float> out) const noexcept { return dsnet_character_features(get(), out.data(), out.size()); }
    dsnet_status try_network_step(span<const float> features, span<float> out_latent) noexcept {
        return dsnet_character_network_step(get(), features.data(), features.size(), out_latent.data(),
                                            out_latent.size());
    }
    dsnet_status try_decode(span<const float> latent, span<float> out_offsets) noexcept {
        return dsnet_character_decode(get(), latent.data(), latent.size(), out_offsets.data(), out_offsets.size());
    }
    dsnet_status try_pose_with_offsets(span<const float> pose, const float transl[3], span<const float> offsets,
                                       span<float> out_vertices) noexcept {
        return dsnet_character_pose_with_offsets(get(), pose.data(), pose.size(), transl, offsets.data(),
                                                 offsets.size(), out_vertices.data(), out_vertices.size());
    }

#if DSNET_HPP_EXCEPTIONS
    /** A new character of `model` (see Model::character). */
    static Character create(const Model &model, span<const float> betas = {}) {
        Character c;
        check(try_create(model, betas, c));
        return c;
    }
    /** An independent copy. */
    Character clone() const {
        Character c;
        check(try_clone(c));
        return c;
    }
    /** One frame: pose (3 J axis-angle values), transl (3 values): the posed vertices, V x 3. */
    Matrix<float> step(span<const float> pose, span<const float> transl) {
        Matrix<float> out(vertices_, 3);
        step(pose, transl, out);
        return out;
    }
    /** One frame into `out_vertices` (3 V values): no allocation. */
    void step(span<const float> pose, span<const float> transl, span<float> out_vertices) {
        check_transl(transl);
        check(try_step(pose, transl.data(), out_vertices));
    }
    /** The body posed with given rest-pose offsets (3 V values), V x 3 vertices. */
    Matrix<float> pose_with_offsets(span<const float> pose, span<const float> transl, span<const float> offsets) {
        check_transl(transl);
        Matrix<float> out(vertices_, 3);
        check(try_pose_with_offsets(pose, transl.data(), offsets, out));
        return out;
    }
    /** The features the network would read this frame (dsnet_character_features). */
    std::vector<float> features(std::size_t width) const {
        std::vector<float> out(width);
        check(try_features(out));
        return out;
    }
    /** One network step on given features: the latent. */
    std::vector<float> network_step(span<const float> features) {
        std::vector<float> out(latent_);
        check(try_network_step(features, out));
        return out;
    }
    /** The decoder on a given latent: the rest-pose offsets, V x 3. */
    Matrix<float> decode(span<const float> latent) {
        Matrix<float> out(vertices_, 3);
        check(try_decode(latent, out));
        return out;
    }
    void set_betas(span<const float> betas) { check(try_set_betas(betas)); }
    void reset() { check(try_reset()); }
    /* Outputs of the last step. */
    Matrix<float> vertices() const { return detail::read<float>(dsnet_character_get_vertices, get(), vertices_, 3); }
    Matrix<float> joints() const { return detail::read<float>(dsnet_character_get_joints, get(), joints_, 3); }
    Matrix<float> rest_joints() const { return detail::read<float>(dsnet_character_get_rest_joints, get(), joints_, 3); }
    Matrix<float> rest_offsets() const { return detail::read<float>(dsnet_character_get_rest_offsets, get(), vertices_, 3); }
    Matrix<float> shaped_template() const {
        return detail::read<float>(dsnet_character_get_shaped_template, get(), vertices_, 3);
    }
    /** J x 16: one row-major 4x4 matrix per joint. */
    Matrix<float> skinning_transforms() const {
        return detail::read<float>(dsnet_character_get_skinning_transforms, get(), joints_, 16);
    }
    Matrix<float> normals() { return detail::read<float>(dsnet_character_get_normals, get(), vertices_, 3); }
    Matrix<float> dynamic_offsets() const {
        return detail::read<float>(dsnet_character_get_dynamic_offsets, get(), vertices_, 3);
    }
    std::vector<float> latent() const { return detail::read<float>(dsnet_character_get_latent, get(), 1, latent_).values(); }
    /** The whole streaming state as a blob (dsnet_character_save_state). */
    std::vector<std::uint8_t> save_state() const {
        std::vector<std::uint8_t> blob(state_size());
        std::size_t written = 0;
        check(try_save_state(blob, &written));
        blob.resize(written);
        return blob;
    }
    void restore_state(span<const std::uint8_t> blob) { check(try_restore_state(blob)); }
#endif

  private:
#if DSNET_HPP_EXCEPTIONS
    /** The C calls read exactly 3 translation values: refuse another count before calling. */
    static void check_transl(span<const float> transl) {
        if (transl.size() != 3)
            throw Error(DSNET_STATUS_WRONG_LENGTH, "transl has " + std::to_string(transl.size()) +
                                                       " values, expected 3 (x, y, z in metres)");
    }
#endif
    std::size_t vertices_ = 0, joints_ = 0, latent_ = 0;
    friend class Batch;
};

#if DSNET_HPP_EXCEPTIONS
inline Character Model::character(span<const float> betas) const { return Character::create(*this, betas); }
#endif

/* ---- Batch ---- */

/** Steps many characters of one model together (dsnet_batch): use from one thread at a time. */
class Batch : public detail::Handle<dsnet_batch, dsnet_batch_free> {
  public:
    Batch() noexcept = default;
    explicit Batch(dsnet_batch *raw) noexcept : Handle(raw) {}

    static dsnet_status try_create(const Model &model, std::size_t capacity, Batch &out) noexcept {
        dsnet_batch *raw = nullptr;
        dsnet_status s = dsnet_batch_new(model.get(), capacity, &raw);
        if (s == DSNET_STATUS_OK) out.adopt(raw);
        return s;
    }
    std::size_t capacity() const noexcept { return dsnet_batch_capacity(get()); }
    /** The message of character `index`'s refusal in the last step, or NULL. */
    const char *error(std::size_t index) const noexcept { return dsnet_batch_error(get(), index); }

    /**
     * dsnet_batch_step over `characters` (C handles, e.g. from Character::get()): poses 3 J per
     * character, transls 3 per character, statuses 1 per character, vertices 3 V per character
     * (or empty). `*stepped` gets how many were stepped (may be NULL).
     */
    dsnet_status try_step(span<dsnet_character *const> characters, span<const float> poses, span<const float> transls,
                          span<dsnet_status> statuses, span<float> out_vertices, std::size_t *stepped = nullptr) noexcept {
        return dsnet_batch_step(get(), characters.data(), characters.size(), poses.data(), poses.size(),
                                transls.data(), transls.size(), statuses.data(), statuses.size(), out_vertices.data(),
                                out_vertices.size(), stepped);
    }

#if DSNET_HPP_EXCEPTIONS
    static Batch create(const Model &model, std::size_t capacity) {
        Batch b;
        check(try_create(model, capacity, b));
        return b;
    }
    /**
     * Steps the characters; throws Error on a failed call; on DSNET_STATUS_BATCH_PARTIAL returns
     * normally with the per-character statuses in `statuses` (the refused ones are unchanged).
     * Returns how many were stepped.
     */
    std::size_t step(span<dsnet_character *const> characters, span<const float> poses, span<const float> transls,
                     span<dsnet_status> statuses, span<float> out_vertices) {
        std::size_t stepped = 0;
        dsnet_status s = try_step(characters, poses, transls, statuses, out_vertices, &stepped);
        if (s != DSNET_STATUS_BATCH_PARTIAL) check(s);
        return stepped;
    }
#endif
};

/* ---- Network ---- */

/** A dynamics file's network run on given inputs (dsnet_network): use from one thread at a time. */
class Network : public detail::Handle<dsnet_network, dsnet_network_free> {
  public:
    Network() noexcept = default;
    explicit Network(dsnet_network *raw) noexcept : Handle(raw) {}

    static dsnet_status try_load(const char *path, const ModelParams &params, Network &out) noexcept {
        dsnet_model_params p = params.to_c();
        dsnet_network *raw = nullptr;
        dsnet_status s = dsnet_network_load(path, &p, &raw);
        if (s == DSNET_STATUS_OK) out.adopt(raw);
        return s;
    }
    static dsnet_status try_load_from_memory(span<const std::uint8_t> bytes, const ModelParams &params,
                                             Network &out) noexcept {
        dsnet_model_params p = params.to_c();
        dsnet_network *raw = nullptr;
        dsnet_status s = dsnet_network_load_from_memory(bytes.data(), bytes.size(), &p, &raw);
        if (s == DSNET_STATUS_OK) out.adopt(raw);
        return s;
    }
    dsnet_status try_clone(Network &out) const noexcept {
        dsnet_network *raw = nullptr;
        dsnet_status s = dsnet_network_clone(get(), &raw);
        if (s == DSNET_STATUS_OK) out.adopt(raw);
        return s;
    }
    std::size_t input_width() const noexcept { return dsnet_network_input_width(get()); }
    std::size_t output_width() const noexcept { return dsnet_network_output_width(get()); }
    std::size_t latent_width() const noexcept { return dsnet_network_latent_width(get()); }
    bool is_raw() const noexcept { return dsnet_network_is_raw(get()) != 0; }
    dsnet_status try_step(span<const float> input, span<float> out) noexcept {
        return dsnet_network_step(get(), input.data(), input.size(), out.data(), out.size());
    }
    /** `frames` inputs of input_width() values each into frames x output_width() outputs. */
    dsnet_status try_run(span<const float> inputs, std::size_t frames, span<float> out) noexcept {
        return dsnet_network_run(get(), inputs.data(), inputs.size(), frames, out.data(), out.size());
    }
    dsnet_status try_latent(span<float> out) const noexcept { return dsnet_network_get_latent(get(), out.data(), out.size()); }
    dsnet_status try_reset() noexcept { return dsnet_network_reset(get()); }

#if DSNET_HPP_EXCEPTIONS
    static Network load(const std::string &path, const ModelParams &params = {}) {
        Network n;
        check(try_load(path.c_str(), params, n));
        return n;
    }
    static Network load_from_memory(span<const std::uint8_t> bytes, const ModelParams &params = {}) {
        Network n;
        check(try_load_from_memory(bytes, params, n));
        return n;
    }
    Network clone() const {
        Network n;
        check(try_clone(n));
        return n;
    }
    std::vector<float> step(span<const float> input) {
        std::vector<float> out(output_width());
        check(try_step(input, out));
        return out;
    }
    /** frames x output_width(). */
    Matrix<float> run(span<const float> inputs, std::size_t frames) {
        Matrix<float> out(frames, output_width());
        check(try_run(inputs, frames, out));
        return out;
    }
    std::vector<float> latent() const {
        std::vector<float> out(latent_width());
        check(try_latent(out));
        return out;
    }
    void reset() { check(try_reset()); }
#endif
};

}  // namespace dsnet

#endif  // DSNET_HPP
