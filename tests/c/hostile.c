/*
 * Issue 20 ("tried as a hostile user would"): each defect found through the C ABI, as a named
 * regression test. Every test asserts the documented status, the message, and that the process
 * is still alive and usable afterwards.
 */
#include "common.h"
#include "shapes.h"

#include <errno.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>

#define now_ms lm_test_now_ms

static int slow_tool(void) { return getenv("LM_UNDER_VALGRIND") != NULL || getenv("LM_UNDER_ASAN") != NULL; }

typedef struct {
    int calls;
    double first_ms;
} CancelAtFirst;

static int cancel_at_first(void *user, float fraction) {
    CancelAtFirst *c = (CancelAtFirst *)user;
    (void)fraction;
    if (c->calls++ == 0) c->first_ms = now_ms();
    return 1;
}

/* Defects 1 and 2: face_samples = LM_METRO_MAX_SAMPLES aborted ("memory allocation of
 * 38654705736 bytes failed"); at 2^32 the cancel landed after 77 s, at 1e9 not within 20 s. */
static void metro_max_samples_cancels_promptly_without_abort(void) {
    const uint64_t counts[3] = {LM_METRO_MAX_SAMPLES, (uint64_t)1 << 32, 1000000000u};
    LmMesh *a = sphere(2, NULL);
    int k;
    CHECK(a != NULL);
    for (k = 0; k < 3; k++) {
        LmMetroOptions o = lm_metro_options_default();
        LmMetroReport r;
        CancelAtFirst c = {0, 0.0};
        double start, took;
        FILL_REPORT(r);
        o.face_samples = counts[k];
        o.progress = cancel_at_first;
        o.progress_user = &c;
        start = now_ms();
        CHECK_STATUS(lm_metro(a, a, &o, &r), LM_STATUS_CANCELLED, "cancel");
        took = now_ms() - start;
        CHECK(REPORT_UNTOUCHED(r));
        CHECK_EQ_I64(c.calls, 1);
        printf("metro %llu samples: first progress after %.1f ms, CANCELLED after %.1f ms\n",
               (unsigned long long)counts[k], c.first_ms - start, took);
        if (!slow_tool()) {
            CHECK(c.first_ms - start < 100.0);
            CHECK(took < 200.0);
        }
    }
    /* Still usable. */
    {
        LmMetroOptions o = lm_metro_options_default();
        LmMetroReport r;
        r.size = sizeof r;
        o.face_samples = 1000;
        CHECK_OK(lm_metro(a, a, &o, &r));
        CHECK(r.hausdorff < 1e-6);
    }
    lm_mesh_destroy(a);
}

/* Defect 1: gutter_texels = 1e20 (finite) allocated without bound and aborted. */
static void atlas_huge_gutter_is_invalid_argument(void) {
    const double gutters[5] = {1e19, 1e20, 1e300, 1.7976931348623157e308, 1024.0};
    LmMesh *m = sphere(1, NULL);
    int k;
    CHECK(m != NULL);
    for (k = 0; k < 5; k++) {
        LmAtlasOptions o = lm_atlas_options_default();
        LmAtlas *atlas = NULL;
        o.width = 256;
        o.height = 256;
        o.gutter_texels = gutters[k];
        CHECK_STATUS(lm_atlas_generate(m, &o, &atlas, NULL), LM_STATUS_INVALID_ARGUMENT, "gutter_texels");
        CHECK(atlas == NULL);
    }
    lm_mesh_destroy(m);
}

static const float OCT_P[6][3] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};

/* Defect 3: the header lists NOT_MANIFOLD, but these three returned OK and kept the
 * non-manifold edge or vertex in the control mesh. */
static void simplify_non_manifold_is_not_manifold(void) {
    float p[13][3];
    uint32_t t[17][3];
    LmMesh *m = NULL;
    LmSimplifyOptions o = lm_simplify_options_default();
    int f, c, injective;
    o.target_triangles = 4;
    o.flags = LM_SIMPLIFY_NO_METRO;
    for (injective = 0; injective < 2; injective++) {
        o.flags = LM_SIMPLIFY_NO_METRO | (injective ? 0u : LM_SIMPLIFY_UNCONSTRAINED);
        /* An octahedron with a fin on edge (0, 2). */
        memcpy(p, OCT_P, sizeof OCT_P);
        p[6][0] = 1.0f, p[6][1] = 1.0f, p[6][2] = 0.0f;
        memcpy(t, FACES, sizeof FACES);
        t[8][0] = 0, t[8][1] = 2, t[8][2] = 6;
        CHECK_OK(lm_mesh_create(&p[0][0], 7, 0, &t[0][0], 9, &m));
        {
            LmMesh *control = LM_SENTINEL_MESH;
            CHECK_STATUS(lm_simplify_injective(m, &o, NULL, NULL, &control, NULL, NULL), LM_STATUS_NOT_MANIFOLD,
                         "edge (0, 2) is not manifold: used by 3 triangles");
            CHECK(control == LM_SENTINEL_MESH);
        }
        lm_mesh_destroy(m);
        /* The first face twice. */
        memcpy(t, FACES, sizeof FACES);
        t[8][0] = FACES[0][0], t[8][1] = FACES[0][1], t[8][2] = FACES[0][2];
        CHECK_OK(lm_mesh_create(&p[0][0], 6, 0, &t[0][0], 9, &m));
        {
            LmMesh *control = LM_SENTINEL_MESH;
            CHECK_STATUS(lm_simplify_injective(m, &o, NULL, NULL, &control, NULL, NULL), LM_STATUS_NOT_MANIFOLD,
                         "used by 3 triangles");
            CHECK(control == LM_SENTINEL_MESH);
        }
        lm_mesh_destroy(m);
        /* Two octahedra sharing vertex 0: the second moved by +2x, its -x corner is vertex 0. */
        memcpy(p, OCT_P, sizeof OCT_P);
        for (f = 0; f < 6; f++) {
            for (c = 0; c < 3; c++) p[6 + f][c] = OCT_P[f][c] + (c == 0 ? 2.0f : 0.0f);
        }
        memcpy(t, FACES, sizeof FACES);
        for (f = 0; f < 8; f++) {
            for (c = 0; c < 3; c++) t[8 + f][c] = FACES[f][c] == 1 ? 0 : FACES[f][c] + 6;
        }
        CHECK_OK(lm_mesh_create(&p[0][0], 12, 0, &t[0][0], 16, &m));
        {
            LmMesh *control = LM_SENTINEL_MESH;
            CHECK_STATUS(lm_simplify_injective(m, &o, NULL, NULL, &control, NULL, NULL), LM_STATUS_NOT_MANIFOLD,
                         "vertex 0 is not manifold");
            CHECK(control == LM_SENTINEL_MESH);
        }
        lm_mesh_destroy(m);
    }
}

/* A one-joint skin over a subdivided octahedron, every vertex weighted 1 to joint 0. */
static LmSkin *one_joint_skin(LmMesh *mesh) {
    int32_t parents[1] = {-1};
    double rot[4] = {0, 0, 0, 1}, tr[3] = {0, 0, 0};
    LmSkeleton *sk = NULL;
    LmSkin *skin = NULL;
    size_t n = lm_mesh_vertex_count(mesh), v;
    uint32_t *joints = (uint32_t *)calloc(4 * n, sizeof *joints);
    float *weights = (float *)calloc(4 * n, sizeof *weights);
    if (joints != NULL && weights != NULL && lm_skeleton_create(1, parents, NULL, rot, tr, &sk) == LM_STATUS_OK) {
        for (v = 0; v < n; v++) weights[4 * v] = 1.0f;
        if (lm_skin_create(sk, mesh, joints, weights, &skin, NULL) != LM_STATUS_OK) skin = NULL;
    }
    lm_skeleton_destroy(sk);
    free(joints);
    free(weights);
    return skin;
}

/* Defect 5: an all-NaN map over a valid atlas was written with offset 0, scale 0.99998. */
static void export_gltf_nan_map_is_invalid_argument(void) {
    LmMesh *m = sphere(2, NULL);
    LmSkin *skin = m ? one_joint_skin(m) : NULL;
    LmAtlasOptions ao = lm_atlas_options_default();
    LmAtlas *atlas = NULL;
    float map[64 * 64];
    struct stat st;
    int i;
    CHECK(skin != NULL);
    ao.width = 64;
    ao.height = 64;
    CHECK_OK(lm_atlas_generate(m, &ao, &atlas, NULL));
    for (i = 0; i < 64 * 64; i++) map[i] = NAN;
    remove("nan_map.glb");
    CHECK_STATUS(lm_export_gltf("nan_map.glb", skin, NULL, NULL, atlas, map, 64, 64), LM_STATUS_INVALID_ARGUMENT,
                 "texel (0, 0)");
    CHECK(stat("nan_map.glb", &st) != 0); /* nothing written */
    /* One NaN among finite values, named by its texel. */
    for (i = 0; i < 64 * 64; i++) map[i] = 0.001f * (float)(i % 7);
    map[3 * 64 + 5] = NAN;
    CHECK_STATUS(lm_export_gltf("nan_map.glb", skin, NULL, NULL, atlas, map, 64, 64), LM_STATUS_INVALID_ARGUMENT,
                 "texel (5, 3)");
    map[3 * 64 + 5] = 0.0f;
    CHECK_OK(lm_export_gltf("nan_map.glb", skin, NULL, NULL, atlas, map, 64, 64));
    CHECK(stat("nan_map.glb", &st) == 0 && st.st_size > 0);
    remove("nan_map.glb");
    lm_atlas_destroy(atlas);
    lm_skin_destroy(skin);
    lm_mesh_destroy(m);
}

/* Defect 6: the bind quaternion (1e308, 1e308, 1e308, 1e308), whose squared norm overflows,
 * was accepted and failed later in lm_skeleton_world. It stands for the rotation
 * (0.5, 0.5, 0.5, 0.5). */
static void skeleton_huge_quaternion_is_normalised(void) {
    int32_t parents[2] = {-1, 0};
    double rot[8] = {1e308, 1e308, 1e308, 1e308, 0, 0, -1.7e308, 1.7e308};
    double tr[6] = {0, 0, 0, 1, 0, 0};
    double wr[8], wt[6];
    LmSkeleton *sk = NULL;
    int k;
    CHECK_OK(lm_skeleton_create(2, parents, NULL, rot, tr, &sk));
    CHECK_OK(lm_skeleton_world(sk, NULL, NULL, wr, wt));
    for (k = 0; k < 4; k++) CHECK_NEAR(wr[k], 0.5, 1e-15);
    for (k = 0; k < 8; k++) CHECK(isfinite(wr[k]));
    for (k = 0; k < 6; k++) CHECK(isfinite(wt[k]));
    lm_skeleton_destroy(sk);
}

/* Defect 6: an endless file (a symlink to /dev/zero) read until memory ran out and reported
 * IO "out of memory"; it is OUT_OF_MEMORY. Run in a child limited to 1 GiB of address space,
 * so the machine's memory is never at stake. */
static void mesh_load_endless_file_is_out_of_memory(void) {
    pid_t pid;
    int status = 0;
    if (slow_tool()) {
        printf("mesh_load_endless_file_is_out_of_memory: skipped under valgrind/ASan (they need the address space)\n");
        return;
    }
    remove("endless.obj");
    if (symlink("/dev/zero", "endless.obj") != 0) {
        printf("mesh_load_endless_file_is_out_of_memory: skipped, symlink failed (errno %d)\n", errno);
        return;
    }
    fflush(stdout);
    pid = fork();
    if (pid == 0) {
        struct rlimit lim;
        LmMesh *m = LM_SENTINEL_MESH;
        LmStatus s;
        lim.rlim_cur = lim.rlim_max = (rlim_t)1 << 30;
        if (setrlimit(RLIMIT_AS, &lim) != 0) _exit(100);
        s = lm_mesh_load("endless.obj", &m);
        if (m != LM_SENTINEL_MESH) _exit(101);
        if (s == LM_STATUS_OUT_OF_MEMORY && strstr(lm_last_error_message(), "endless.obj") != NULL) _exit(0);
        fprintf(stderr, "lm_mesh_load: %s: %s\n", lm_status_name(s), lm_last_error_message());
        _exit(102);
    }
    CHECK(pid > 0);
    if (pid > 0) {
        CHECK(waitpid(pid, &status, 0) == pid);
        CHECK(WIFEXITED(status));
        CHECK_EQ_I64(WEXITSTATUS(status), 0);
    }
    remove("endless.obj");
}

static uint64_t fnv1a(const unsigned char *b, size_t n) {
    uint64_t h = 0xcbf29ce484222325ull;
    size_t i;
    for (i = 0; i < n; i++) h = (h ^ b[i]) * 0x100000001b3ull;
    return h;
}

static unsigned char *read_all(const char *path, size_t *n) {
    FILE *f = fopen(path, "rb");
    unsigned char *b = NULL;
    long len;
    if (f == NULL) return NULL;
    if (fseek(f, 0, SEEK_END) == 0 && (len = ftell(f)) > 0 && fseek(f, 0, SEEK_SET) == 0) {
        b = (unsigned char *)malloc((size_t)len);
        if (b != NULL && fread(b, 1, (size_t)len, f) != (size_t)len) {
            free(b);
            b = NULL;
        }
        *n = (size_t)len;
    }
    fclose(f);
    return b;
}

static int write_all(const char *path, const unsigned char *b, size_t n) {
    FILE *f = fopen(path, "wb");
    int ok;
    if (f == NULL) return 0;
    ok = fwrite(b, 1, n, f) == n;
    return fclose(f) == 0 && ok;
}

/* Defect 4: a .lmp with a correct hash but alpha = 2, -5 or 1e300, beta = -1e308, or d = 10x
 * the envelope or 1e300 for a MAPPED point loaded OK; lm_param_rebuild then gave Inf. */
static void param_load_out_of_range_values_is_parse(void) {
    LmMesh *control = sphere(1, NULL), *detail = sphere(3, bumpy);
    LmParam *param = NULL;
    unsigned char *bytes = NULL, *edited = NULL;
    size_t n = 0, nv, nt, np, body, alpha_at, beta_at, d_at, status_at;
    double envelope;
    int k;
    CHECK_OK(lm_param_build(control, detail, NULL, &param, NULL));
    CHECK_OK(lm_param_save(param, "range.lmp"));
    bytes = read_all("range.lmp", &n);
    CHECK(bytes != NULL && n > 64);
    if (bytes == NULL) goto done;
    memcpy(&nv, bytes + 16, 8);
    memcpy(&nt, bytes + 24, 8);
    memcpy(&np, bytes + 32, 8);
    memcpy(&envelope, bytes + 40, 8);
    alpha_at = 56 + 12 * nv + 12 * nt + 4 * np;
    beta_at = alpha_at + 8 * np;
    d_at = beta_at + 8 * np;
    status_at = d_at + 8 * np;
    body = n - 8;
    CHECK_EQ_U64(status_at + np + 8, n);
    CHECK_EQ_U64(bytes[status_at], 0); /* point 0 is mapped */
    edited = (unsigned char *)malloc(n);
    for (k = 0; k < 6 && edited != NULL; k++) {
        const size_t at[6] = {alpha_at, alpha_at, alpha_at, beta_at, d_at, d_at};
        const double value[6] = {2.0, -5.0, 1e300, -1e308, 10.0 * envelope, 1e300};
        LmParam *loaded = NULL;
        uint64_t h;
        memcpy(edited, bytes, n);
        memcpy(edited + at[k], &value[k], 8);
        h = fnv1a(edited, body);
        memcpy(edited + body, &h, 8);
        CHECK(write_all("range_bad.lmp", edited, n));
        CHECK_STATUS(lm_param_load("range_bad.lmp", &loaded), LM_STATUS_PARSE, "point 0");
        CHECK(loaded == NULL);
    }
    {
        /* Unedited: loads. */
        LmParam *loaded = NULL;
        CHECK_OK(lm_param_load("range.lmp", &loaded));
        lm_param_destroy(loaded);
    }
done:
    remove("range.lmp");
    remove("range_bad.lmp");
    free(bytes);
    free(edited);
    lm_param_destroy(param);
    lm_mesh_destroy(control);
    lm_mesh_destroy(detail);
}

/* Found by tests/c/statuses.c: lm_displacement_bake at LM_ATLAS_MAX_SIZE aborted ("memory
 * allocation of 4294967296 bytes failed") where its buffers did not fit; it is OUT_OF_MEMORY.
 * In a child limited to 1 GiB, with a thread count not used before (pools made before a fork
 * have no threads in the child). */
static void bake_at_max_size_is_out_of_memory_not_abort(void) {
    LmMesh *control = sphere(1, NULL), *detail = sphere(3, bumpy);
    LmParam *param = NULL;
    LmAtlas *atlas = NULL;
    LmAtlasOptions ao = lm_atlas_options_default();
    pid_t pid;
    int status = 0;
    if (slow_tool()) {
        printf("bake_at_max_size_is_out_of_memory_not_abort: skipped under valgrind/ASan\n");
        lm_mesh_destroy(control);
        lm_mesh_destroy(detail);
        return;
    }
    ao.width = 64;
    ao.height = 64;
    CHECK_OK(lm_param_build(control, detail, NULL, &param, NULL));
    CHECK_OK(lm_atlas_generate(control, &ao, &atlas, NULL));
    fflush(stdout);
    pid = fork();
    if (pid == 0) {
        struct rlimit lim;
        LmBakeOptions bo = lm_bake_options_default();
        static float one[1];
        static uint8_t mask[1];
        LmStatus s;
        alarm(60);
        lim.rlim_cur = lim.rlim_max = (rlim_t)1 << 30;
        if (setrlimit(RLIMIT_AS, &lim) != 0) _exit(100);
        bo.num_threads = 3;
        /* The capacity claims the full image: the call must fail before writing. */
        s = lm_displacement_bake(param, control, detail, atlas, LM_ATLAS_MAX_SIZE, LM_ATLAS_MAX_SIZE, &bo, one, mask,
                                 (size_t)LM_ATLAS_MAX_SIZE * LM_ATLAS_MAX_SIZE, NULL);
        if (s == LM_STATUS_OUT_OF_MEMORY && strstr(lm_last_error_message(), "32768 x 32768") != NULL) _exit(0);
        fprintf(stderr, "lm_displacement_bake: %s: %s\n", lm_status_name(s), lm_last_error_message());
        _exit(102);
    }
    CHECK(pid > 0);
    if (pid > 0) {
        CHECK(waitpid(pid, &status, 0) == pid);
        CHECK(WIFEXITED(status)); /* not SIGABRT */
        CHECK_EQ_I64(WIFEXITED(status) ? WEXITSTATUS(status) : -1, 0);
    }
    lm_atlas_destroy(atlas);
    lm_param_destroy(param);
    lm_mesh_destroy(control);
    lm_mesh_destroy(detail);
}

int main(void) {
    metro_max_samples_cancels_promptly_without_abort();
    atlas_huge_gutter_is_invalid_argument();
    simplify_non_manifold_is_not_manifold();
    export_gltf_nan_map_is_invalid_argument();
    skeleton_huge_quaternion_is_normalised();
    mesh_load_endless_file_is_out_of_memory();
    param_load_out_of_range_values_is_parse();
    bake_at_max_size_is_out_of_memory_not_abort();
    return test_summary();
}
