/*
 * C ABI tests of LmMesh (creation, queries, copies, files, topology, welding) and of the
 * status/version/error functions, through include/layermesh.h and the shared library.
 */
#include "common.h"

/* A regular octahedron: vertices on the axes, 8 outward-facing triangles. */
static const float OCTA_P[6 * 3] = {
    1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1,
};
static const uint32_t OCTA_T[8 * 3] = {
    0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4, 2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5,
};

static char tmp_path_buf[8][256];
static int tmp_path_count = 0;

/* "/tmp/lm_c_test_<pid>_<name>"; remembered so main can remove them. */
static const char *tmp_path(const char *name) {
    char *p = tmp_path_buf[tmp_path_count++ % 8];
    snprintf(p, 256, "/tmp/lm_c_test_%d_%s", (int)getpid(), name);
    return p;
}

static int write_text(const char *path, const char *text) {
    FILE *f = fopen(path, "wb");
    if (f == NULL) return 0;
    if (fputs(text, f) < 0) {
        fclose(f);
        return 0;
    }
    return fclose(f) == 0;
}

static LmMesh *octahedron(void) {
    LmMesh *m = NULL;
    if (lm_mesh_create(OCTA_P, 6, 0, OCTA_T, 8, &m) != LM_STATUS_OK) return NULL;
    return m;
}

/* 1 if two meshes have bit-identical positions and triangles. */
static int same_geometry(const LmMesh *a, const LmMesh *b) {
    size_t nv = lm_mesh_vertex_count(a), nt = lm_mesh_triangle_count(a);
    float *pa, *pb;
    uint32_t *ta, *tb;
    int same;
    if (nv != lm_mesh_vertex_count(b) || nt != lm_mesh_triangle_count(b) || nv == 0 || nt == 0) return 0;
    pa = (float *)malloc(nv * 3 * sizeof(float));
    pb = (float *)malloc(nv * 3 * sizeof(float));
    ta = (uint32_t *)malloc(nt * 3 * sizeof(uint32_t));
    tb = (uint32_t *)malloc(nt * 3 * sizeof(uint32_t));
    same = pa && pb && ta && tb && lm_mesh_copy_positions(a, pa, nv * 3) == LM_STATUS_OK &&
           lm_mesh_copy_positions(b, pb, nv * 3) == LM_STATUS_OK &&
           lm_mesh_copy_triangles(a, ta, nt * 3) == LM_STATUS_OK &&
           lm_mesh_copy_triangles(b, tb, nt * 3) == LM_STATUS_OK && memcmp(pa, pb, nv * 3 * sizeof(float)) == 0 &&
           memcmp(ta, tb, nt * 3 * sizeof(uint32_t)) == 0;
    free(pa);
    free(pb);
    free(ta);
    free(tb);
    return same;
}

static void test_versions_and_status_names(void) {
    char expected[64];
    const char *v = lm_version();
    CHECK_EQ_U64(lm_abi_version(), LM_ABI_VERSION);
    CHECK(v != NULL && strncmp(v, "layermesh ", 10) == 0);
    snprintf(expected, sizeof expected, "layermesh %d.%d.%d", LM_VERSION_MAJOR, LM_VERSION_MINOR, LM_VERSION_PATCH);
    CHECK_STREQ(v, expected);
    CHECK(lm_version() == v); /* static string */

    /* Status values are ABI: they never change. */
    CHECK_EQ_I64(LM_STATUS_OK, 0);
    CHECK_EQ_I64(LM_STATUS_NULL_ARGUMENT, 1);
    CHECK_EQ_I64(LM_STATUS_INVALID_ARGUMENT, 2);
    CHECK_EQ_I64(LM_STATUS_INVALID_MESH, 3);
    CHECK_EQ_I64(LM_STATUS_NOT_MANIFOLD, 4);
    CHECK_EQ_I64(LM_STATUS_BUFFER_TOO_SMALL, 5);
    CHECK_EQ_I64(LM_STATUS_CANCELLED, 6);
    CHECK_EQ_I64(LM_STATUS_NOT_CONVERGED, 7);
    CHECK_EQ_I64(LM_STATUS_UNSUPPORTED, 8);
    CHECK_EQ_I64(LM_STATUS_OUT_OF_MEMORY, 9);
    CHECK_EQ_I64(LM_STATUS_IO, 10);
    CHECK_EQ_I64(LM_STATUS_PARSE, 11);
    CHECK_EQ_I64(LM_STATUS_INTERNAL, 99);

    CHECK_STREQ(lm_status_name(LM_STATUS_OK), "LM_STATUS_OK");
    CHECK_STREQ(lm_status_name(LM_STATUS_NULL_ARGUMENT), "LM_STATUS_NULL_ARGUMENT");
    CHECK_STREQ(lm_status_name(LM_STATUS_INVALID_ARGUMENT), "LM_STATUS_INVALID_ARGUMENT");
    CHECK_STREQ(lm_status_name(LM_STATUS_INVALID_MESH), "LM_STATUS_INVALID_MESH");
    CHECK_STREQ(lm_status_name(LM_STATUS_NOT_MANIFOLD), "LM_STATUS_NOT_MANIFOLD");
    CHECK_STREQ(lm_status_name(LM_STATUS_BUFFER_TOO_SMALL), "LM_STATUS_BUFFER_TOO_SMALL");
    CHECK_STREQ(lm_status_name(LM_STATUS_CANCELLED), "LM_STATUS_CANCELLED");
    CHECK_STREQ(lm_status_name(LM_STATUS_NOT_CONVERGED), "LM_STATUS_NOT_CONVERGED");
    CHECK_STREQ(lm_status_name(LM_STATUS_UNSUPPORTED), "LM_STATUS_UNSUPPORTED");
    CHECK_STREQ(lm_status_name(LM_STATUS_OUT_OF_MEMORY), "LM_STATUS_OUT_OF_MEMORY");
    CHECK_STREQ(lm_status_name(LM_STATUS_IO), "LM_STATUS_IO");
    CHECK_STREQ(lm_status_name(LM_STATUS_PARSE), "LM_STATUS_PARSE");
    CHECK_STREQ(lm_status_name(LM_STATUS_INTERNAL), "LM_STATUS_INTERNAL");
    CHECK_STREQ(lm_status_name(LM_STATUS_INVALID_ATLAS), "LM_STATUS_INVALID_ATLAS");
    CHECK_STREQ(lm_status_name(13), "LM_STATUS_UNKNOWN");
    CHECK_STREQ(lm_status_name(98), "LM_STATUS_UNKNOWN");
    CHECK_STREQ(lm_status_name(100), "LM_STATUS_UNKNOWN");
    CHECK_STREQ(lm_status_name(-1), "LM_STATUS_UNKNOWN");
    CHECK_STREQ(lm_status_name(INT32_MIN), "LM_STATUS_UNKNOWN");
    CHECK_STREQ(lm_status_name(INT32_MAX), "LM_STATUS_UNKNOWN");
}

static void test_last_error_message(void) {
    LmMesh *m = LM_SENTINEL_MESH;
    float buf[18];
    LmMesh *octa = octahedron();
    const char *msg;
    CHECK(octa != NULL);
    msg = lm_last_error_message();
    CHECK(msg != NULL && msg[0] == '\0'); /* after the successful create */

    CHECK_STATUS(lm_mesh_create(NULL, 6, 0, OCTA_T, 8, &m), LM_STATUS_NULL_ARGUMENT, "lm_mesh_create: positions");
    msg = lm_last_error_message();
    CHECK(msg != NULL && strncmp(msg, "lm_mesh_create: ", 16) == 0);
    CHECK(lm_last_error_message() == msg); /* stable until the next lm_* call */
    /* A success clears it. */
    CHECK_OK(lm_mesh_copy_positions(octa, buf, 18));
    msg = lm_last_error_message();
    CHECK(msg != NULL && msg[0] == '\0');
    /* A failure in another function replaces it. */
    CHECK_STATUS(lm_mesh_copy_positions(octa, buf, 17), LM_STATUS_BUFFER_TOO_SMALL, "lm_mesh_copy_positions: ");
    CHECK_STATUS(lm_mesh_copy_positions(NULL, buf, 18), LM_STATUS_NULL_ARGUMENT, "lm_mesh_copy_positions: mesh");
    /* Misaligned output buffers are refused, nothing written (never written through here). */
    {
        char raw[4 * 25];
        memset(raw, 0xCD, sizeof raw);
        CHECK_STATUS(lm_mesh_copy_positions(octa, (float *)(void *)(raw + 1), 18), LM_STATUS_INVALID_ARGUMENT,
                     "lm_mesh_copy_positions: out is not 4-byte aligned");
        CHECK_STATUS(lm_mesh_copy_triangles(octa, (uint32_t *)(void *)(raw + 2), 24), LM_STATUS_INVALID_ARGUMENT,
                     "out is not 4-byte aligned");
        CHECK_STATUS(lm_mesh_copy_vertex_normals(octa, (float *)(void *)(raw + 3), 18),
                     LM_STATUS_INVALID_ARGUMENT, "out is not 4-byte aligned");
        for (size_t i = 0; i < sizeof raw; i++)
            CHECK((unsigned char)raw[i] == 0xCD);
    }
    CHECK(m == LM_SENTINEL_MESH);
    lm_mesh_destroy(octa);
}

static void test_create_success_and_counts(void) {
    LmMesh *m = NULL;
    float p[18];
    uint32_t t[24];
    CHECK_OK(lm_mesh_create(OCTA_P, 6, 0, OCTA_T, 8, &m));
    CHECK(m != NULL && m != LM_SENTINEL_MESH);
    CHECK_EQ_U64(lm_mesh_vertex_count(m), 6);
    CHECK_EQ_U64(lm_mesh_triangle_count(m), 8);
    CHECK_EQ_U64(lm_mesh_has_uvs(m), 0);
    CHECK_EQ_U64(lm_mesh_has_normals(m), 0);
    CHECK_OK(lm_mesh_copy_positions(m, p, 18));
    CHECK(memcmp(p, OCTA_P, sizeof p) == 0);
    CHECK_OK(lm_mesh_copy_triangles(m, t, 24));
    CHECK(memcmp(t, OCTA_T, sizeof t) == 0);
    lm_mesh_destroy(m);

    /* NULL handles. */
    lm_mesh_destroy(NULL);
    CHECK_EQ_U64(lm_mesh_vertex_count(NULL), 0);
    CHECK_EQ_U64(lm_mesh_triangle_count(NULL), 0);
    CHECK_EQ_U64(lm_mesh_has_uvs(NULL), 0);
    CHECK_EQ_U64(lm_mesh_has_normals(NULL), 0);

    /* Inputs are copied: the caller may change or free them right away. */
    {
        float *pp = (float *)malloc(sizeof OCTA_P);
        uint32_t *tt = (uint32_t *)malloc(sizeof OCTA_T);
        float back[18];
        memcpy(pp, OCTA_P, sizeof OCTA_P);
        memcpy(tt, OCTA_T, sizeof OCTA_T);
        m = NULL;
        CHECK_OK(lm_mesh_create(pp, 6, 0, tt, 8, &m));
        memset(pp, 0xFF, sizeof OCTA_P);
        free(pp);
        free(tt);
        CHECK_OK(lm_mesh_copy_positions(m, back, 18));
        CHECK(memcmp(back, OCTA_P, sizeof back) == 0);
        lm_mesh_destroy(m);
    }
}

static void test_create_null_arguments(void) {
    LmMesh *m = LM_SENTINEL_MESH;
    CHECK_STATUS(lm_mesh_create(NULL, 6, 0, OCTA_T, 8, &m), LM_STATUS_NULL_ARGUMENT, "lm_mesh_create: positions is NULL");
    CHECK(m == LM_SENTINEL_MESH);
    CHECK_STATUS(lm_mesh_create(OCTA_P, 6, 0, NULL, 8, &m), LM_STATUS_NULL_ARGUMENT, "lm_mesh_create: triangles is NULL");
    CHECK(m == LM_SENTINEL_MESH);
    CHECK_STATUS(lm_mesh_create(OCTA_P, 6, 0, OCTA_T, 8, NULL), LM_STATUS_NULL_ARGUMENT, "lm_mesh_create: out_mesh is NULL");
    /* NULL data with a zero count is not a NULL error: it is an empty mesh. */
    CHECK_STATUS(lm_mesh_create(NULL, 0, 0, NULL, 0, &m), LM_STATUS_INVALID_MESH, "empty");
    CHECK(m == LM_SENTINEL_MESH);
}

static void test_create_non_finite(void) {
    static const struct {
        int vertex, axis;
        const char *expect;
    } cases[] = {
        {0, 0, "positions[0].x"}, {3, 0, "positions[3].x"}, {4, 1, "positions[4].y"},
        {5, 2, "positions[5].z"}, {1, 1, "positions[1].y"}, {2, 2, "positions[2].z"},
    };
    size_t i;
    for (i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        float p[18];
        LmMesh *m = LM_SENTINEL_MESH;
        /* NaN for the first four cases, then +Inf and -Inf. */
        float bad = i < 4 ? (float)NAN : (i == 4 ? (float)INFINITY : -(float)INFINITY);
        memcpy(p, OCTA_P, sizeof p);
        p[3 * cases[i].vertex + cases[i].axis] = bad;
        CHECK_STATUS(lm_mesh_create(p, 6, 0, OCTA_T, 8, &m), LM_STATUS_INVALID_ARGUMENT, cases[i].expect);
        CHECK(strstr(lm_last_error_message(), "not finite") != NULL);
        CHECK(m == LM_SENTINEL_MESH);
    }
    /* Only the first bad coordinate is named. */
    {
        float p[18];
        LmMesh *m = LM_SENTINEL_MESH;
        memcpy(p, OCTA_P, sizeof p);
        p[3 * 2 + 1] = (float)INFINITY;
        p[3 * 4 + 0] = (float)NAN;
        CHECK_STATUS(lm_mesh_create(p, 6, 0, OCTA_T, 8, &m), LM_STATUS_INVALID_ARGUMENT,
                     "lm_mesh_create: positions[2].y is not finite");
        CHECK(m == LM_SENTINEL_MESH);
    }
}

static void test_create_strides(void) {
    LmMesh *packed = NULL, *explicit12 = NULL, *strided = NULL, *m = LM_SENTINEL_MESH;
    float rec16[6 * 4], rec24[6 * 6];
    size_t i;
    for (i = 0; i < 6; i++) {
        memcpy(&rec16[4 * i], &OCTA_P[3 * i], 3 * sizeof(float));
        rec16[4 * i + 3] = (float)NAN; /* padding is never read */
        memcpy(&rec24[6 * i], &OCTA_P[3 * i], 3 * sizeof(float));
        rec24[6 * i + 3] = (float)INFINITY;
        rec24[6 * i + 4] = -1.0f;
        rec24[6 * i + 5] = (float)NAN;
    }
    CHECK_OK(lm_mesh_create(OCTA_P, 6, 0, OCTA_T, 8, &packed));
    CHECK_OK(lm_mesh_create(OCTA_P, 6, 12, OCTA_T, 8, &explicit12));
    CHECK_OK(lm_mesh_create(rec16, 6, 16, OCTA_T, 8, &strided));
    CHECK(same_geometry(packed, explicit12));
    CHECK(same_geometry(packed, strided));
    lm_mesh_destroy(strided);
    strided = NULL;
    CHECK_OK(lm_mesh_create(rec24, 6, 24, OCTA_T, 8, &strided));
    CHECK(same_geometry(packed, strided));
    lm_mesh_destroy(strided);
    lm_mesh_destroy(explicit12);
    lm_mesh_destroy(packed);

    /* Bad strides: not a multiple of 4, or smaller than a float3. */
    CHECK_STATUS(lm_mesh_create(rec16, 6, 13, OCTA_T, 8, &m), LM_STATUS_INVALID_ARGUMENT, "positions stride_bytes 13");
    CHECK_STATUS(lm_mesh_create(rec16, 6, 8, OCTA_T, 8, &m), LM_STATUS_INVALID_ARGUMENT, "positions stride_bytes 8");
    CHECK_STATUS(lm_mesh_create(rec16, 6, 4, OCTA_T, 8, &m), LM_STATUS_INVALID_ARGUMENT, "stride");
    CHECK_STATUS(lm_mesh_create(rec16, 6, 14, OCTA_T, 8, &m), LM_STATUS_INVALID_ARGUMENT, "stride");
    CHECK(m == LM_SENTINEL_MESH);

    /* Misaligned positions (the library must not read through them). */
    {
        static float storage[20];
        const float *mis = (const float *)(const void *)((const char *)storage + 1);
        CHECK_STATUS(lm_mesh_create(mis, 6, 0, OCTA_T, 8, &m), LM_STATUS_INVALID_ARGUMENT, "aligned");
        CHECK(m == LM_SENTINEL_MESH);
    }
    /* Count overflow: rejected before anything is read. */
    if ((uint64_t)SIZE_MAX > (uint64_t)UINT32_MAX) {
        size_t too_many = (size_t)UINT32_MAX + 1u;
        CHECK_STATUS(lm_mesh_create(OCTA_P, too_many, 0, OCTA_T, 8, &m), LM_STATUS_INVALID_ARGUMENT, "positions count");
        CHECK_STATUS(lm_mesh_create(OCTA_P, 6, 0, OCTA_T, too_many, &m), LM_STATUS_INVALID_ARGUMENT, "triangles count");
        CHECK_STATUS(lm_mesh_create(OCTA_P, (size_t)1 << 31, (size_t)1 << 40, OCTA_T, 8, &m),
                     LM_STATUS_INVALID_ARGUMENT, "overflow");
        CHECK(m == LM_SENTINEL_MESH);
    }
}

static void test_create_invalid_mesh(void) {
    LmMesh *m = LM_SENTINEL_MESH;
    uint32_t t[24];

    memcpy(t, OCTA_T, sizeof t);
    t[3 * 2 + 1] = 6; /* triangles[2] corner 1 -> vertex 6 of 6 */
    CHECK_STATUS(lm_mesh_create(OCTA_P, 6, 0, t, 8, &m), LM_STATUS_INVALID_MESH,
                 "triangles[2] corner 1 references vertex 6, vertex_count is 6");
    memcpy(t, OCTA_T, sizeof t);
    t[3 * 7 + 2] = 0xFFFFFFFFu;
    CHECK_STATUS(lm_mesh_create(OCTA_P, 6, 0, t, 8, &m), LM_STATUS_INVALID_MESH, "triangles[7]");
    memcpy(t, OCTA_T, sizeof t);
    t[3 * 5 + 0] = t[3 * 5 + 1];
    CHECK_STATUS(lm_mesh_create(OCTA_P, 6, 0, t, 8, &m), LM_STATUS_INVALID_MESH, "triangles[5]");
    memcpy(t, OCTA_T, sizeof t);
    t[3 * 4 + 2] = t[3 * 4 + 1];
    CHECK_STATUS(lm_mesh_create(OCTA_P, 6, 0, t, 8, &m), LM_STATUS_INVALID_MESH, "triangles[4] uses vertex");
    /* Empty: no triangles (NULL allowed with count 0, and a non-NULL pointer too), no vertices. */
    CHECK_STATUS(lm_mesh_create(OCTA_P, 6, 0, NULL, 0, &m), LM_STATUS_INVALID_MESH, "empty");
    CHECK_STATUS(lm_mesh_create(OCTA_P, 6, 0, OCTA_T, 0, &m), LM_STATUS_INVALID_MESH, "empty");
    CHECK_STATUS(lm_mesh_create(NULL, 0, 0, OCTA_T, 8, &m), LM_STATUS_INVALID_MESH, "lm_mesh_create: ");
    CHECK(m == LM_SENTINEL_MESH);
    /* Unreferenced vertices and zero-area triangles are accepted. */
    {
        float p[21];
        static const uint32_t flat[3] = {0, 1, 6};
        memcpy(p, OCTA_P, sizeof OCTA_P);
        p[18] = 2.0f; p[19] = 0.0f; p[20] = 0.0f; /* on the line through vertices 0 and 1 */
        m = NULL;
        CHECK_OK(lm_mesh_create(p, 7, 0, flat, 1, &m));
        CHECK_EQ_U64(lm_mesh_vertex_count(m), 7);
        lm_mesh_destroy(m);
    }
}

static void test_copies(void) {
    LmMesh *m = octahedron();
    union {
        float f[64];
        uint32_t u[64];
        unsigned char b[256];
    } buf, refbuf;
    unsigned char *fill = buf.b, *ref = refbuf.b;
    float *f = buf.f;
    uint32_t *u = buf.u;
    const size_t fill_size = sizeof buf;
    CHECK(m != NULL);

    /* Too small: BUFFER_TOO_SMALL and nothing written. */
    memset(fill, 0xCD, fill_size);
    memcpy(ref, fill, fill_size);
    CHECK_STATUS(lm_mesh_copy_positions(m, f, 17), LM_STATUS_BUFFER_TOO_SMALL, "lm_mesh_copy_positions: out capacity is 17");
    CHECK(memcmp(fill, ref, fill_size) == 0);
    CHECK_STATUS(lm_mesh_copy_positions(m, f, 0), LM_STATUS_BUFFER_TOO_SMALL, "18");
    CHECK(memcmp(fill, ref, fill_size) == 0);
    CHECK_STATUS(lm_mesh_copy_triangles(m, u, 23), LM_STATUS_BUFFER_TOO_SMALL, "lm_mesh_copy_triangles: out capacity is 23");
    CHECK(memcmp(fill, ref, fill_size) == 0);
    CHECK_STATUS(lm_mesh_copy_vertex_normals(m, f, 17), LM_STATUS_BUFFER_TOO_SMALL, "lm_mesh_copy_vertex_normals: ");
    CHECK(memcmp(fill, ref, fill_size) == 0);

    /* NULL mesh / out. */
    CHECK_STATUS(lm_mesh_copy_positions(NULL, f, 18), LM_STATUS_NULL_ARGUMENT, "lm_mesh_copy_positions: mesh is NULL");
    CHECK_STATUS(lm_mesh_copy_positions(m, NULL, 18), LM_STATUS_NULL_ARGUMENT, "lm_mesh_copy_positions: out is NULL");
    CHECK_STATUS(lm_mesh_copy_triangles(NULL, u, 24), LM_STATUS_NULL_ARGUMENT, "lm_mesh_copy_triangles: mesh is NULL");
    CHECK_STATUS(lm_mesh_copy_triangles(m, NULL, 24), LM_STATUS_NULL_ARGUMENT, "lm_mesh_copy_triangles: out is NULL");
    CHECK_STATUS(lm_mesh_copy_vertex_normals(NULL, f, 18), LM_STATUS_NULL_ARGUMENT, "lm_mesh_copy_vertex_normals: mesh");
    CHECK_STATUS(lm_mesh_copy_vertex_normals(m, NULL, 18), LM_STATUS_NULL_ARGUMENT, "lm_mesh_copy_vertex_normals: out");
    CHECK_STATUS(lm_mesh_copy_uvs(NULL, f, 12), LM_STATUS_NULL_ARGUMENT, "lm_mesh_copy_uvs: mesh is NULL");
    CHECK_STATUS(lm_mesh_copy_normals(NULL, f, 18), LM_STATUS_NULL_ARGUMENT, "lm_mesh_copy_normals: mesh is NULL");
    CHECK(memcmp(fill, ref, fill_size) == 0);

    /* No attributes. */
    CHECK_STATUS(lm_mesh_copy_uvs(m, f, 12), LM_STATUS_INVALID_ARGUMENT, "lm_mesh_copy_uvs: mesh has no UVs");
    CHECK_STATUS(lm_mesh_copy_normals(m, f, 18), LM_STATUS_INVALID_ARGUMENT, "lm_mesh_copy_normals: mesh has no stored normals");
    CHECK(memcmp(fill, ref, fill_size) == 0);

    /* A larger buffer: exactly the needed prefix is written, the rest untouched. */
    CHECK_OK(lm_mesh_copy_positions(m, f, 20));
    CHECK(memcmp(f, OCTA_P, sizeof OCTA_P) == 0);
    CHECK(memcmp(fill + sizeof OCTA_P, ref + sizeof OCTA_P, fill_size - sizeof OCTA_P) == 0);
    memset(fill, 0xCD, fill_size);
    CHECK_OK(lm_mesh_copy_triangles(m, u, 64));
    CHECK(memcmp(u, OCTA_T, sizeof OCTA_T) == 0);
    CHECK(memcmp(fill + sizeof OCTA_T, ref + sizeof OCTA_T, fill_size - sizeof OCTA_T) == 0);

    /* Vertex normals of the octahedron: unit vectors along the axes. */
    memset(fill, 0xCD, fill_size);
    CHECK_OK(lm_mesh_copy_vertex_normals(m, f, 18));
    {
        int v, c;
        for (v = 0; v < 6; v++) {
            for (c = 0; c < 3; c++) CHECK_NEAR(f[3 * v + c], OCTA_P[3 * v + c], 1e-6);
        }
        CHECK_NEAR(f[0], 1.0, 1e-6); /* vertex (1,0,0) has normal (1,0,0) */
        CHECK_NEAR(f[1], 0.0, 1e-6);
        CHECK_NEAR(f[2], 0.0, 1e-6);
    }
    CHECK(memcmp(fill + 18 * 4, ref + 18 * 4, fill_size - 18 * 4) == 0);
    lm_mesh_destroy(m);

    /* An unreferenced vertex has the (0,0,0) normal. */
    {
        float p[21];
        m = NULL;
        memcpy(p, OCTA_P, sizeof OCTA_P);
        p[18] = 5.0f; p[19] = 5.0f; p[20] = 5.0f;
        CHECK_OK(lm_mesh_create(p, 7, 0, OCTA_T, 8, &m));
        CHECK_STATUS(lm_mesh_copy_vertex_normals(m, f, 18), LM_STATUS_BUFFER_TOO_SMALL, "21");
        CHECK_OK(lm_mesh_copy_vertex_normals(m, f, 21));
        CHECK(f[18] == 0.0f && f[19] == 0.0f && f[20] == 0.0f);
        CHECK_NEAR(f[3 * 4 + 2], 1.0, 1e-6); /* vertex (0,0,1) */
        CHECK_NEAR(f[3 * 3 + 1], -1.0, 1e-6); /* vertex (0,-1,0) */
        lm_mesh_destroy(m);
    }
}

static void test_attributes(void) {
    static const float uv[6 * 2] = {0.0f, 0.0f, 0.25f, 0.0f, 0.5f, 0.125f, 0.75f, 1.0f, 1.0f, 0.5f, 0.1f, 0.3f};
    /* Stored as given: deliberately not unit length. */
    static const float nrm[6 * 3] = {2, 0, 0, -2, 0, 0, 0, 3, 0, 0, -3, 0, 0, 0, 0.5f, 0, 0, -0.5f};
    float uv16[6 * 4], inter[6 * 6], buf[64], ref[64];
    LmMesh *m = NULL, *m2 = NULL, *bad = LM_SENTINEL_MESH;
    size_t i;
    for (i = 0; i < 6; i++) {
        uv16[4 * i + 0] = uv[2 * i];
        uv16[4 * i + 1] = uv[2 * i + 1];
        uv16[4 * i + 2] = (float)NAN;
        uv16[4 * i + 3] = (float)NAN;
        memcpy(&inter[6 * i], &OCTA_P[3 * i], 12); /* interleaved position + normal records */
        memcpy(&inter[6 * i + 3], &nrm[3 * i], 12);
    }

    CHECK_OK(lm_mesh_create_with_attributes(OCTA_P, 6, 0, uv, 0, nrm, 0, OCTA_T, 8, &m));
    CHECK_EQ_U64(lm_mesh_vertex_count(m), 6);
    CHECK_EQ_U64(lm_mesh_triangle_count(m), 8);
    CHECK_EQ_U64(lm_mesh_has_uvs(m), 1);
    CHECK_EQ_U64(lm_mesh_has_normals(m), 1);
    memset(buf, 0xCD, sizeof buf);
    memcpy(ref, buf, sizeof buf);
    CHECK_STATUS(lm_mesh_copy_uvs(m, buf, 11), LM_STATUS_BUFFER_TOO_SMALL, "lm_mesh_copy_uvs: out capacity is 11");
    CHECK(memcmp(buf, ref, sizeof buf) == 0);
    CHECK_STATUS(lm_mesh_copy_uvs(m, NULL, 12), LM_STATUS_NULL_ARGUMENT, "lm_mesh_copy_uvs: out is NULL");
    CHECK_STATUS(lm_mesh_copy_normals(m, buf, 17), LM_STATUS_BUFFER_TOO_SMALL, "lm_mesh_copy_normals: out capacity is 17");
    CHECK_STATUS(lm_mesh_copy_normals(m, NULL, 18), LM_STATUS_NULL_ARGUMENT, "lm_mesh_copy_normals: out is NULL");
    CHECK(memcmp(buf, ref, sizeof buf) == 0);
    CHECK_OK(lm_mesh_copy_uvs(m, buf, 12));
    CHECK(memcmp(buf, uv, sizeof uv) == 0);
    CHECK(memcmp(buf + 12, ref + 12, sizeof buf - sizeof uv) == 0);
    CHECK_OK(lm_mesh_copy_normals(m, buf, 18));
    CHECK(memcmp(buf, nrm, sizeof nrm) == 0);
    /* Computed vertex normals are independent of the stored ones. */
    CHECK_OK(lm_mesh_copy_vertex_normals(m, buf, 18));
    CHECK_NEAR(buf[3 * 2 + 1], 1.0, 1e-6);

    /* Strided UVs (padding NaN never read) and interleaved position/normal records. */
    CHECK_OK(lm_mesh_create_with_attributes(inter, 6, 24, uv16, 16, inter + 3, 24, OCTA_T, 8, &m2));
    CHECK(same_geometry(m, m2));
    CHECK_OK(lm_mesh_copy_uvs(m2, buf, 12));
    CHECK(memcmp(buf, uv, sizeof uv) == 0);
    CHECK_OK(lm_mesh_copy_normals(m2, buf, 18));
    CHECK(memcmp(buf, nrm, sizeof nrm) == 0);
    lm_mesh_destroy(m2);

    /* One attribute only. */
    m2 = NULL;
    CHECK_OK(lm_mesh_create_with_attributes(OCTA_P, 6, 0, NULL, 0, nrm, 0, OCTA_T, 8, &m2));
    CHECK_EQ_U64(lm_mesh_has_uvs(m2), 0);
    CHECK_EQ_U64(lm_mesh_has_normals(m2), 1);
    CHECK_STATUS(lm_mesh_copy_uvs(m2, buf, 12), LM_STATUS_INVALID_ARGUMENT, "no UVs");
    lm_mesh_destroy(m2);
    m2 = NULL;
    CHECK_OK(lm_mesh_create_with_attributes(OCTA_P, 6, 0, uv, 0, NULL, 0, OCTA_T, 8, &m2));
    CHECK_EQ_U64(lm_mesh_has_uvs(m2), 1);
    CHECK_EQ_U64(lm_mesh_has_normals(m2), 0);
    CHECK_STATUS(lm_mesh_copy_normals(m2, buf, 18), LM_STATUS_INVALID_ARGUMENT, "no stored normals");
    lm_mesh_destroy(m2);
    m2 = NULL;
    CHECK_OK(lm_mesh_create_with_attributes(OCTA_P, 6, 0, NULL, 0, NULL, 0, OCTA_T, 8, &m2));
    CHECK_EQ_U64(lm_mesh_has_uvs(m2) + lm_mesh_has_normals(m2), 0);
    lm_mesh_destroy(m2);

    /* Errors. */
    CHECK_STATUS(lm_mesh_create_with_attributes(NULL, 6, 0, uv, 0, nrm, 0, OCTA_T, 8, &bad), LM_STATUS_NULL_ARGUMENT,
                 "lm_mesh_create_with_attributes: positions is NULL");
    CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 0, uv, 0, nrm, 0, NULL, 8, &bad), LM_STATUS_NULL_ARGUMENT,
                 "lm_mesh_create_with_attributes: triangles is NULL");
    CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 0, uv, 0, nrm, 0, OCTA_T, 8, NULL), LM_STATUS_NULL_ARGUMENT,
                 "lm_mesh_create_with_attributes: out_mesh is NULL");
    CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 13, uv, 0, nrm, 0, OCTA_T, 8, &bad),
                 LM_STATUS_INVALID_ARGUMENT, "positions stride_bytes 13");
    CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 0, uv16, 4, nrm, 0, OCTA_T, 8, &bad),
                 LM_STATUS_INVALID_ARGUMENT, "uvs stride_bytes 4");
    CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 0, uv16, 10, nrm, 0, OCTA_T, 8, &bad),
                 LM_STATUS_INVALID_ARGUMENT, "uvs stride_bytes 10");
    CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 0, uv, 0, nrm, 8, OCTA_T, 8, &bad),
                 LM_STATUS_INVALID_ARGUMENT, "normals stride_bytes 8");
    {
        float u2[12], n2[18], p2[18];
        uint32_t t2[24];
        memcpy(u2, uv, sizeof u2);
        u2[2 * 1 + 1] = (float)NAN;
        CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 0, u2, 0, nrm, 0, OCTA_T, 8, &bad),
                     LM_STATUS_INVALID_ARGUMENT, "uvs[1].v");
        memcpy(u2, uv, sizeof u2);
        u2[2 * 4] = -(float)INFINITY;
        CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 0, u2, 0, nrm, 0, OCTA_T, 8, &bad),
                     LM_STATUS_INVALID_ARGUMENT, "uvs[4].u");
        memcpy(n2, nrm, sizeof n2);
        n2[3 * 2 + 2] = (float)INFINITY;
        CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 0, uv, 0, n2, 0, OCTA_T, 8, &bad),
                     LM_STATUS_INVALID_ARGUMENT, "normals[2].z");
        memcpy(p2, OCTA_P, sizeof p2);
        p2[3 * 5 + 0] = (float)NAN;
        CHECK_STATUS(lm_mesh_create_with_attributes(p2, 6, 0, uv, 0, nrm, 0, OCTA_T, 8, &bad),
                     LM_STATUS_INVALID_ARGUMENT, "positions[5].x");
        memcpy(t2, OCTA_T, sizeof t2);
        t2[3 * 6 + 2] = 9;
        CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 0, uv, 0, nrm, 0, t2, 8, &bad), LM_STATUS_INVALID_MESH,
                     "triangles[6] corner 2 references vertex 9");
        t2[3 * 6 + 2] = t2[3 * 6 + 0];
        CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 0, uv, 0, nrm, 0, t2, 8, &bad), LM_STATUS_INVALID_MESH,
                     "triangles[6]");
        CHECK_STATUS(lm_mesh_create_with_attributes(OCTA_P, 6, 0, uv, 0, nrm, 0, OCTA_T, 0, &bad),
                     LM_STATUS_INVALID_MESH, "empty");
    }
    CHECK(bad == LM_SENTINEL_MESH);
    lm_mesh_destroy(m);
}

static void test_topology(void) {
    LmMesh *closed = octahedron(), *open = NULL;
    LmTopologyReport r, before;
    CHECK(closed != NULL);
    FILL_REPORT(r);
    CHECK_OK(lm_mesh_topology(closed, &r));
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.vertices, 6);
    CHECK_EQ_U64(r.triangles, 8);
    CHECK_EQ_U64(r.unreferenced_vertices, 0);
    CHECK_EQ_U64(r.edges, 12);
    CHECK_EQ_U64(r.boundary_edges, 0);
    CHECK_EQ_U64(r.boundary_loops, 0);
    CHECK_EQ_U64(r.non_manifold_edges, 0);
    CHECK_EQ_U64(r.non_manifold_vertices, 0);
    CHECK_EQ_U64(r.inconsistent_edges, 0);
    CHECK_EQ_U64(r.zero_area_triangles, 0);
    CHECK_EQ_U64(r.duplicate_triangles, 0);
    CHECK_EQ_U64(r.components, 1);
    CHECK_EQ_U64(r.closed_components, 1);
    CHECK_EQ_I64(r.euler_characteristic, 2);
    CHECK_EQ_I64(r.genus, 0);
    CHECK_EQ_U64(r.orientable, 1);
    CHECK_EQ_U64(r.consistently_oriented, 1);
    CHECK(r.bbox_min[0] == -1.0 && r.bbox_min[1] == -1.0 && r.bbox_min[2] == -1.0);
    CHECK(r.bbox_max[0] == 1.0 && r.bbox_max[1] == 1.0 && r.bbox_max[2] == 1.0);
    CHECK_NEAR(r.diagonal, 2.0 * sqrt(3.0), 1e-12);
    CHECK_NEAR(r.area, 4.0 * sqrt(3.0), 1e-12);

    /* One face removed: a single hole with 3 boundary edges. */
    CHECK_OK(lm_mesh_create(OCTA_P, 6, 0, OCTA_T, 7, &open));
    FILL_REPORT(r);
    CHECK_OK(lm_mesh_topology(open, &r));
    CHECK_EQ_U64(r.triangles, 7);
    CHECK_EQ_U64(r.edges, 12);
    CHECK_EQ_U64(r.boundary_edges, 3);
    CHECK_EQ_U64(r.boundary_loops, 1);
    CHECK_EQ_U64(r.components, 1);
    CHECK_EQ_U64(r.closed_components, 0);
    CHECK_EQ_I64(r.euler_characteristic, 1);
    CHECK_EQ_I64(r.genus, 0);
    CHECK_EQ_U64(r.orientable, 1);
    CHECK_EQ_U64(r.consistently_oriented, 1);
    CHECK_NEAR(r.area, 3.5 * sqrt(3.0), 1e-12);

    /* One face flipped: still orientable, not consistently oriented. */
    {
        uint32_t t[24];
        LmMesh *flipped = NULL;
        memcpy(t, OCTA_T, sizeof t);
        t[1] = OCTA_T[2];
        t[2] = OCTA_T[1];
        CHECK_OK(lm_mesh_create(OCTA_P, 6, 0, t, 8, &flipped));
        FILL_REPORT(r);
        CHECK_OK(lm_mesh_topology(flipped, &r));
        CHECK_EQ_U64(r.inconsistent_edges, 3);
        CHECK_EQ_U64(r.consistently_oriented, 0);
        CHECK_EQ_U64(r.orientable, 1);
        CHECK_EQ_U64(r.boundary_edges, 0);
        lm_mesh_destroy(flipped);
    }
    /* A duplicated face and an unreferenced vertex. */
    {
        uint32_t t[27];
        float p[21];
        LmMesh *dup = NULL;
        memcpy(t, OCTA_T, sizeof OCTA_T);
        memcpy(t + 24, OCTA_T, 3 * sizeof(uint32_t));
        memcpy(p, OCTA_P, sizeof OCTA_P);
        p[18] = 0.5f; p[19] = 0.5f; p[20] = 0.5f;
        CHECK_OK(lm_mesh_create(p, 7, 0, t, 9, &dup));
        FILL_REPORT(r);
        CHECK_OK(lm_mesh_topology(dup, &r));
        CHECK_EQ_U64(r.vertices, 7);
        CHECK_EQ_U64(r.unreferenced_vertices, 1);
        CHECK_EQ_U64(r.duplicate_triangles, 1);
        CHECK_EQ_U64(r.non_manifold_edges, 3);
        CHECK_EQ_I64(r.genus, -1);
        lm_mesh_destroy(dup);
    }

    /* Errors leave the report untouched. */
    FILL_REPORT(r);
    memcpy(&before, &r, sizeof r);
    CHECK_STATUS(lm_mesh_topology(NULL, &r), LM_STATUS_NULL_ARGUMENT, "lm_mesh_topology: mesh is NULL");
    CHECK(REPORT_UNTOUCHED(r));
    CHECK_STATUS(lm_mesh_topology(closed, NULL), LM_STATUS_NULL_ARGUMENT, "lm_mesh_topology: out_report is NULL");
    r.size = 0;
    CHECK_STATUS(lm_mesh_topology(closed, &r), LM_STATUS_INVALID_ARGUMENT, "lm_mesh_topology: out_report->size is 0");
    CHECK(r.size == 0 && all_bytes((const unsigned char *)&r + 4, sizeof r - 4, 0xAB));
    r.size = 6;
    CHECK_STATUS(lm_mesh_topology(closed, &r), LM_STATUS_INVALID_ARGUMENT, "out_report->size");
    CHECK(r.size == 6 && all_bytes((const unsigned char *)&r + 4, sizeof r - 4, 0xAB));
    /* An older, smaller report: only its `size` bytes are written. */
    r.size = 24; /* size, reserved0, vertices, triangles */
    CHECK_OK(lm_mesh_topology(closed, &r));
    CHECK_EQ_U64(r.size, 24);
    CHECK_EQ_U64(r.vertices, 6);
    CHECK_EQ_U64(r.triangles, 8);
    CHECK(all_bytes((const unsigned char *)&r + 24, sizeof r - 24, 0xAB));
    (void)before;
    lm_mesh_destroy(open);
    lm_mesh_destroy(closed);
}

static void test_weld(void) {
    /* A unit square stored as two triangles split along the diagonal (as at a UV seam). */
    static const float P[6 * 3] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 0, 0, 1, 1, 0, 0, 1, 0};
    static const float UV[6 * 2] = {0, 0, 1, 0, 1, 1, 0.5f, 0.5f, 0.75f, 0.75f, 0, 1};
    static const uint32_t T[2 * 3] = {0, 1, 2, 3, 4, 5};
    static const uint32_t REMAP[6] = {0, 1, 2, 0, 2, 3};
    static const uint32_t WT[2 * 3] = {0, 1, 2, 0, 2, 3};
    static const float WP[4 * 3] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    static const float WUV[4 * 2] = {0, 0, 1, 0, 1, 1, 0, 1};
    LmMesh *seam = NULL, *welded = NULL, *out = LM_SENTINEL_MESH;
    uint32_t remap[8], remap_ref[8], t[6];
    float p[12], uv[8];
    LmWeldReport r;
    LmTopologyReport topo;

    CHECK_OK(lm_mesh_create_with_attributes(P, 6, 0, UV, 0, NULL, 0, T, 2, &seam));
    FILL_REPORT(topo);
    CHECK_OK(lm_mesh_topology(seam, &topo));
    CHECK_EQ_U64(topo.components, 2);

    memset(remap, 0xEE, sizeof remap);
    FILL_REPORT(r);
    CHECK_OK(lm_mesh_weld(seam, 0.0, &welded, remap, 6, &r));
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.merged_vertices, 2);
    CHECK_EQ_U64(r.dropped_triangles, 0);
    CHECK(memcmp(remap, REMAP, sizeof REMAP) == 0);
    CHECK(remap[6] == 0xEEEEEEEEu && remap[7] == 0xEEEEEEEEu);
    CHECK_EQ_U64(lm_mesh_vertex_count(welded), 4);
    CHECK_EQ_U64(lm_mesh_triangle_count(welded), 2);
    CHECK_OK(lm_mesh_copy_triangles(welded, t, 6));
    CHECK(memcmp(t, WT, sizeof WT) == 0);
    CHECK_OK(lm_mesh_copy_positions(welded, p, 12));
    CHECK(memcmp(p, WP, sizeof WP) == 0);
    CHECK_EQ_U64(lm_mesh_has_uvs(welded), 1); /* attributes of the lowest-index member */
    CHECK_OK(lm_mesh_copy_uvs(welded, uv, 8));
    CHECK(memcmp(uv, WUV, sizeof WUV) == 0);
    /* The welded mesh is independent of its input. */
    lm_mesh_destroy(seam);
    seam = NULL;
    FILL_REPORT(topo);
    CHECK_OK(lm_mesh_topology(welded, &topo));
    CHECK_EQ_U64(topo.components, 1);
    CHECK_EQ_U64(topo.edges, 5);
    CHECK_EQ_U64(topo.boundary_edges, 4);
    CHECK_EQ_U64(topo.boundary_loops, 1);
    CHECK_EQ_U64(topo.consistently_oriented, 1);
    lm_mesh_destroy(welded);
    welded = NULL;

    CHECK_OK(lm_mesh_create(P, 6, 0, T, 2, &seam));
    /* NULL remap and NULL report are allowed. */
    CHECK_OK(lm_mesh_weld(seam, 0.0, &welded, NULL, 0, NULL));
    CHECK_EQ_U64(lm_mesh_vertex_count(welded), 4);
    lm_mesh_destroy(welded);
    welded = NULL;
    /* A tiny positive tolerance behaves like 0 here. */
    memset(remap, 0xEE, sizeof remap);
    CHECK_OK(lm_mesh_weld(seam, 1e-30, &welded, remap, 8, NULL));
    CHECK(memcmp(remap, REMAP, sizeof REMAP) == 0);
    lm_mesh_destroy(welded);
    welded = NULL;

    /* Failures: outputs untouched. */
    memset(remap, 0xEE, sizeof remap);
    memcpy(remap_ref, remap, sizeof remap);
    FILL_REPORT(r);
    CHECK_STATUS(lm_mesh_weld(seam, 0.0, &out, remap, 5, &r), LM_STATUS_BUFFER_TOO_SMALL,
                 "lm_mesh_weld: out_remap capacity is 5");
    CHECK(memcmp(remap, remap_ref, sizeof remap) == 0);
    CHECK(REPORT_UNTOUCHED(r));
    CHECK(out == LM_SENTINEL_MESH);
    CHECK_STATUS(lm_mesh_weld(seam, 0.0, &out, remap, 0, &r), LM_STATUS_BUFFER_TOO_SMALL, "out_remap");
    CHECK_STATUS(lm_mesh_weld(NULL, 0.0, &out, remap, 6, &r), LM_STATUS_NULL_ARGUMENT, "lm_mesh_weld: mesh is NULL");
    CHECK_STATUS(lm_mesh_weld(seam, 0.0, NULL, remap, 6, &r), LM_STATUS_NULL_ARGUMENT, "lm_mesh_weld: out_mesh is NULL");
    CHECK_STATUS(lm_mesh_weld(seam, -1.0, &out, remap, 6, &r), LM_STATUS_INVALID_ARGUMENT, "tolerance");
    CHECK_STATUS(lm_mesh_weld(seam, (double)NAN, &out, remap, 6, &r), LM_STATUS_INVALID_ARGUMENT, "tolerance");
    CHECK_STATUS(lm_mesh_weld(seam, (double)INFINITY, &out, remap, 6, &r), LM_STATUS_INVALID_ARGUMENT, "tolerance");
    CHECK(memcmp(remap, remap_ref, sizeof remap) == 0);
    CHECK(REPORT_UNTOUCHED(r));
    r.size = 0;
    CHECK_STATUS(lm_mesh_weld(seam, 0.0, &out, remap, 6, &r), LM_STATUS_INVALID_ARGUMENT, "out_report->size");
    CHECK(r.size == 0 && all_bytes((const unsigned char *)&r + 4, sizeof r - 4, 0xAB));
    FILL_REPORT(r);
    /* Everything collapses into one vertex: no triangle left. */
    CHECK_STATUS(lm_mesh_weld(seam, 10.0, &out, remap, 6, &r), LM_STATUS_INVALID_MESH, "lm_mesh_weld: ");
    CHECK(memcmp(remap, remap_ref, sizeof remap) == 0);
    CHECK(REPORT_UNTOUCHED(r));
    CHECK(out == LM_SENTINEL_MESH);
    lm_mesh_destroy(seam);
    seam = NULL;

    /* Tolerance welding: a near-duplicate vertex merges and its triangle collapses. */
    {
        static const float Q[7 * 3] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0, 1, 1, 1e-4f};
        static const uint32_t QT[3 * 3] = {0, 1, 2, 3, 5, 4, 5, 6, 4};
        static const uint32_t QREMAP[7] = {0, 1, 2, 1, 2, 3, 3};
        CHECK_OK(lm_mesh_create(Q, 7, 0, QT, 3, &seam));
        FILL_REPORT(r);
        memset(remap, 0xEE, sizeof remap);
        CHECK_OK(lm_mesh_weld(seam, 1e-3, &welded, remap, 7, &r));
        CHECK_EQ_U64(r.merged_vertices, 3);
        CHECK_EQ_U64(r.dropped_triangles, 1);
        CHECK(memcmp(remap, QREMAP, sizeof QREMAP) == 0);
        CHECK_EQ_U64(lm_mesh_vertex_count(welded), 4);
        CHECK_EQ_U64(lm_mesh_triangle_count(welded), 2);
        lm_mesh_destroy(welded);
        welded = NULL;
        /* An older, smaller report: only 16 bytes written. */
        FILL_REPORT(r);
        r.size = 16;
        CHECK_OK(lm_mesh_weld(seam, 0.0, &welded, NULL, 0, &r));
        CHECK_EQ_U64(r.size, 16);
        CHECK_EQ_U64(r.merged_vertices, 2);
        CHECK(all_bytes(&r.dropped_triangles, sizeof r.dropped_triangles, 0xAB));
        lm_mesh_destroy(welded);
        lm_mesh_destroy(seam);
    }
}

static void test_files(void) {
    /* Awkward floats: shortest round-trip text must reproduce every bit. */
    static const float P[6 * 3] = {
        0.1f, -0.0f, 1.0f / 3.0f, -1.0f, 1e-40f, 2.5e-7f, 12345.678f, 1.0f, -7.0e30f,
        0.0f, -1.0f, 0.3f, 3.4028235e38f, 0.0f, 1.0f, 1.17549435e-38f, 0.7f, -1.0f,
    };
    static const float UV[6 * 2] = {0.1f, 0.2f, 0.3f, 0.4f, 1.0f / 3.0f, 0.5f, 0.6f, 0.7f, 0.8f, 0.9f, 1.0f, 0.0f};
    static const float N[6 * 3] = {1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1, 0.6f, 0, -0.8f};
    const char *exts[2] = {"obj", "ply"};
    int e;
    LmMesh *m = NULL, *ma = NULL, *out = LM_SENTINEL_MESH;
    CHECK_OK(lm_mesh_create(P, 6, 0, OCTA_T, 8, &m));
    CHECK_OK(lm_mesh_create_with_attributes(P, 6, 0, UV, 0, N, 0, OCTA_T, 8, &ma));

    for (e = 0; e < 2; e++) {
        char name[32];
        const char *path;
        LmMesh *back = NULL;
        float buf[18];
        snprintf(name, sizeof name, "roundtrip.%s", exts[e]);
        path = tmp_path(name);
        CHECK_OK(lm_mesh_save(m, path));
        CHECK_OK(lm_mesh_load(path, &back));
        CHECK(back != NULL && same_geometry(m, back));
        CHECK_EQ_U64(lm_mesh_has_uvs(back), 0);
        CHECK_EQ_U64(lm_mesh_has_normals(back), 0);
        lm_mesh_destroy(back);
        back = NULL;

        /* With UVs and normals. */
        snprintf(name, sizeof name, "attributes.%s", exts[e]);
        path = tmp_path(name);
        CHECK_OK(lm_mesh_save(ma, path));
        CHECK_OK(lm_mesh_load(path, &back));
        CHECK(back != NULL && same_geometry(ma, back));
        CHECK_EQ_U64(lm_mesh_has_uvs(back), 1);
        CHECK_EQ_U64(lm_mesh_has_normals(back), 1);
        memset(buf, 0, sizeof buf);
        CHECK_OK(lm_mesh_copy_uvs(back, buf, 12));
        CHECK(memcmp(buf, UV, sizeof UV) == 0);
        CHECK_OK(lm_mesh_copy_normals(back, buf, 18));
        CHECK(memcmp(buf, N, sizeof N) == 0);
        lm_mesh_destroy(back);
        remove(path);
        remove(tmp_path(exts[e][0] == 'o' ? "roundtrip.obj" : "roundtrip.ply"));
    }

    /* Upper-case extension. */
    {
        const char *path = tmp_path("UPPER.OBJ");
        LmMesh *back = NULL;
        CHECK_OK(lm_mesh_save(m, path));
        CHECK_OK(lm_mesh_load(path, &back));
        CHECK(same_geometry(m, back));
        lm_mesh_destroy(back);
        remove(path);
    }

    /* Save errors. */
    CHECK_STATUS(lm_mesh_save(NULL, tmp_path("x.obj")), LM_STATUS_NULL_ARGUMENT, "lm_mesh_save: mesh is NULL");
    CHECK_STATUS(lm_mesh_save(m, NULL), LM_STATUS_NULL_ARGUMENT, "lm_mesh_save: path is NULL");
    CHECK_STATUS(lm_mesh_save(m, ""), LM_STATUS_INVALID_ARGUMENT, "lm_mesh_save: path");
    CHECK_STATUS(lm_mesh_save(m, tmp_path("mesh.xyz")), LM_STATUS_UNSUPPORTED, "xyz");
    CHECK(access(tmp_path("mesh.xyz"), F_OK) != 0); /* nothing created */
    CHECK_STATUS(lm_mesh_save(m, "/nonexistent_lm_dir/sub/mesh.obj"), LM_STATUS_IO, "lm_mesh_save: ");

    /* Load errors: out_mesh untouched each time. */
    CHECK_STATUS(lm_mesh_load(NULL, &out), LM_STATUS_NULL_ARGUMENT, "lm_mesh_load: path is NULL");
    CHECK_STATUS(lm_mesh_load(tmp_path("a.obj"), NULL), LM_STATUS_NULL_ARGUMENT, "lm_mesh_load: out_mesh is NULL");
    CHECK_STATUS(lm_mesh_load("", &out), LM_STATUS_INVALID_ARGUMENT, "lm_mesh_load: path");
    CHECK_STATUS(lm_mesh_load("/tmp/\xff\xfe.obj", &out), LM_STATUS_INVALID_ARGUMENT, "UTF-8");
    CHECK_STATUS(lm_mesh_load(tmp_path("missing.obj"), &out), LM_STATUS_IO, "missing.obj");
    CHECK_STATUS(lm_mesh_load(tmp_path("missing.ply"), &out), LM_STATUS_IO, "lm_mesh_load: ");
    CHECK_STATUS(lm_mesh_load(tmp_path("mesh.xyz"), &out), LM_STATUS_UNSUPPORTED, ".xyz");
    {
        const char *bad = tmp_path("bad.obj");
        CHECK(write_text(bad, "v 1 2 x\n"));
        CHECK_STATUS(lm_mesh_load(bad, &out), LM_STATUS_PARSE, "line 1");
        CHECK(write_text(bad, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"));
        CHECK_STATUS(lm_mesh_load(bad, &out), LM_STATUS_PARSE, "line 4");
        remove(bad);
        bad = tmp_path("bad.ply");
        CHECK(write_text(bad, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\nnot-a-number\n"));
        CHECK_STATUS(lm_mesh_load(bad, &out), LM_STATUS_PARSE, "lm_mesh_load: ");
        CHECK(write_text(bad, "this is not a ply file\n"));
        CHECK_STATUS(lm_mesh_load(bad, &out), LM_STATUS_PARSE, "header");
        remove(bad);
    }
    CHECK(out == LM_SENTINEL_MESH);
    lm_mesh_destroy(ma);
    lm_mesh_destroy(m);
}

static void test_load_with_report(void) {
    const char *quad = tmp_path("quad.obj");
    const char *mixed = tmp_path("mixed.obj");
    const char *ply = tmp_path("quad.ply");
    LmMesh *m = NULL, *out = LM_SENTINEL_MESH;
    LmLoadReport r;
    uint32_t t[6];
    static const uint32_t FAN[6] = {0, 1, 2, 0, 2, 3};
    CHECK(write_text(quad, "# a unit square as one quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n"));
    CHECK(write_text(mixed, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\nf 1 2 2\n"));
    CHECK(write_text(ply, "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                          "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                          "0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n"));

    FILL_REPORT(r);
    CHECK_OK(lm_mesh_load_with_report(quad, &m, &r));
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.triangulated_polygons, 1);
    CHECK_EQ_U64(r.dropped_triangles, 0);
    CHECK_EQ_U64(lm_mesh_vertex_count(m), 4);
    CHECK_EQ_U64(lm_mesh_triangle_count(m), 2);
    CHECK_OK(lm_mesh_copy_triangles(m, t, 6));
    CHECK(memcmp(t, FAN, sizeof FAN) == 0);
    lm_mesh_destroy(m);
    m = NULL;

    FILL_REPORT(r);
    CHECK_OK(lm_mesh_load_with_report(mixed, &m, &r));
    CHECK_EQ_U64(r.triangulated_polygons, 1);
    CHECK_EQ_U64(r.dropped_triangles, 1);
    CHECK_EQ_U64(lm_mesh_triangle_count(m), 2);
    lm_mesh_destroy(m);
    m = NULL;

    FILL_REPORT(r);
    CHECK_OK(lm_mesh_load_with_report(ply, &m, &r));
    CHECK_EQ_U64(r.triangulated_polygons, 1);
    CHECK_EQ_U64(r.dropped_triangles, 0);
    CHECK_EQ_U64(lm_mesh_triangle_count(m), 2);
    CHECK_OK(lm_mesh_copy_triangles(m, t, 6));
    CHECK(memcmp(t, FAN, sizeof FAN) == 0);
    lm_mesh_destroy(m);
    m = NULL;

    /* NULL report: allowed. */
    CHECK_OK(lm_mesh_load_with_report(quad, &m, NULL));
    lm_mesh_destroy(m);
    m = NULL;
    /* An older, smaller report: only its first 16 bytes are written. */
    FILL_REPORT(r);
    r.size = 16;
    CHECK_OK(lm_mesh_load_with_report(quad, &m, &r));
    CHECK_EQ_U64(r.size, 16);
    CHECK_EQ_U64(r.dropped_triangles, 0);
    CHECK(all_bytes(&r.triangulated_polygons, sizeof r.triangulated_polygons, 0xAB));
    lm_mesh_destroy(m);
    m = NULL;

    /* Errors: the report and out_mesh stay untouched. */
    FILL_REPORT(r);
    CHECK_STATUS(lm_mesh_load_with_report(NULL, &out, &r), LM_STATUS_NULL_ARGUMENT, "lm_mesh_load_with_report: path is NULL");
    CHECK_STATUS(lm_mesh_load_with_report(quad, NULL, &r), LM_STATUS_NULL_ARGUMENT,
                 "lm_mesh_load_with_report: out_mesh is NULL");
    CHECK_STATUS(lm_mesh_load_with_report(tmp_path("missing.obj"), &out, &r), LM_STATUS_IO, "missing.obj");
    CHECK_STATUS(lm_mesh_load_with_report(tmp_path("m.xyz"), &out, &r), LM_STATUS_UNSUPPORTED, "xyz");
    CHECK(REPORT_UNTOUCHED(r));
    r.size = 0;
    CHECK_STATUS(lm_mesh_load_with_report(quad, &out, &r), LM_STATUS_INVALID_ARGUMENT, "out_report->size is 0");
    CHECK(r.size == 0 && all_bytes((const unsigned char *)&r + 4, sizeof r - 4, 0xAB));
    CHECK(out == LM_SENTINEL_MESH);
    remove(quad);
    remove(mixed);
    remove(ply);
}

int main(void) {
    test_versions_and_status_names();
    test_last_error_message();
    test_create_success_and_counts();
    test_create_null_arguments();
    test_create_non_finite();
    test_create_strides();
    test_create_invalid_mesh();
    test_copies();
    test_attributes();
    test_topology();
    test_weld();
    test_files();
    test_load_with_report();
    return test_summary();
}
