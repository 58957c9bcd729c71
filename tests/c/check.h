/*
 * The C test programs' checks (tests/c/test_dsnet.c, tests/c/test_skinning.c): CHECK counts a
 * condition and prints the failed ones with the thread's last error; CHECK_STATUS also requires a
 * status and a substring of the message. Each program includes it once and prints the counts.
 */
#ifndef DSNET_TEST_CHECK_H
#define DSNET_TEST_CHECK_H

#include "dsnet.h"

#include <stdio.h>
#include <string.h>

static int checks = 0;
static int failures = 0;

#define CHECK(cond)                                                                   \
    do {                                                                              \
        checks++;                                                                     \
        if (!(cond)) {                                                                \
            failures++;                                                               \
            fprintf(stderr, "%s:%d: check failed: %s (last error: \"%s\")\n", __FILE__, \
                    __LINE__, #cond, dsnet_last_error());                             \
        }                                                                             \
    } while (0)

/* True if `needle` is NULL or occurs in `haystack`. */
static int contains(const char *haystack, const char *needle) {
    return needle == NULL || strstr(haystack, needle) != NULL;
}

/* `s`, or "" for NULL (for printing). */
static const char *or_empty(const char *s) { return s ? s : ""; }

/* The status must be `expected`, and the last error must contain `needle` (if not NULL). */
#define CHECK_STATUS(call, expected, needle)                                                  \
    do {                                                                                      \
        dsnet_status s_ = (call);                                                             \
        checks++;                                                                             \
        if (s_ != (expected)) {                                                               \
            failures++;                                                                       \
            fprintf(stderr, "%s:%d: %s returned %s, expected %s (last error: \"%s\")\n",      \
                    __FILE__, __LINE__, #call, dsnet_status_name(s_), #expected,              \
                    dsnet_last_error());                                                      \
        } else if (!contains(dsnet_last_error(), (needle))) {                                 \
            failures++;                                                                       \
            fprintf(stderr, "%s:%d: %s: message \"%s\" lacks \"%s\"\n", __FILE__, __LINE__,   \
                    #call, dsnet_last_error(), or_empty(needle));                         \
        }                                                                                     \
    } while (0)

#define CHECK_OK(call) CHECK_STATUS(call, DSNET_STATUS_OK, NULL)

#endif
