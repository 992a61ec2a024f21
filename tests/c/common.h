/*
 * A tiny test framework for the C ABI tests (the .c files beside it), driven by tests/c_abi.rs and by
 * CMake/ctest. Include it FIRST: it selects POSIX.1-2008 (getpid, pthread barriers) before any
 * system header is read.
 *
 *   CHECK(cond)                          counts a pass or prints file:line and counts a failure
 *   CHECK_EQ_U64(a, b), CHECK_EQ_I64, CHECK_NEAR(a, b, tol), CHECK_STREQ(a, b)
 *   CHECK_STATUS(call, expected, substr) the status is `expected`; lm_last_error_message() is
 *                                        never NULL, is "" on LM_STATUS_OK, and otherwise
 *                                        contains `substr` (NULL = any non-empty message)
 *   CHECK_OK(call)                       CHECK_STATUS(call, LM_STATUS_OK, NULL)
 *   return test_summary();               prints exactly "N passed, M failed"; non-zero if M > 0
 *
 * The counters are updated atomically, so CHECK may be used from several threads.
 */
#ifndef LM_TEST_COMMON_H
#define LM_TEST_COMMON_H

#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L
#endif

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "layermesh.h"

#if defined(__GNUC__) || defined(__clang__)
#define LM_TEST_UNUSED __attribute__((unused))
#define LM_TEST_INC(counter) ((void)__sync_fetch_and_add(&(counter), 1))
#define LM_TEST_READ(counter) __sync_fetch_and_add(&(counter), 0)
#else
#define LM_TEST_UNUSED
#define LM_TEST_INC(counter) ((void)++(counter))
#define LM_TEST_READ(counter) (counter)
#endif

static int lm_test_passed = 0;
static int lm_test_failed = 0;

/* Records one check; prints the failure with its location. Returns `ok`. */
LM_TEST_UNUSED static int lm_test_record(int ok, const char *file, int line, const char *what) {
    if (ok) {
        LM_TEST_INC(lm_test_passed);
    } else {
        LM_TEST_INC(lm_test_failed);
        fprintf(stderr, "%s:%d: CHECK failed: %s\n", file, line, what);
        fflush(stderr);
    }
    return ok;
}

#define CHECK(cond) lm_test_record((cond) ? 1 : 0, __FILE__, __LINE__, #cond)

LM_TEST_UNUSED static int lm_test_eq_u64(uint64_t a, uint64_t b, const char *file, int line, const char *ea,
                                         const char *eb) {
    int ok = lm_test_record(a == b, file, line, ea);
    if (!ok) fprintf(stderr, "    %s == %llu, expected %s == %llu\n", ea, (unsigned long long)a, eb, (unsigned long long)b);
    return ok;
}
#define CHECK_EQ_U64(a, b) lm_test_eq_u64((uint64_t)(a), (uint64_t)(b), __FILE__, __LINE__, #a, #b)

LM_TEST_UNUSED static int lm_test_eq_i64(int64_t a, int64_t b, const char *file, int line, const char *ea,
                                         const char *eb) {
    int ok = lm_test_record(a == b, file, line, ea);
    if (!ok) fprintf(stderr, "    %s == %lld, expected %s == %lld\n", ea, (long long)a, eb, (long long)b);
    return ok;
}
#define CHECK_EQ_I64(a, b) lm_test_eq_i64((int64_t)(a), (int64_t)(b), __FILE__, __LINE__, #a, #b)

LM_TEST_UNUSED static int lm_test_near(double a, double b, double tol, const char *file, int line, const char *ea,
                                       const char *eb) {
    int ok = lm_test_record(fabs(a - b) <= tol, file, line, ea);
    if (!ok) fprintf(stderr, "    %s == %.17g, expected %s == %.17g within %g\n", ea, a, eb, b, tol);
    return ok;
}
#define CHECK_NEAR(a, b, tol) lm_test_near((double)(a), (double)(b), (double)(tol), __FILE__, __LINE__, #a, #b)

LM_TEST_UNUSED static int lm_test_streq(const char *a, const char *b, const char *file, int line, const char *ea) {
    int ok = lm_test_record(a != NULL && b != NULL && strcmp(a, b) == 0, file, line, ea);
    if (!ok) fprintf(stderr, "    %s is \"%s\", expected \"%s\"\n", ea, a ? a : "(NULL)", b ? b : "(NULL)");
    return ok;
}
#define CHECK_STREQ(a, b) lm_test_streq((a), (b), __FILE__, __LINE__, #a)

/* Checks a status and the calling thread's last error message (read immediately). */
LM_TEST_UNUSED static int lm_test_status(LmStatus got, LmStatus expected, const char *substr, const char *file, int line,
                                         const char *expr) {
    char msg[1024];
    const char *m = lm_last_error_message();
    int ok;
    if (m == NULL) {
        strcpy(msg, "(NULL)");
    } else {
        strncpy(msg, m, sizeof msg - 1);
        msg[sizeof msg - 1] = '\0';
    }
    if (m == NULL) {
        ok = 0;
    } else if (expected == LM_STATUS_OK) {
        ok = got == LM_STATUS_OK && msg[0] == '\0';
    } else {
        ok = got == expected && msg[0] != '\0' && (substr == NULL || strstr(msg, substr) != NULL);
    }
    lm_test_record(ok, file, line, expr);
    if (!ok) {
        fprintf(stderr, "    status %s (%d), expected %s (%d)\n", lm_status_name(got), (int)got, lm_status_name(expected),
                (int)expected);
        fprintf(stderr, "    message \"%s\"%s%s%s\n", msg, substr ? ", expected to contain \"" : "", substr ? substr : "",
                substr ? "\"" : "");
    }
    return ok;
}
#define CHECK_STATUS(call, expected, substr) lm_test_status((call), (expected), (substr), __FILE__, __LINE__, #call)
#define CHECK_OK(call) CHECK_STATUS(call, LM_STATUS_OK, NULL)

/* Prints exactly "N passed, M failed" and returns the process exit code. */
LM_TEST_UNUSED static int test_summary(void) {
    int passed = LM_TEST_READ(lm_test_passed);
    int failed = LM_TEST_READ(lm_test_failed);
    fflush(stderr);
    printf("%d passed, %d failed\n", passed, failed);
    fflush(stdout);
    return failed > 0 ? 1 : 0;
}

/* Milliseconds on a monotonic clock. */
LM_TEST_UNUSED static double lm_test_now_ms(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec / 1e6;
}

/* The most progress calls an operation of `ms` milliseconds may make: one per 1 % step, plus
 * one per 50 ms of work (the library reports at least that often, whatever the step). */
#define LM_MAX_PROGRESS_CALLS(ms) (101 + (int)((ms) / 50.0))

/* A pointer value that no lm_* function may write: out_mesh sentinels. */
LM_TEST_UNUSED static char lm_test_sentinel_byte;
#define LM_SENTINEL_MESH ((LmMesh *)(void *)&lm_test_sentinel_byte)

/* Fills a report with 0xAB bytes but a valid leading size. */
#define FILL_REPORT(r)                          \
    do {                                        \
        memset(&(r), 0xAB, sizeof(r));          \
        (r).size = (uint32_t)sizeof(r);         \
    } while (0)

/* 1 if `n` bytes at `p` all equal `byte`. */
LM_TEST_UNUSED static int all_bytes(const void *p, size_t n, unsigned char byte) {
    const unsigned char *b = (const unsigned char *)p;
    size_t i;
    for (i = 0; i < n; i++) {
        if (b[i] != byte) return 0;
    }
    return 1;
}

/* 1 if a report still holds the FILL_REPORT pattern (size unchanged, the rest 0xAB). */
#define REPORT_UNTOUCHED(r) \
    ((r).size == (uint32_t)sizeof(r) && all_bytes((const unsigned char *)&(r) + 4, sizeof(r) - 4, 0xAB))

/* A regular (n+1) x (n+1) grid over [0,1]^2 at height z(x, y) (NULL = 0), 2 n^2 triangles,
 * consistently oriented (+z). Returns a new mesh or NULL. */
typedef double (*lm_test_height_fn)(double x, double y);

LM_TEST_UNUSED static LmMesh *make_grid(unsigned n, lm_test_height_fn z, double z0) {
    size_t nv = (size_t)(n + 1) * (n + 1), nt = (size_t)2 * n * n;
    float *p = (float *)malloc(nv * 3 * sizeof(float));
    uint32_t *t = (uint32_t *)malloc(nt * 3 * sizeof(uint32_t));
    LmMesh *mesh = NULL;
    unsigned i, j;
    size_t k = 0;
    if (p == NULL || t == NULL) {
        free(p);
        free(t);
        return NULL;
    }
    for (j = 0; j <= n; j++) {
        for (i = 0; i <= n; i++) {
            double x = (double)i / n, y = (double)j / n;
            size_t v = (size_t)j * (n + 1) + i;
            p[3 * v + 0] = (float)x;
            p[3 * v + 1] = (float)y;
            p[3 * v + 2] = (float)(z0 + (z ? z(x, y) : 0.0));
        }
    }
    for (j = 0; j < n; j++) {
        for (i = 0; i < n; i++) {
            uint32_t a = j * (n + 1) + i, b = a + 1, c = a + n + 2, d = a + n + 1;
            t[k++] = a; t[k++] = b; t[k++] = c;
            t[k++] = a; t[k++] = c; t[k++] = d;
        }
    }
    if (lm_mesh_create(p, nv, 0, t, nt, &mesh) != LM_STATUS_OK) mesh = NULL;
    free(p);
    free(t);
    return mesh;
}

#endif /* LM_TEST_COMMON_H */
