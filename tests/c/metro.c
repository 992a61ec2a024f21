/*
 * C ABI tests of lm_metro and lm_metro_options_default: values on an analytic case, options
 * and report versioning, validation, determinism across runs and thread counts, progress and
 * cancellation, handle lifetimes.
 */
#include "common.h"

#include <poll.h>
#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>

#define MAX_CALLS 4096

typedef struct Recorder {
    float fractions[MAX_CALLS];
    int calls;
    int overflow;           /* more than MAX_CALLS calls */
    float cancel_above;     /* return non-zero once fraction > cancel_above (>= 2 = never) */
    int cancel_at_one;      /* return non-zero on the final 1.0 */
    int cancelled;          /* we returned non-zero */
    int calls_after_cancel; /* calls received after returning non-zero */
    void *self;             /* checks that `user` is passed through */
    int wrong_user;
    const LmMesh *probe;    /* the callback may call other lm_* functions */
    int probe_failures;
} Recorder;

static void recorder_init(Recorder *r) {
    memset(r, 0, sizeof *r);
    r->cancel_above = 2.0f;
    r->self = r;
}

static int record_progress(void *user, float fraction) {
    Recorder *r = (Recorder *)user;
    if (r == NULL || r->self != r) {
        if (r) r->wrong_user++;
        return 0;
    }
    if (r->cancelled) r->calls_after_cancel++;
    if (r->calls < MAX_CALLS) {
        r->fractions[r->calls] = fraction;
    } else {
        r->overflow = 1;
    }
    r->calls++;
    if (r->probe != NULL) {
        if (lm_mesh_vertex_count(r->probe) == 0) r->probe_failures++;
        if (strcmp(lm_status_name(LM_STATUS_OK), "LM_STATUS_OK") != 0) r->probe_failures++;
    }
    if (fraction > r->cancel_above || (r->cancel_at_one && fraction == 1.0f)) {
        r->cancelled = 1;
        return 1;
    }
    return 0;
}

static double bumps(double x, double y) { return 0.05 * sin(7.0 * x) * cos(5.0 * y) + 0.02 * x * y; }

static LmMetroReport fresh_report(void) {
    LmMetroReport r;
    memset(&r, 0, sizeof r);
    r.size = (uint32_t)sizeof r;
    return r;
}

static void test_options_default(void) {
    LmMetroOptions o = lm_metro_options_default(), o2 = lm_metro_options_default();
    CHECK_EQ_U64(o.size, sizeof(LmMetroOptions));
    CHECK_EQ_U64(o.flags, LM_METRO_SAMPLE_VERTICES | LM_METRO_SAMPLE_FACES | LM_METRO_SAMPLE_EDGES);
    CHECK_EQ_U64(o.face_samples, 0);
    CHECK_EQ_U64(o.edge_samples, 0);
    CHECK_EQ_U64(o.diagonal, LM_METRO_DIAGONAL_FIRST_MESH);
    CHECK_EQ_U64(o.num_threads, 0);
    CHECK(o.progress == NULL);
    CHECK(o.progress_user == NULL);
    CHECK_EQ_U64(o.seed, o2.seed);
    CHECK(LM_METRO_SAMPLE_VERTICES == 1 && LM_METRO_SAMPLE_FACES == 2 && LM_METRO_SAMPLE_EDGES == 4);
    CHECK(LM_METRO_DIAGONAL_FIRST_MESH == 0 && LM_METRO_DIAGONAL_METRO == 1);
    CHECK(LM_MAX_THREADS >= 4);
}

static void test_parallel_planes(void) {
    LmMesh *a = make_grid(10, NULL, 0.0), *b = make_grid(7, NULL, 0.25);
    LmMetroOptions o = lm_metro_options_default();
    LmMetroReport r = fresh_report(), rm = fresh_report(), rn = fresh_report();
    LmTopologyReport ta;
    CHECK(a != NULL && b != NULL);
    CHECK_EQ_U64(lm_mesh_vertex_count(a), 121);
    CHECK_EQ_U64(lm_mesh_triangle_count(a), 200);
    CHECK_EQ_U64(lm_mesh_vertex_count(b), 64);
    CHECK_EQ_U64(lm_mesh_triangle_count(b), 98);
    o.flags = LM_METRO_SAMPLE_VERTICES | LM_METRO_SAMPLE_FACES;
    o.face_samples = 10000;
    CHECK_OK(lm_metro(a, b, &o, &r));
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.reserved0, 0);
    CHECK_NEAR(r.forward.max, 0.25, 1e-6);
    CHECK_NEAR(r.forward.mean, 0.25, 1e-6);
    CHECK_NEAR(r.forward.rms, 0.25, 1e-6);
    CHECK_NEAR(r.backward.max, 0.25, 1e-6);
    CHECK_NEAR(r.backward.mean, 0.25, 1e-6);
    CHECK_NEAR(r.backward.rms, 0.25, 1e-6);
    CHECK_EQ_U64(r.forward.samples, 121 + 10000);
    CHECK_EQ_U64(r.backward.samples, 64 + 10000);
    CHECK(r.hausdorff == (r.forward.max > r.backward.max ? r.forward.max : r.backward.max));
    FILL_REPORT(ta);
    CHECK_OK(lm_mesh_topology(a, &ta));
    CHECK(r.diagonal == ta.diagonal);
    CHECK_NEAR(r.diagonal, sqrt(2.0), 1e-12);

    /* Metro's diagonal: the union box enlarged by 2 % of its diagonal on every side. */
    o.diagonal = LM_METRO_DIAGONAL_METRO;
    CHECK_OK(lm_metro(a, b, &o, &rm));
    {
        double ex = 1.0, ey = 1.0, ez = 0.25, d = sqrt(ex * ex + ey * ey + ez * ez), pad = 0.04 * d;
        double expected = sqrt((ex + pad) * (ex + pad) + (ey + pad) * (ey + pad) + (ez + pad) * (ez + pad));
        CHECK_NEAR(rm.diagonal, expected, 1e-12);
        CHECK(rm.diagonal > r.diagonal);
    }
    CHECK(rm.forward.mean == r.forward.mean && rm.backward.rms == r.backward.rms);

    /* Sampling modes. */
    o = lm_metro_options_default();
    o.flags = LM_METRO_SAMPLE_VERTICES;
    o.face_samples = 3000; /* ignored without LM_METRO_SAMPLE_FACES */
    CHECK_OK(lm_metro(a, b, &o, &rn));
    CHECK_EQ_U64(rn.forward.samples, 121);
    CHECK_EQ_U64(rn.backward.samples, 64);
    CHECK_NEAR(rn.forward.max, 0.25, 1e-6);
    o.flags = LM_METRO_SAMPLE_FACES;
    CHECK_OK(lm_metro(a, b, &o, &rn));
    CHECK_EQ_U64(rn.forward.samples, 3000);
    CHECK_EQ_U64(rn.backward.samples, 3000);
    o.flags = LM_METRO_SAMPLE_EDGES;
    o.edge_samples = 500;
    CHECK_OK(lm_metro(a, b, &o, &rn));
    CHECK_EQ_U64(rn.forward.samples, 500);
    CHECK_EQ_U64(rn.backward.samples, 500);
    CHECK_NEAR(rn.forward.mean, 0.25, 1e-6);
    CHECK_NEAR(rn.backward.max, 0.25, 1e-6);
    /* Edges only with edge_samples 0: as many as face_samples asks for (faces being off), else
       Metro's default of 10 per triangle of the larger mesh. */
    o.edge_samples = 0;
    CHECK_OK(lm_metro(a, b, &o, &rn));
    CHECK_EQ_U64(rn.forward.samples, 3000);
    o.face_samples = 0;
    CHECK_OK(lm_metro(a, b, &o, &rn));
    CHECK_EQ_U64(rn.forward.samples, 2000);
    CHECK_EQ_U64(rn.backward.samples, 2000);
    o.face_samples = 3000;
    o.edge_samples = 500;
    o.flags = LM_METRO_SAMPLE_VERTICES | LM_METRO_SAMPLE_FACES; /* edge_samples ignored without EDGES */
    CHECK_OK(lm_metro(a, b, &o, &rn));
    CHECK_EQ_U64(rn.forward.samples, 121 + 3000);
    /* Default flags: edge_samples 0 = as many as face samples. */
    o.flags = LM_METRO_SAMPLE_VERTICES | LM_METRO_SAMPLE_FACES | LM_METRO_SAMPLE_EDGES;
    o.edge_samples = 0;
    CHECK_OK(lm_metro(a, b, &o, &rn));
    CHECK_EQ_U64(rn.forward.samples, 121 + 3000 + 3000);
    CHECK_EQ_U64(rn.backward.samples, 64 + 3000 + 3000);
    CHECK_NEAR(rn.forward.max, 0.25, 1e-6);
    CHECK_NEAR(rn.backward.rms, 0.25, 1e-6);
    o.face_samples = 0; /* 0 = 10 x the larger triangle count */
    o.edge_samples = 300;
    CHECK_OK(lm_metro(a, b, &o, &rn));
    CHECK_EQ_U64(rn.forward.samples, 121 + 300 + 2000);
    CHECK_EQ_U64(rn.backward.samples, 64 + 300 + 2000);

    /* NULL options = defaults (vertices, 10 x 200 edge and face samples). */
    rn = fresh_report();
    CHECK_OK(lm_metro(a, b, NULL, &rn));
    CHECK_EQ_U64(rn.forward.samples, 121 + 2000 + 2000);
    CHECK_EQ_U64(rn.backward.samples, 64 + 2000 + 2000);
    CHECK_NEAR(rn.forward.max, 0.25, 1e-6);
    CHECK(rn.diagonal == ta.diagonal);

    /* A mesh against itself. */
    CHECK_OK(lm_metro(a, a, NULL, &rn));
    CHECK(rn.forward.max < 1e-12 && rn.backward.max < 1e-12 && rn.hausdorff < 1e-12);

    /* An older, smaller report: only its `size` bytes are written (here: forward only). */
    {
        LmMetroReport small;
        FILL_REPORT(small);
        small.size = (uint32_t)(8 + sizeof(LmDistanceStats));
        o = lm_metro_options_default();
        o.flags = LM_METRO_SAMPLE_VERTICES | LM_METRO_SAMPLE_FACES;
        o.face_samples = 10000;
        CHECK_OK(lm_metro(a, b, &o, &small));
        CHECK_EQ_U64(small.size, 8 + sizeof(LmDistanceStats));
        CHECK_EQ_U64(small.forward.samples, 121 + 10000);
        CHECK(small.forward.max == r.forward.max);
        CHECK(all_bytes(&small.backward, sizeof small - 8 - sizeof(LmDistanceStats), 0xAB));
    }
    lm_mesh_destroy(a);
    lm_mesh_destroy(b);
}

static void test_determinism(void) {
    LmMesh *a = make_grid(24, bumps, 0.0), *b = make_grid(11, NULL, 0.01);
    LmMetroOptions o = lm_metro_options_default();
    LmMetroReport r1 = fresh_report(), r2 = fresh_report(), t1 = fresh_report(), t4 = fresh_report(),
                  other = fresh_report();
    CHECK(a != NULL && b != NULL);
    o.face_samples = 12000; /* several 4096-sample chunks per direction */
    o.edge_samples = 3000;
    CHECK_OK(lm_metro(a, b, &o, &r1));
    CHECK_OK(lm_metro(a, b, &o, &r2));
    CHECK(memcmp(&r1, &r2, sizeof r1) == 0);
    CHECK(r1.forward.max > 0.01 && r1.forward.mean > 0.0 && r1.forward.rms >= r1.forward.mean);
    CHECK(r1.forward.max >= r1.forward.rms);
    o.num_threads = 1;
    CHECK_OK(lm_metro(a, b, &o, &t1));
    o.num_threads = 4;
    CHECK_OK(lm_metro(a, b, &o, &t4));
    CHECK(memcmp(&t1, &t4, sizeof t1) == 0);
    CHECK(memcmp(&t1, &r1, sizeof t1) == 0);
    /* The seed matters (and only a little). */
    o.seed = r1.forward.samples + 12345u;
    CHECK_OK(lm_metro(a, b, &o, &other));
    CHECK(memcmp(&other, &r1, sizeof r1) != 0);
    CHECK_NEAR(other.forward.mean, r1.forward.mean, 0.02 * r1.forward.mean);
    lm_mesh_destroy(a);
    lm_mesh_destroy(b);
}

static void test_validation(void) {
    LmMesh *a = make_grid(4, NULL, 0.0), *b = make_grid(3, NULL, 0.5);
    LmMetroOptions o;
    LmMetroReport r;
    union {
        LmMetroOptions o;
        unsigned char bytes[sizeof(LmMetroOptions) + 64];
    } big;
    CHECK(a != NULL && b != NULL);

#define EXPECT_FAIL(call, status, substr)      \
    do {                                       \
        FILL_REPORT(r);                        \
        CHECK_STATUS(call, status, substr);    \
        CHECK(REPORT_UNTOUCHED(r));            \
    } while (0)

    o = lm_metro_options_default();
    EXPECT_FAIL(lm_metro(NULL, b, &o, &r), LM_STATUS_NULL_ARGUMENT, "lm_metro: a is NULL");
    EXPECT_FAIL(lm_metro(a, NULL, &o, &r), LM_STATUS_NULL_ARGUMENT, "lm_metro: b is NULL");
    EXPECT_FAIL(lm_metro(NULL, NULL, NULL, &r), LM_STATUS_NULL_ARGUMENT, "lm_metro: a is NULL");
    CHECK_STATUS(lm_metro(a, b, &o, NULL), LM_STATUS_NULL_ARGUMENT, "lm_metro: out_report is NULL");

    /* options->size: too small, not a multiple of 4, from a newer header. */
    o.size = 8;
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "lm_metro: options->size is 8");
    o.size = 0;
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "options->size is 0");
    o.size = (uint32_t)sizeof(LmMetroOptions) - 8;
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "options->size");
    memset(&big, 0, sizeof big);
    big.o = lm_metro_options_default();
    big.o.size = (uint32_t)sizeof(LmMetroOptions) + 2;
    EXPECT_FAIL(lm_metro(a, b, &big.o, &r), LM_STATUS_INVALID_ARGUMENT, "options->size");
    big.o.size = (uint32_t)sizeof(LmMetroOptions) + 8;
    EXPECT_FAIL(lm_metro(a, b, &big.o, &r), LM_STATUS_UNSUPPORTED, "newer");
    big.o.size = (uint32_t)sizeof big;
    EXPECT_FAIL(lm_metro(a, b, &big.o, &r), LM_STATUS_UNSUPPORTED, "lm_metro: options->size");

    /* Flags, diagonal, thread count, nothing to sample. */
    o = lm_metro_options_default();
    o.flags = LM_METRO_SAMPLE_VERTICES | LM_METRO_SAMPLE_FACES | (1u << 7);
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "flags has unknown bits 0x80");
    o.flags = 1u << 31;
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "flags");
    o = lm_metro_options_default();
    o.diagonal = 7;
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "options->diagonal 7");
    o = lm_metro_options_default();
    o.flags = 0;
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "no samples");
    o = lm_metro_options_default();
    o.num_threads = LM_MAX_THREADS + 1;
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "num_threads");
    /* Absurd sample counts (totals would overflow 64 bits) are invalid arguments, not crashes. */
    o = lm_metro_options_default();
    o.face_samples = UINT64_MAX;
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "lm_metro: ");
    CHECK(strstr(lm_last_error_message(), "samples") != NULL);
    o = lm_metro_options_default();
    CHECK_EQ_U64(LM_METRO_MAX_SAMPLES, (uint64_t)1 << 40);
    o.face_samples = (uint64_t)LM_METRO_MAX_SAMPLES + 1;
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "1099511627777");
    o = lm_metro_options_default();
    o.face_samples = 100;
    o.edge_samples = (uint64_t)LM_METRO_MAX_SAMPLES + 1;
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "samples");
    o = lm_metro_options_default();
    o.edge_samples = UINT64_MAX;
    EXPECT_FAIL(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "samples");
    o.flags = LM_METRO_SAMPLE_VERTICES | LM_METRO_SAMPLE_FACES; /* edge_samples ignored without EDGES */
    FILL_REPORT(r);
    CHECK_OK(lm_metro(a, b, &o, &r));

    /* Report size. */
    o = lm_metro_options_default();
    FILL_REPORT(r);
    r.size = 0;
    CHECK_STATUS(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "lm_metro: out_report->size is 0");
    CHECK(r.size == 0 && all_bytes((const unsigned char *)&r + 4, sizeof r - 4, 0xAB));
    r.size = 2;
    CHECK_STATUS(lm_metro(a, b, &o, &r), LM_STATUS_INVALID_ARGUMENT, "out_report->size");
    CHECK(r.size == 2 && all_bytes((const unsigned char *)&r + 4, sizeof r - 4, 0xAB));

    /* The same options still work after all that. */
    o = lm_metro_options_default();
    o.face_samples = 1000;
    r = fresh_report();
    CHECK_OK(lm_metro(a, b, &o, &r));
    CHECK_NEAR(r.hausdorff, 0.5, 1e-6);
#undef EXPECT_FAIL
    lm_mesh_destroy(a);
    lm_mesh_destroy(b);
}

static void test_progress(void) {
    LmMesh *a = make_grid(20, bumps, 0.0), *b = make_grid(9, NULL, 0.1);
    LmMetroOptions o = lm_metro_options_default();
    LmMetroReport r = fresh_report(), plain = fresh_report();
    static Recorder rec;
    int i, monotone = 1, in_range = 1, ones = 0;
    double t0, ms;
    CHECK(a != NULL && b != NULL);
    /* 2 x (40000 + vertices) samples in 4096-sample chunks: about 20 progress calls. (Kept
     * moderate so the program stays quick under valgrind on a debug build.) */
    o.flags = LM_METRO_SAMPLE_VERTICES | LM_METRO_SAMPLE_FACES;
    o.face_samples = 40000;
    CHECK_OK(lm_metro(a, b, &o, &plain));

    recorder_init(&rec);
    rec.probe = a;
    o.progress = record_progress;
    o.progress_user = &rec;
    t0 = lm_test_now_ms();
    CHECK_OK(lm_metro(a, b, &o, &r));
    ms = lm_test_now_ms() - t0;
    CHECK(memcmp(&r, &plain, sizeof r) == 0); /* progress does not change the result */
    CHECK_EQ_U64(rec.wrong_user, 0);
    CHECK_EQ_U64(rec.probe_failures, 0);
    CHECK(rec.calls >= 10);  /* called many times */
    CHECK(rec.calls <= LM_MAX_PROGRESS_CALLS(ms)); /* throttled */
    CHECK(!rec.overflow);
    for (i = 0; i < rec.calls && i < MAX_CALLS; i++) {
        float f = rec.fractions[i];
        if (!(f >= 0.0f && f <= 1.0f)) in_range = 0;
        if (i > 0 && f < rec.fractions[i - 1]) monotone = 0;
        if (f == 1.0f) ones++;
    }
    CHECK(in_range);
    CHECK(monotone);
    CHECK(rec.calls > 0 && rec.fractions[rec.calls - 1] == 1.0f); /* the last is exactly 1.0 */
    CHECK_EQ_U64(ones, 1);
    printf("progress: %d calls, first %.4f, last %.4f\n", rec.calls, rec.calls ? rec.fractions[0] : -1.0,
           rec.calls ? rec.fractions[rec.calls - 1] : -1.0);

    /* With one worker thread: same promises, same result. */
    recorder_init(&rec);
    o.num_threads = 1;
    t0 = lm_test_now_ms();
    CHECK_OK(lm_metro(a, b, &o, &r));
    ms = lm_test_now_ms() - t0;
    CHECK(memcmp(&r, &plain, sizeof r) == 0);
    CHECK(rec.calls >= 10 && rec.calls <= LM_MAX_PROGRESS_CALLS(ms));
    CHECK(rec.calls > 0 && rec.fractions[rec.calls - 1] == 1.0f);
    monotone = 1;
    for (i = 1; i < rec.calls; i++) {
        if (rec.fractions[i] < rec.fractions[i - 1]) monotone = 0;
    }
    CHECK(monotone);
    o.num_threads = 0;

    /* Cancel once past 30 %: CANCELLED, report untouched, no call after the cancel. */
    recorder_init(&rec);
    rec.cancel_above = 0.3f;
    FILL_REPORT(r);
    CHECK_STATUS(lm_metro(a, b, &o, &r), LM_STATUS_CANCELLED, "lm_metro: cancelled");
    CHECK(REPORT_UNTOUCHED(r));
    CHECK(rec.cancelled);
    CHECK_EQ_U64(rec.calls_after_cancel, 0);
    CHECK(rec.calls > 0 && rec.fractions[rec.calls - 1] > 0.3f && rec.fractions[rec.calls - 1] < 1.0f);

    /* Cancel on the final 1.0: still CANCELLED with the report untouched. */
    recorder_init(&rec);
    rec.cancel_at_one = 1;
    o.face_samples = 10000;
    FILL_REPORT(r);
    CHECK_STATUS(lm_metro(a, b, &o, &r), LM_STATUS_CANCELLED, "cancel");
    CHECK(REPORT_UNTOUCHED(r));
    CHECK(rec.calls > 0 && rec.fractions[rec.calls - 1] == 1.0f);
    CHECK_EQ_U64(rec.calls_after_cancel, 0);

    /* A cancel from a single-threaded run. */
    recorder_init(&rec);
    rec.cancel_above = 0.5f;
    o.num_threads = 1;
    FILL_REPORT(r);
    CHECK_STATUS(lm_metro(a, b, &o, &r), LM_STATUS_CANCELLED, "cancel");
    CHECK(REPORT_UNTOUCHED(r));
    CHECK_EQ_U64(rec.calls_after_cancel, 0);

    /* After a cancel, the next call works and clears the message. */
    o.progress = NULL;
    o.progress_user = NULL;
    o.face_samples = 2000;
    r = fresh_report();
    CHECK_OK(lm_metro(a, b, &o, &r));
    CHECK_EQ_U64(r.forward.samples, 441 + 2000);
    lm_mesh_destroy(a);
    lm_mesh_destroy(b);
}

/* ---- A progress callback that itself calls lm_metro (the header allows any lm_* call). ----
 * Run in a forked child, so that a deadlock becomes a failed check instead of a hung test: the
 * child writes a heartbeat byte after each nested call, and the parent gives up when none
 * arrives for a while. Forks happen before this process starts any worker thread. */
static int heartbeat_fd = -1;
static LmMesh *nested_a, *nested_b;
static uint32_t nested_threads;
static int nested_failures;

static int nested_metro_progress(void *user, float fraction) {
    LmMetroOptions o = lm_metro_options_default();
    LmMetroReport r = fresh_report();
    char beat = 'h';
    (void)user;
    (void)fraction;
    o.face_samples = 1000;
    o.num_threads = nested_threads;
    if (lm_metro(nested_a, nested_b, &o, &r) != LM_STATUS_OK || fabs(r.hausdorff - 0.2) > 1e-6) nested_failures++;
    if (write(heartbeat_fd, &beat, 1) != 1) nested_failures++;
    return 0;
}

static int reentrant_child(uint32_t outer_threads) {
    LmMesh *a = make_grid(12, bumps, 0.0), *b = make_grid(6, NULL, 0.1);
    LmMetroOptions o = lm_metro_options_default();
    LmMetroReport r = fresh_report();
    LmStatus s;
    nested_a = make_grid(4, NULL, 0.0);
    nested_b = make_grid(3, NULL, 0.2);
    if (!a || !b || !nested_a || !nested_b) return 2;
    o.flags = LM_METRO_SAMPLE_FACES;
    o.face_samples = 20000; /* about 10 chunks, so several progress calls */
    o.num_threads = outer_threads;
    o.progress = nested_metro_progress;
    s = lm_metro(a, b, &o, &r);
    lm_mesh_destroy(a);
    lm_mesh_destroy(b);
    lm_mesh_destroy(nested_a);
    lm_mesh_destroy(nested_b);
    return s == LM_STATUS_OK && nested_failures == 0 ? 0 : 3;
}

static void test_progress_callback_calls_lm_metro(void) {
    static const uint32_t cases[2][2] = {{2, 2}, {1, 2}}; /* outer, nested num_threads */
    /* Under valgrind everything is ~100x slower. */
    int patience_ms = getenv("LM_UNDER_VALGRIND") ? 60000 : 10000;
    int k;
    for (k = 0; k < 2; k++) {
        int fds[2], status = 0, hung = 0, beats = 0;
        pid_t pid;
        if (pipe(fds) != 0) {
            CHECK(!"pipe");
            return;
        }
        fflush(stdout);
        fflush(stderr);
        pid = fork();
        if (pid < 0) {
            CHECK(!"fork");
            return;
        }
        if (pid == 0) {
            close(fds[0]);
            heartbeat_fd = fds[1];
            nested_threads = cases[k][1];
            _exit(reentrant_child(cases[k][0]));
        }
        close(fds[1]);
        for (;;) {
            struct pollfd p;
            char buf[64];
            ssize_t n;
            p.fd = fds[0];
            p.events = POLLIN;
            p.revents = 0;
            if (poll(&p, 1, patience_ms) == 0) {
                hung = 1;
                kill(pid, SIGKILL);
                break;
            }
            n = read(fds[0], buf, sizeof buf);
            if (n <= 0) break; /* the child exited */
            beats += (int)n;
        }
        close(fds[0]);
        waitpid(pid, &status, 0);
        if (hung) {
            fprintf(stderr,
                    "    deadlock: lm_metro(num_threads=%u) whose progress callback calls lm_metro(num_threads=%u) "
                    "hung after %d nested calls (killed after %d ms without progress)\n",
                    (unsigned)cases[k][0], (unsigned)cases[k][1], beats, patience_ms);
        }
        CHECK(!hung);
        CHECK(!hung && WIFEXITED(status) && WEXITSTATUS(status) == 0);
        /* At least one call during the work and the final 1.0: updates arriving while another
         * thread is inside the callback are skipped, so there may be fewer calls than chunks. */
        if (!CHECK(hung || beats >= 2)) {
            fprintf(stderr, "    outer num_threads=%u, nested num_threads=%u: only %d nested calls\n",
                    (unsigned)cases[k][0], (unsigned)cases[k][1], beats);
        }
    }
}

static void test_handle_lifetimes(void) {
    LmMesh *a = make_grid(6, NULL, 0.0), *b = make_grid(5, NULL, 0.3), *c;
    LmMetroReport r1 = fresh_report(), r2 = fresh_report();
    LmMetroOptions o = lm_metro_options_default();
    o.face_samples = 2000;
    CHECK(a != NULL && b != NULL);
    CHECK_OK(lm_metro(a, b, &o, &r1));
    /* Destroy a mesh after passing it to lm_metro: nothing keeps a dangling reference. */
    lm_mesh_destroy(a);
    CHECK_NEAR(r1.hausdorff, 0.3, 1e-6);
    c = make_grid(6, NULL, 0.0);
    CHECK(c != NULL);
    CHECK_OK(lm_metro(c, b, &o, &r2));
    CHECK(memcmp(&r1, &r2, sizeof r1) == 0); /* same geometry, same result */
    lm_mesh_destroy(b);
    lm_mesh_destroy(c);
}

int main(void) {
    test_progress_callback_calls_lm_metro(); /* first: it forks, before any worker thread exists */
    test_options_default();
    test_parallel_planes();
    test_determinism();
    test_validation();
    test_progress();
    test_handle_lifetimes();
    return test_summary();
}
