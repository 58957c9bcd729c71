/*
 * The engine hooks (docs/C_API.md, "Engine hooks"), against a library built with the cargo
 * feature `allocator-hook` (what `.ci/install-tree` installs), linked shared or static:
 *   - dsnet_set_allocator, set first: loads, characters, batches and failing calls allocate through
 *     it; steps (single and batch, with 2 batch threads) call it zero times; after every handle is
 *     freed (and the threads that failed calls have exited) no byte it gave out is still live;
 *     every block it got back was one it gave out, with the size and alignment it was made with;
 *     a second call is refused;
 *   - dsnet_set_log_callback: a failure reaches it at DSNET_LOG_ERROR with exactly the text of
 *     dsnet_last_error(); a load is reported at DSNET_LOG_INFO; a kernel level forced below the
 *     CPU's best is a DSNET_LOG_WARNING naming where it was forced; NULL removes the callback.
 * Usage: test_hooks   (prints "hooks: N checks, 0 failed"; exit status 1 on a failure)
 */
#define _POSIX_C_SOURCE 200809L
#include "check.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>

/* ---- the counting allocator ---- */

#define MAX_BLOCKS 65536
typedef struct {
    void *ptr;
    size_t size, align;
} block;

static pthread_mutex_t blocks_lock = PTHREAD_MUTEX_INITIALIZER;
static block blocks[MAX_BLOCKS];
static size_t num_blocks = 0;
static atomic_size_t allocs, frees, live_bytes, bad_frees, bad_align;
static int hook_user_data;

static void *counting_alloc(size_t size, size_t align, void *user_data) {
    void *p = NULL;
    if (user_data != &hook_user_data) atomic_fetch_add(&bad_frees, 1);
    if (align < sizeof(void *) || (align & (align - 1)) != 0 || align < 16) atomic_fetch_add(&bad_align, 1);
    if (posix_memalign(&p, align, size) != 0) return NULL;
    pthread_mutex_lock(&blocks_lock);
    if (num_blocks < MAX_BLOCKS) {
        blocks[num_blocks].ptr = p;
        blocks[num_blocks].size = size;
        blocks[num_blocks].align = align;
        num_blocks++;
    }
    pthread_mutex_unlock(&blocks_lock);
    atomic_fetch_add(&allocs, 1);
    atomic_fetch_add(&live_bytes, size);
    return p;
}

static void counting_free(void *ptr, size_t size, size_t align, void *user_data) {
    size_t i;
    int found = 0;
    if (user_data != &hook_user_data) atomic_fetch_add(&bad_frees, 1);
    pthread_mutex_lock(&blocks_lock);
    for (i = num_blocks; i-- > 0;) {
        if (blocks[i].ptr == ptr) {
            found = blocks[i].size == size && blocks[i].align == align;
            blocks[i] = blocks[--num_blocks];
            break;
        }
    }
    pthread_mutex_unlock(&blocks_lock);
    if (!found) atomic_fetch_add(&bad_frees, 1);
    atomic_fetch_add(&frees, 1);
    atomic_fetch_sub(&live_bytes, size);
    free(ptr);
}

/* ---- the log callback ---- */

typedef struct {
    int errors, warnings, infos;
    char last_error[512];
    char last_warning[512];
    char last_info[512];
} log_record;

static void copy_text(char *dst, const char *src) {
    strncpy(dst, src, 511);
    dst[511] = '\0';
}

static void record_log(dsnet_log_level level, const char *message, void *user_data) {
    log_record *r = (log_record *)user_data;
    switch (level) {
    case DSNET_LOG_LEVEL_ERROR: r->errors++; copy_text(r->last_error, message); break;
    case DSNET_LOG_LEVEL_WARNING: r->warnings++; copy_text(r->last_warning, message); break;
    case DSNET_LOG_LEVEL_INFO: r->infos++; copy_text(r->last_info, message); break;
    default: r->errors += 1000; break;
    }
}

/* Failing calls on their own thread: its last-error message is released when it exits. */
static void *failing_calls(void *arg) {
    log_record *r = (log_record *)arg;
    dsnet_model *model = NULL;
    CHECK_STATUS(dsnet_model_load("/nonexistent/body.safetensors", NULL, &model), DSNET_STATUS_IO,
                 "/nonexistent/body.safetensors");
    CHECK(r->errors == 1);
    CHECK(strcmp(r->last_error, dsnet_last_error()) == 0);
    CHECK_STATUS(dsnet_model_load_demo("no-such-demo", NULL, &model), DSNET_STATUS_INVALID_ARGUMENT,
                 "no-such-demo");
    CHECK(r->errors == 2);
    CHECK(strcmp(r->last_error, dsnet_last_error()) == 0);
    CHECK(model == NULL);
    CHECK_STATUS(dsnet_set_allocator(counting_alloc, counting_free, &hook_user_data),
                 DSNET_STATUS_INVALID_ARGUMENT, "already set");
    CHECK_STATUS(dsnet_set_allocator(NULL, counting_free, NULL), DSNET_STATUS_NULL_POINTER, "alloc");
    CHECK(r->errors == 4);
    return NULL;
}

static log_record record;

/* Everything but setting the allocator, on a thread of its own: the library's per-thread state
 * (the last-error message) is released when it exits. */
static void *workload(void *unused) {
    dsnet_model_params params = dsnet_model_default_params();
    dsnet_model *model = NULL, *scalar = NULL;
    dsnet_character *chars[4] = {NULL, NULL, NULL, NULL};
    dsnet_batch *batch = NULL;
    dsnet_status statuses[4];
    float *pose, *vertices, transl[12] = {0};
    size_t J, V, i, stepped = 0, allocs_before, frees_before;
    pthread_t thread;
    int frame;

    (void)unused;
    dsnet_set_log_callback(record_log, &record);
    CHECK(pthread_create(&thread, NULL, failing_calls, &record) == 0);
    CHECK(pthread_join(thread, NULL) == 0);

    params.threads = 2;
    CHECK_OK(dsnet_model_load_demo("demo", &params, &model));
    CHECK(record.infos == 1 && contains(record.last_info, "6890 vertices"));
    CHECK(atomic_load(&allocs) > 100);
    if (model != NULL && strcmp(dsnet_model_isa(model), "scalar") != 0) {
        dsnet_model_params forced = dsnet_model_default_params();
        int warnings = record.warnings;
        forced.isa = DSNET_ISA_SCALAR;
        CHECK_OK(dsnet_model_load(NULL, &forced, &scalar));
        CHECK(record.warnings == warnings + 1);
        CHECK(contains(record.last_warning, "`scalar` forced by dsnet_model_params.isa"));
        dsnet_model_free(scalar);
        scalar = NULL;
        CHECK(setenv("DSNET_ISA", "scalar", 1) == 0);
        CHECK_OK(dsnet_model_load(NULL, NULL, &scalar));
        CHECK(unsetenv("DSNET_ISA") == 0);
        CHECK(record.warnings == warnings + 2);
        CHECK(contains(record.last_warning, "`scalar` forced by DSNET_ISA=scalar"));
        dsnet_model_free(scalar);
    }
    if (model == NULL) return NULL;

    J = dsnet_model_num_joints(model);
    V = dsnet_model_num_vertices(model);
    pose = calloc(4 * 3 * J, sizeof *pose);
    vertices = malloc(4 * 3 * V * sizeof *vertices);
    if (!pose || !vertices) return NULL;
    for (i = 0; i < 4; i++) CHECK_OK(dsnet_character_new(model, NULL, 0, &chars[i]));
    CHECK_OK(dsnet_batch_new(model, 4, &batch));

    allocs_before = atomic_load(&allocs);
    frees_before = atomic_load(&frees);
    for (frame = 0; frame < 30; frame++) {
        for (i = 0; i < 4 * J; i++) pose[3 * i + 2] = 0.3f * (float)((frame + (int)i) % 7) / 7.0f;
        for (i = 0; i < 4; i++) transl[3 * i + 2] = (float)frame / 60.0f + (float)i;
        CHECK_OK(dsnet_character_step(chars[0], pose, 3 * J, transl, vertices, 3 * V));
        CHECK_OK(dsnet_batch_step(batch, chars, 4, pose, 4 * 3 * J, transl, 12, statuses, 4, vertices,
                                  4 * 3 * V, &stepped));
    }
    CHECK(stepped == 4);
    CHECK(atomic_load(&allocs) == allocs_before);
    CHECK(atomic_load(&frees) == frees_before);
    printf("hooks: load and 4 characters: %zu allocations through the hook; 30 frames of steps: %zu\n",
           allocs_before, atomic_load(&allocs) - allocs_before);

    dsnet_batch_free(batch);
    for (i = 0; i < 4; i++) dsnet_character_free(chars[i]);
    dsnet_model_free(model);

    dsnet_set_log_callback(NULL, NULL);
    {
        int errors = record.errors;
        CHECK_STATUS(dsnet_model_load_demo("no-such-demo", NULL, &model), DSNET_STATUS_INVALID_ARGUMENT, NULL);
        CHECK(record.errors == errors);
    }
    free(pose);
    free(vertices);
    return NULL;
}

int main(void) {
    pthread_t thread;

    /* First: the allocator. (CHECK, not CHECK_OK: reading this thread's last error would make the
     * library's per-thread message, which lives until the thread exits.) */
    CHECK(dsnet_set_allocator(counting_alloc, counting_free, &hook_user_data) == DSNET_STATUS_OK);
    CHECK(pthread_create(&thread, NULL, workload, NULL) == 0);
    CHECK(pthread_join(thread, NULL) == 0);
    CHECK(atomic_load(&live_bytes) == 0);
    CHECK(atomic_load(&bad_frees) == 0);
    CHECK(atomic_load(&bad_align) == 0);
    CHECK(atomic_load(&frees) == atomic_load(&allocs));
    printf("hooks: after freeing every handle (and the threads' exit): %zu bytes live, %zu allocations, %zu frees\n",
           atomic_load(&live_bytes), atomic_load(&allocs), atomic_load(&frees));
    printf("hooks: %d checks, %d failed\n", checks, failures);
    return failures == 0 ? 0 : 1;
}
