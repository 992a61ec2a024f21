/*
 * C ABI thread-safety test: one LmMesh (a grid of 20K triangles) and a second mesh are shared
 * by 4 pthreads; each runs lm_metro (with its own thread count and progress callback) and
 * lm_mesh_topology. Every result must be bit-identical to a single-threaded run. Each thread
 * also triggers its own error and checks that lm_last_error_message() is thread-local.
 */
#include "common.h"

#include <pthread.h>

#define THREADS 4
#define ROUNDS 1

static LmMesh *shared_a;
static LmMesh *shared_b;
static LmMetroOptions base_options;
static pthread_barrier_t barrier;

typedef struct Worker {
    int id;
    uint32_t num_threads;
    LmMetroReport metro[ROUNDS];
    LmStatus metro_status[ROUNDS];
    LmTopologyReport topo;
    LmStatus topo_status;
    /* progress, recorded through this worker's own `user` pointer */
    struct Worker *self;
    int progress_calls;
    int progress_wrong_user;
    int progress_not_monotone;
    float last_fraction;
} Worker;

static int worker_progress(void *user, float fraction) {
    Worker *w = (Worker *)user;
    if (w == NULL || w->self != w) {
        if (w) w->progress_wrong_user++;
        return 0;
    }
    if (fraction < w->last_fraction || fraction < 0.0f || fraction > 1.0f) w->progress_not_monotone++;
    w->last_fraction = fraction;
    w->progress_calls++;
    return 0;
}

static double ripple(double x, double y) { return 0.03 * sin(9.0 * x + 2.0 * y) + 0.01 * cos(13.0 * y); }

static void *run_worker(void *arg) {
    Worker *w = (Worker *)arg;
    LmMetroOptions o = base_options;
    char expected[64];
    float p[3 * 8];
    static const uint32_t tri[3] = {0, 1, 2};
    LmMesh *m = LM_SENTINEL_MESH;
    int round, i;

    o.num_threads = w->num_threads;
    o.progress = worker_progress;
    o.progress_user = w;

    pthread_barrier_wait(&barrier); /* start the heavy work together */
    for (round = 0; round < ROUNDS; round++) {
        memset(&w->metro[round], 0, sizeof w->metro[round]);
        w->metro[round].size = (uint32_t)sizeof w->metro[round];
        w->last_fraction = 0.0f;
        w->metro_status[round] = lm_metro(shared_a, shared_b, &o, &w->metro[round]);
        if (w->last_fraction != 1.0f) w->progress_not_monotone++;
    }
    memset(&w->topo, 0, sizeof w->topo);
    w->topo.size = (uint32_t)sizeof w->topo;
    w->topo_status = lm_mesh_topology(shared_a, &w->topo);

    /* Thread-local errors: each thread's NaN sits at its own vertex and axis. */
    for (i = 0; i < 3 * 8; i++) p[i] = (float)(i % 5);
    p[3 * (w->id + 1) + (w->id % 3)] = (float)NAN;
    snprintf(expected, sizeof expected, "positions[%d].%c is not finite", w->id + 1, "xyz"[w->id % 3]);
    CHECK_STATUS(lm_mesh_create(p, 8, 0, tri, 1, &m), LM_STATUS_INVALID_ARGUMENT, expected);
    pthread_barrier_wait(&barrier); /* every thread has set its own message */
    CHECK(strstr(lm_last_error_message(), expected) != NULL);
    pthread_barrier_wait(&barrier);
    if (w->id == 0) {
        /* A success on thread 0 clears only thread 0's message. */
        float buf[3];
        LmTopologyReport t;
        memset(&t, 0, sizeof t);
        t.size = (uint32_t)sizeof t;
        CHECK_STATUS(lm_mesh_copy_positions(shared_b, buf, 3), LM_STATUS_BUFFER_TOO_SMALL, "lm_mesh_copy_positions");
        CHECK_OK(lm_mesh_topology(shared_b, &t));
    }
    pthread_barrier_wait(&barrier);
    if (w->id == 0) {
        CHECK(lm_last_error_message()[0] == '\0');
    } else {
        CHECK(strstr(lm_last_error_message(), expected) != NULL);
    }
    CHECK(m == LM_SENTINEL_MESH);

    /* Handles created and destroyed on this thread while the shared ones are in use elsewhere. */
    {
        LmMesh *own = make_grid(8 + (unsigned)w->id, ripple, 0.0);
        LmMetroReport r;
        LmMetroOptions small = lm_metro_options_default();
        small.face_samples = 500;
        memset(&r, 0, sizeof r);
        r.size = (uint32_t)sizeof r;
        CHECK(own != NULL);
        CHECK_OK(lm_metro(own, shared_b, &small, &r));
        CHECK(r.forward.samples > 500);
        lm_mesh_destroy(own);
    }
    return NULL;
}

int main(void) {
    Worker workers[THREADS];
    pthread_t tids[THREADS];
    static const uint32_t thread_counts[THREADS] = {0, 1, 2, 4};
    LmMetroReport reference;
    LmTopologyReport reference_topo;
    int i, round;
    double ms;

    shared_a = make_grid(100, NULL, 0.0); /* 10201 vertices, 20000 triangles */
    shared_b = make_grid(40, ripple, 0.02);
    CHECK(shared_a != NULL && shared_b != NULL);
    if (shared_a == NULL || shared_b == NULL) return test_summary();
    CHECK_EQ_U64(lm_mesh_triangle_count(shared_a), 20000);

    base_options = lm_metro_options_default();
    base_options.face_samples = 8000;
    base_options.edge_samples = 2000;

    /* Single-threaded reference. */
    {
        LmMetroOptions o = base_options;
        o.num_threads = 1;
        memset(&reference, 0, sizeof reference);
        reference.size = (uint32_t)sizeof reference;
        CHECK_OK(lm_metro(shared_a, shared_b, &o, &reference));
        memset(&reference_topo, 0, sizeof reference_topo);
        reference_topo.size = (uint32_t)sizeof reference_topo;
        CHECK_OK(lm_mesh_topology(shared_a, &reference_topo));
        CHECK_EQ_U64(reference.forward.samples, 10201 + 2000 + 8000);
        CHECK(reference.forward.max > 0.02 && reference.forward.max < 0.07);
        CHECK_EQ_U64(reference_topo.edges, 30200);
        CHECK_EQ_U64(reference_topo.boundary_loops, 1);
    }

    if (pthread_barrier_init(&barrier, NULL, THREADS) != 0) {
        CHECK(!"pthread_barrier_init");
        return test_summary();
    }
    ms = lm_test_now_ms();
    for (i = 0; i < THREADS; i++) {
        memset(&workers[i], 0, sizeof workers[i]);
        workers[i].id = i;
        workers[i].num_threads = thread_counts[i];
        workers[i].self = &workers[i];
        CHECK(pthread_create(&tids[i], NULL, run_worker, &workers[i]) == 0);
    }
    for (i = 0; i < THREADS; i++) CHECK(pthread_join(tids[i], NULL) == 0);
    ms = lm_test_now_ms() - ms;
    pthread_barrier_destroy(&barrier);

    for (i = 0; i < THREADS; i++) {
        Worker *w = &workers[i];
        for (round = 0; round < ROUNDS; round++) {
            CHECK_EQ_I64(w->metro_status[round], LM_STATUS_OK);
            CHECK(memcmp(&w->metro[round], &reference, sizeof reference) == 0);
        }
        CHECK_EQ_I64(w->topo_status, LM_STATUS_OK);
        CHECK(memcmp(&w->topo, &reference_topo, sizeof reference_topo) == 0);
        CHECK_EQ_U64(w->progress_wrong_user, 0);
        CHECK_EQ_U64(w->progress_not_monotone, 0);
        CHECK(w->progress_calls >= 2 * ROUNDS && w->progress_calls <= ROUNDS * LM_MAX_PROGRESS_CALLS(ms));
    }

    lm_mesh_destroy(shared_a);
    lm_mesh_destroy(shared_b);
    return test_summary();
}
