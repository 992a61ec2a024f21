/*
 * C ABI tests of LmParam (the normal-volume parameterisation): build over a sphere-like
 * control mesh, reports, copies (float and exact double, NULL-skipping, capacity), eq 6 by
 * hand, rebuild, lm_param_control, the injectivity and fold checks with their per-triangle
 * flags, .lmp save/load (truncated, corrupt, missing files), bare points with strides, option
 * and argument validation, progress and cancellation, determinism across thread counts.
 *
 * Meshes: octahedra whose faces are subdivided into n^2 triangles each, welded, and pushed
 * onto a sphere (optionally bumpy). The control is the n = 2 unit sphere (18 vertices, 32
 * triangles); details are finer, with vertices at radius 1 + a small bump.
 */
#include "shapes.h"

#define MAX_CALLS 4096

/* ---------------------------------------------------------------------------------------- */
/* Meshes                                                                                   */

/* A copy of `m` with positions mapped by (x, y, z) -> (sx x, sy y, sz z) and, if `flip` is a
 * triangle index, that triangle's corners 1 and 2 swapped. */
static LmMesh *transformed(const LmMesh *m, float sx, float sy, float sz, long flip) {
    size_t nv = lm_mesh_vertex_count(m), nt = lm_mesh_triangle_count(m), i;
    float *p = positions_of(m);
    uint32_t *t = triangles_of(m);
    LmMesh *out = NULL;
    if (p != NULL && t != NULL) {
        for (i = 0; i < nv; i++) {
            p[3 * i] *= sx;
            p[3 * i + 1] *= sy;
            p[3 * i + 2] *= sz;
        }
        if (flip >= 0 && (size_t)flip < nt) {
            uint32_t s = t[3 * flip + 1];
            t[3 * flip + 1] = t[3 * flip + 2];
            t[3 * flip + 2] = s;
        }
        if (lm_mesh_create(p, nv, 0, t, nt, &out) != LM_STATUS_OK) out = NULL;
    }
    free(p);
    free(t);
    return out;
}

static double diagonal_of(const LmMesh *m) {
    LmTopologyReport r;
    memset(&r, 0, sizeof r);
    r.size = (uint32_t)sizeof r;
    if (lm_mesh_topology(m, &r) != LM_STATUS_OK) return -1.0;
    return r.diagonal;
}


/* ---------------------------------------------------------------------------------------- */
/* Parameter arrays                                                                         */

/* Arrays, arrays_of, arrays_free, arrays_equal: shapes.h. */

static LmParamReport fresh_report(void) {
    LmParamReport r;
    memset(&r, 0, sizeof r);
    r.size = (uint32_t)sizeof r;
    return r;
}

static LmParamCheckReport fresh_check_report(void) {
    LmParamCheckReport r;
    memset(&r, 0, sizeof r);
    r.size = (uint32_t)sizeof r;
    return r;
}

/* A pointer value no lm_* function may write: out_param sentinels. */
static char param_sentinel_byte;
#define LM_SENTINEL_PARAM ((LmParam *)(void *)&param_sentinel_byte)

/* ---------------------------------------------------------------------------------------- */
/* Progress                                                                                 */

#include "recorder.h"

/* ---------------------------------------------------------------------------------------- */
/* Shared fixtures                                                                          */

static LmMesh *control;     /* unit sphere, n = 2: 18 vertices, 32 triangles */
static LmMesh *detail;      /* bumpy sphere, n = 16: 1026 vertices, 2048 triangles */
static LmParam *param;      /* detail over control, default options */
static double control_diag; /* control's bbox diagonal */

static void test_constants_and_defaults(void) {
    LmParamOptions o = lm_param_options_default();
    LmParamCheckOptions c = lm_param_check_options_default(), c2 = lm_param_check_options_default();
    CHECK(LM_PARAM_EQ10 == 1 && LM_PARAM_FLIPPED == 2 && LM_PARAM_UNMAPPED_VERTEX == 4);
    CHECK(LM_PARAM_STATUS_MAPPED == 0 && LM_PARAM_STATUS_OUTSIDE == 1);
    CHECK_EQ_U64(LM_PARAM_MAX_FOLD_SAMPLES, (uint64_t)1 << 32);
    CHECK_EQ_U64(o.size, sizeof(LmParamOptions));
    CHECK_EQ_U64(o.reserved0, 0);
    CHECK_EQ_U64(o.reserved1, 0);
    CHECK(o.max_abs_d == 0.0);
    CHECK(o.barycentric_tolerance == 1e-9);
    CHECK_EQ_U64(o.num_threads, 0);
    CHECK(o.progress == NULL && o.progress_user == NULL);
    CHECK_EQ_U64(c.size, sizeof(LmParamCheckOptions));
    CHECK_EQ_U64(c.reserved0, 0);
    CHECK_EQ_U64(c.reserved1, 0);
    CHECK_EQ_U64(c.fold_samples, 100000);
    CHECK_EQ_U64(c.seed, c2.seed);
    CHECK_EQ_U64(c.num_threads, 0);
    CHECK(c.progress == NULL && c.progress_user == NULL);
    /* Layout: size first, 8-byte fields aligned. */
    CHECK_EQ_U64(offsetof(LmParamOptions, size), 0);
    CHECK_EQ_U64(offsetof(LmParamOptions, max_abs_d), 8);
    CHECK_EQ_U64(offsetof(LmParamCheckOptions, fold_samples), 8);
    CHECK_EQ_U64(offsetof(LmParamReport, points), 8);
    CHECK_EQ_U64(offsetof(LmParamCheckReport, triangles), 8);
}

static void test_fixtures(void) {
    control = sphere(2, NULL);
    detail = sphere(16, bumpy);
    CHECK(control != NULL && detail != NULL);
    CHECK_EQ_U64(lm_mesh_vertex_count(control), 18);
    CHECK_EQ_U64(lm_mesh_triangle_count(control), 32);
    CHECK_EQ_U64(lm_mesh_vertex_count(detail), 1026);
    CHECK_EQ_U64(lm_mesh_triangle_count(detail), 2048);
    {
        LmTopologyReport t;
        FILL_REPORT(t);
        CHECK_OK(lm_mesh_topology(detail, &t));
        CHECK_EQ_I64(t.genus, 0);
        CHECK_EQ_U64(t.consistently_oriented, 1);
        CHECK_EQ_U64(t.boundary_edges, 0);
    }
    control_diag = diagonal_of(control);
    CHECK_NEAR(control_diag, 2.0 * sqrt(3.0), 1e-6);
}

static void test_build_and_report(void) {
    LmParamReport r, again, small;
    LmParam *other = NULL;
    FILL_REPORT(r);
    param = NULL;
    CHECK_OK(lm_param_build(control, detail, NULL, &param, &r));
    CHECK(param != NULL);
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.reserved0, 0);
    CHECK_EQ_U64(r.points, 1026);
    CHECK_EQ_U64(r.mapped, 1026);
    CHECK_EQ_U64(r.outside, 0);
    CHECK(r.max_abs_d_limit == control_diag); /* default envelope: the control's diagonal */
    CHECK(r.mean_abs_d > 0.0 && r.mean_abs_d <= r.max_abs_d && r.max_abs_d < 0.3);
    CHECK_EQ_U64(lm_param_point_count(param), 1026);
    CHECK_EQ_U64(lm_param_point_count(NULL), 0);

    /* lm_param_report gives the build's report. */
    FILL_REPORT(again);
    CHECK_OK(lm_param_report(param, &again));
    CHECK(memcmp(&again, &r, sizeof r) == 0);
    /* An older, smaller report: only its `size` bytes. */
    FILL_REPORT(small);
    small.size = 16;
    CHECK_OK(lm_param_report(param, &small));
    CHECK_EQ_U64(small.size, 16);
    CHECK_EQ_U64(small.points, 1026);
    CHECK(all_bytes(&small.mapped, sizeof small - 16, 0xAB));
    CHECK_STATUS(lm_param_report(NULL, &again), LM_STATUS_NULL_ARGUMENT, "lm_param_report: param is NULL");
    CHECK_STATUS(lm_param_report(param, NULL), LM_STATUS_NULL_ARGUMENT, "out_report is NULL");
    FILL_REPORT(again);
    again.size = 2;
    CHECK_STATUS(lm_param_report(param, &again), LM_STATUS_INVALID_ARGUMENT, "out_report->size");

    /* A NULL report is allowed; explicit default options give the same parameterisation. */
    {
        LmParamOptions o = lm_param_options_default();
        Arrays a = arrays_of(param), b;
        CHECK_OK(lm_param_build(control, detail, &o, &other, NULL));
        b = arrays_of(other);
        CHECK(arrays_equal(&a, &b));
        arrays_free(&a);
        arrays_free(&b);
        lm_param_destroy(other);
    }
    lm_param_destroy(NULL);
}

static void test_copy(void) {
    size_t n = lm_param_point_count(param), i, bad = 0;
    Arrays a = arrays_of(param);
    uint32_t *tri = (uint32_t *)malloc(n * 4);
    float *al = (float *)malloc(n * 4), *be = (float *)malloc(n * 4), *dd = (float *)malloc(n * 4);
    uint8_t *st = (uint8_t *)malloc(n);
    float *p = positions_of(control), *x = positions_of(detail), *nrm = (float *)malloc(18 * 3 * sizeof(float));
    uint32_t *ct = triangles_of(control);
    double worst = 0.0;
    CHECK(a.triangle != NULL && tri && al && be && dd && st && p && x && nrm && ct);
    CHECK_EQ_U64(a.n, 1026);

    /* Float copy: the double values rounded. */
    CHECK_OK(lm_param_copy(param, tri, al, be, dd, st, n));
    for (i = 0; i < n; i++) {
        if (tri[i] != a.triangle[i] || st[i] != a.status[i] || al[i] != (float)a.alpha[i] ||
            be[i] != (float)a.beta[i] || dd[i] != (float)a.d[i])
            bad++;
        if (a.triangle[i] >= 32 || a.status[i] != LM_PARAM_STATUS_MAPPED) bad++;
        if (!(a.alpha[i] >= -1e-9 && a.beta[i] >= -1e-9 && a.alpha[i] + a.beta[i] <= 1.0 + 1e-9)) bad++;
    }
    CHECK_EQ_U64(bad, 0);

    /* Eq 6 by hand, with the control's unit area-weighted vertex normals: alpha goes with the
     * triangle's first corner, beta with the second. */
    CHECK_OK(lm_mesh_copy_vertex_normals(control, nrm, 18 * 3));
    for (i = 0; i < n; i++) {
        const uint32_t *c = &ct[3 * a.triangle[i]];
        double w[3], e = 0.0;
        int k, axis;
        w[0] = a.alpha[i];
        w[1] = a.beta[i];
        w[2] = 1.0 - a.alpha[i] - a.beta[i];
        for (axis = 0; axis < 3; axis++) {
            double y = 0.0;
            for (k = 0; k < 3; k++) y += w[k] * ((double)p[3 * c[k] + axis] + a.d[i] * (double)nrm[3 * c[k] + axis]);
            e += (y - x[3 * i + axis]) * (y - x[3 * i + axis]);
        }
        if (sqrt(e) > worst) worst = sqrt(e);
    }
    CHECK(worst <= 1e-5 * control_diag);
    printf("eq 6 by hand: max error %.3g (diagonal %.3g)\n", worst, control_diag);

    /* NULL skips an array; all NULL does nothing. */
    memset(tri, 0xCD, n * 4);
    memset(al, 0xCD, n * 4);
    memset(st, 0xCD, n);
    memset(dd, 0, n * 4);
    CHECK_OK(lm_param_copy(param, NULL, NULL, NULL, dd, NULL, n));
    CHECK(all_bytes(tri, n * 4, 0xCD) && all_bytes(al, n * 4, 0xCD) && all_bytes(st, n, 0xCD));
    CHECK(dd[7] == (float)a.d[7] && dd[n - 1] == (float)a.d[n - 1]);
    CHECK_OK(lm_param_copy(param, NULL, NULL, NULL, NULL, NULL, 0));
    CHECK_OK(lm_param_copy_f64(param, NULL, NULL, NULL, NULL, NULL, 0));
    CHECK_OK(lm_param_copy(param, tri, NULL, NULL, NULL, st, n));
    CHECK(memcmp(tri, a.triangle, n * 4) == 0 && memcmp(st, a.status, n) == 0);
    CHECK(all_bytes(al, n * 4, 0xCD));
    {
        double *beta = (double *)malloc(n * 8);
        CHECK(beta != NULL);
        CHECK_OK(lm_param_copy_f64(param, NULL, NULL, beta, NULL, NULL, n));
        CHECK(memcmp(beta, a.beta, n * 8) == 0);
        /* A larger capacity is fine; only n elements are written. */
        free(beta);
    }

    /* Too small: BUFFER_TOO_SMALL and nothing written (to any array). */
    memset(tri, 0xCD, n * 4);
    memset(al, 0xCD, n * 4);
    memset(be, 0xCD, n * 4);
    memset(dd, 0xCD, n * 4);
    memset(st, 0xCD, n);
    CHECK_STATUS(lm_param_copy(param, tri, al, be, dd, st, n - 1), LM_STATUS_BUFFER_TOO_SMALL,
                 "lm_param_copy: the output arrays' capacity is 1025 points, 1026 needed; nothing was written");
    CHECK_STATUS(lm_param_copy(param, NULL, NULL, NULL, NULL, st, 0), LM_STATUS_BUFFER_TOO_SMALL, "1026");
    CHECK_STATUS(lm_param_copy_f64(param, tri, NULL, NULL, NULL, NULL, 3), LM_STATUS_BUFFER_TOO_SMALL,
                 "lm_param_copy_f64: ");
    CHECK(all_bytes(tri, n * 4, 0xCD) && all_bytes(al, n * 4, 0xCD) && all_bytes(be, n * 4, 0xCD) &&
          all_bytes(dd, n * 4, 0xCD) && all_bytes(st, n, 0xCD));
    /* NULL param; misaligned arrays (never written through). */
    CHECK_STATUS(lm_param_copy(NULL, tri, al, be, dd, st, n), LM_STATUS_NULL_ARGUMENT, "lm_param_copy: param is NULL");
    CHECK_STATUS(lm_param_copy(param, tri, (float *)(void *)((char *)al + 1), be, dd, st, n),
                 LM_STATUS_INVALID_ARGUMENT, "alpha is not 4-byte aligned");
    {
        double *buf = (double *)malloc((n + 1) * 8);
        CHECK(buf != NULL);
        memset(buf, 0xCD, (n + 1) * 8);
        CHECK_STATUS(lm_param_copy_f64(param, NULL, NULL, NULL, (double *)(void *)((char *)buf + 4), NULL, n),
                     LM_STATUS_INVALID_ARGUMENT, "d is not 8-byte aligned");
        CHECK(all_bytes(buf, (n + 1) * 8, 0xCD));
        free(buf);
    }
    CHECK(all_bytes(tri, n * 4, 0xCD) && all_bytes(al, n * 4, 0xCD) && all_bytes(st, n, 0xCD));
    arrays_free(&a);
    free(tri);
    free(al);
    free(be);
    free(dd);
    free(st);
    free(p);
    free(x);
    free(nrm);
    free(ct);
}

static void test_rebuild_and_control(void) {
    size_t n = lm_param_point_count(param), i;
    float *out = (float *)malloc(3 * n * sizeof(float)), *again = (float *)malloc(3 * n * sizeof(float));
    float *x = positions_of(detail);
    double worst = 0.0;
    LmMesh *c = LM_SENTINEL_MESH, *coarser = sphere(1, NULL), *finer = sphere(3, NULL), *scaled = NULL, *flipped;
    CHECK(out && again && x && coarser && finer);

    CHECK_OK(lm_param_rebuild(param, control, out, 3 * n));
    for (i = 0; i < 3 * n; i += 3) {
        double dx = out[i] - x[i], dy = out[i + 1] - x[i + 1], dz = out[i + 2] - x[i + 2];
        double e = sqrt(dx * dx + dy * dy + dz * dz);
        if (e > worst) worst = e;
    }
    CHECK(worst <= 1e-5 * control_diag);
    printf("rebuild: max error %.3g (diagonal %.3g)\n", worst, control_diag);

    /* The control mesh it keeps: the same geometry, and rebuilding over it gives the same. */
    CHECK_OK(lm_param_control(param, &c));
    CHECK(c != NULL && c != LM_SENTINEL_MESH && c != control);
    CHECK(same_geometry(c, control));
    CHECK_OK(lm_param_rebuild(param, c, again, 3 * n + 5));
    CHECK(memcmp(out, again, 3 * n * sizeof(float)) == 0);
    lm_mesh_destroy(c);
    c = LM_SENTINEL_MESH;
    CHECK_STATUS(lm_param_control(NULL, &c), LM_STATUS_NULL_ARGUMENT, "lm_param_control: param is NULL");
    CHECK_STATUS(lm_param_control(param, NULL), LM_STATUS_NULL_ARGUMENT, "out_mesh is NULL");
    CHECK(c == LM_SENTINEL_MESH);

    /* A deformed control with the same topology: scaled by 2, the unit vertex normals stay, so
     * each point becomes 2 base + d n = 2 x - d n, within max|d| of twice the original. */
    scaled = transformed(control, 2.0f, 2.0f, 2.0f, -1);
    CHECK(scaled != NULL);
    CHECK_OK(lm_param_rebuild(param, scaled, again, 3 * n));
    {
        LmParamReport r = fresh_report();
        double far = 0.0;
        CHECK_OK(lm_param_report(param, &r));
        for (i = 0; i < 3 * n; i += 3) {
            double dx = again[i] - 2.0 * out[i], dy = again[i + 1] - 2.0 * out[i + 1], dz = again[i + 2] - 2.0 * out[i + 2];
            double e = sqrt(dx * dx + dy * dy + dz * dz);
            if (!(e <= far)) far = e; /* NaN propagates */
        }
        CHECK(far > 0.0 && far <= r.max_abs_d + 1e-5);
    }

    /* A control of another topology: invalid argument, nothing written. */
    memset(again, 0xCD, 3 * n * sizeof(float));
    CHECK_STATUS(lm_param_rebuild(param, coarser, again, 3 * n), LM_STATUS_INVALID_ARGUMENT,
                 "lm_param_rebuild: the control mesh (6 vertices, 8 triangles) does not have the topology");
    CHECK_STATUS(lm_param_rebuild(param, finer, again, 3 * n), LM_STATUS_INVALID_ARGUMENT, "topology");
    flipped = transformed(control, 1.0f, 1.0f, 1.0f, 3); /* same vertices, one triangle reordered */
    CHECK(flipped != NULL);
    CHECK_STATUS(lm_param_rebuild(param, flipped, again, 3 * n), LM_STATUS_INVALID_ARGUMENT, "same triangle list");
    CHECK(all_bytes(again, 3 * n * sizeof(float), 0xCD));
    /* Buffer and NULL checks. */
    CHECK_STATUS(lm_param_rebuild(param, control, again, 3 * n - 1), LM_STATUS_BUFFER_TOO_SMALL,
                 "lm_param_rebuild: out_positions capacity is 3077 floats, 3078 needed");
    CHECK(all_bytes(again, 3 * n * sizeof(float), 0xCD));
    CHECK_STATUS(lm_param_rebuild(NULL, control, again, 3 * n), LM_STATUS_NULL_ARGUMENT, "param is NULL");
    CHECK_STATUS(lm_param_rebuild(param, NULL, again, 3 * n), LM_STATUS_NULL_ARGUMENT, "control_like is NULL");
    CHECK_STATUS(lm_param_rebuild(param, control, NULL, 3 * n), LM_STATUS_NULL_ARGUMENT, "out_positions is NULL");
    CHECK_STATUS(lm_param_rebuild(param, control, (float *)(void *)((char *)again + 2), 3 * n - 1),
                 LM_STATUS_INVALID_ARGUMENT, "aligned");
    CHECK(all_bytes(again, 3 * n * sizeof(float), 0xCD));
    lm_mesh_destroy(scaled);
    lm_mesh_destroy(flipped);
    lm_mesh_destroy(coarser);
    lm_mesh_destroy(finer);
    free(out);
    free(again);
    free(x);
}

static void test_check(void) {
    LmParamCheckOptions o = lm_param_check_options_default();
    LmParamCheckReport r, r2, skip;
    size_t nt = lm_mesh_triangle_count(detail);
    uint8_t *flags = (uint8_t *)malloc(nt);
    CHECK(flags != NULL);
    o.fold_samples = 20000;
    FILL_REPORT(r);
    CHECK_OK(lm_param_check(param, detail, &o, &r));
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.reserved0, 0);
    CHECK_EQ_U64(r.triangles, 2048);
    CHECK_EQ_U64(r.eq10_violations, 0);
    CHECK_EQ_U64(r.flipped, 0);
    CHECK_EQ_U64(r.triangles_with_unmapped_vertex, 0);
    CHECK_EQ_U64(r.violations, 0);
    CHECK_EQ_U64(r.fold_samples, 20000);
    CHECK_EQ_U64(r.fold_exactly_once, 20000);
    CHECK_EQ_U64(r.fold_none, 0);
    CHECK_EQ_U64(r.fold_multiple, 0);
    CHECK_EQ_U64(r.fold_consistent_crossings, 20000);
    CHECK(r.fold_crossings >= r.fold_consistent_crossings);
    CHECK(r.fold_exactly_once_fraction == 1.0);
    CHECK(r.fold_none_fraction == 0.0 && r.fold_multiple_fraction == 0.0);
    CHECK(r.roundtrip_max_error >= 0.0 && r.roundtrip_max_error <= 1e-5 * control_diag);
    printf("check: %llu crossings, round trip %.3g\n", (unsigned long long)r.fold_crossings, r.roundtrip_max_error);

    /* Deterministic; NULL options = defaults (100000 samples). */
    FILL_REPORT(r2);
    CHECK_OK(lm_param_check(param, detail, &o, &r2));
    CHECK(memcmp(&r, &r2, sizeof r) == 0);
    r2 = fresh_check_report();
    CHECK_OK(lm_param_check(param, detail, NULL, &r2));
    CHECK_EQ_U64(r2.fold_samples, 100000);
    CHECK_EQ_U64(r2.fold_exactly_once, 100000);
    CHECK_EQ_U64(r2.violations, 0);
    /* fold_samples 0 skips the fold test. */
    o.fold_samples = 0;
    FILL_REPORT(skip);
    CHECK_OK(lm_param_check(param, detail, &o, &skip));
    CHECK_EQ_U64(skip.fold_samples, 0);
    CHECK_EQ_U64(skip.fold_exactly_once + skip.fold_none + skip.fold_multiple + skip.fold_crossings, 0);
    CHECK(skip.fold_exactly_once_fraction == 0.0);
    CHECK_EQ_U64(skip.triangles, 2048);
    CHECK(skip.roundtrip_max_error == r.roundtrip_max_error);

    /* Per-triangle flags: all clear. */
    memset(flags, 0xCD, nt);
    CHECK_OK(lm_param_check_triangles(param, detail, NULL, flags, nt));
    CHECK(all_bytes(flags, nt, 0));
    memset(flags, 0xCD, nt);
    CHECK_STATUS(lm_param_check_triangles(param, detail, NULL, flags, nt - 1), LM_STATUS_BUFFER_TOO_SMALL,
                 "lm_param_check_triangles: out_flags capacity is 2047 triangles, 2048 needed");
    CHECK_STATUS(lm_param_check_triangles(param, detail, NULL, NULL, nt), LM_STATUS_NULL_ARGUMENT, "out_flags is NULL");
    CHECK(all_bytes(flags, nt, 0xCD));
    /* fold_samples is ignored there (even above the maximum). */
    o = lm_param_check_options_default();
    o.fold_samples = (uint64_t)LM_PARAM_MAX_FOLD_SAMPLES + 1;
    CHECK_OK(lm_param_check_triangles(param, detail, &o, flags, nt));
    CHECK(all_bytes(flags, nt, 0));
    free(flags);
}

/* Counts triangles whose flags have any of `mask`. */
static uint64_t count_flags(const uint8_t *flags, size_t n, uint8_t mask) {
    uint64_t c = 0;
    size_t i;
    for (i = 0; i < n; i++) c += (flags[i] & mask) != 0;
    return c;
}

static void test_check_flags(void) {
    size_t nt = lm_mesh_triangle_count(detail), i;
    uint8_t *flags = (uint8_t *)malloc(nt);
    LmParamCheckOptions o = lm_param_check_options_default();
    LmParamCheckReport r;
    LmMesh *turned = transformed(detail, -1.0f, -1.0f, 1.0f, -1), *reversed = transformed(detail, 1.0f, 1.0f, 1.0f, 5);
    LmParam *pr = NULL, *tight = NULL;
    CHECK(flags && turned && reversed);
    o.fold_samples = 2000;

    /* The parameterisation of `detail` checked against `detail` turned half-way around z: the
     * triangles' own normals oppose their images' (eq 10) away from the z axis; the images
     * themselves are fine (not flipped). */
    FILL_REPORT(r);
    CHECK_OK(lm_param_check(param, turned, &o, &r));
    CHECK(r.eq10_violations > nt / 2 && r.eq10_violations < nt);
    CHECK_EQ_U64(r.flipped, 0);
    CHECK_EQ_U64(r.triangles_with_unmapped_vertex, 0);
    CHECK_EQ_U64(r.violations, r.eq10_violations);
    CHECK(r.roundtrip_max_error > 0.5);
    CHECK_OK(lm_param_check_triangles(param, turned, &o, flags, nt));
    CHECK_EQ_U64(count_flags(flags, nt, LM_PARAM_EQ10), r.eq10_violations);
    CHECK_EQ_U64(count_flags(flags, nt, (uint8_t)~LM_PARAM_EQ10), 0);

    /* One triangle with reversed corners, parameterised itself: its image is flipped against
     * the control's normals, and nothing else is wrong. */
    CHECK_OK(lm_param_build(control, reversed, NULL, &pr, NULL));
    FILL_REPORT(r);
    CHECK_OK(lm_param_check(pr, reversed, &o, &r));
    CHECK_EQ_U64(r.flipped, 1);
    CHECK_EQ_U64(r.eq10_violations, 0);
    CHECK_EQ_U64(r.violations, 1);
    CHECK_OK(lm_param_check_triangles(pr, reversed, NULL, flags, nt));
    CHECK_EQ_U64(flags[5], LM_PARAM_FLIPPED);
    CHECK_EQ_U64(count_flags(flags, nt, 0xFF), 1);

    /* A tiny envelope: most vertices are outside every normal-volume. Triangles with such a
     * vertex carry LM_PARAM_UNMAPPED_VERTEX (only). */
    {
        LmParamOptions po = lm_param_options_default();
        LmParamReport pr_report = fresh_report();
        Arrays a;
        uint32_t *t = triangles_of(detail);
        uint64_t expected = 0, wrong = 0, outside = 0;
        po.max_abs_d = 0.02;
        CHECK_OK(lm_param_build(control, detail, &po, &tight, &pr_report));
        CHECK(pr_report.max_abs_d_limit == 0.02);
        CHECK(pr_report.outside > 0 && pr_report.mapped > 0);
        CHECK_EQ_U64(pr_report.outside + pr_report.mapped, 1026);
        CHECK(pr_report.max_abs_d <= 0.02);
        a = arrays_of(tight);
        CHECK(a.status != NULL && t != NULL);
        for (i = 0; a.status && i < a.n; i++) outside += a.status[i] == LM_PARAM_STATUS_OUTSIDE;
        CHECK_EQ_U64(outside, pr_report.outside);
        CHECK_OK(lm_param_check_triangles(tight, detail, NULL, flags, nt));
        for (i = 0; t && a.status && i < nt; i++) {
            int any = a.status[t[3 * i]] || a.status[t[3 * i + 1]] || a.status[t[3 * i + 2]];
            expected += any;
            if (any && flags[i] != LM_PARAM_UNMAPPED_VERTEX) wrong++;
            if (!any && (flags[i] & LM_PARAM_UNMAPPED_VERTEX)) wrong++;
        }
        CHECK(expected > 0);
        CHECK_EQ_U64(wrong, 0);
        FILL_REPORT(r);
        CHECK_OK(lm_param_check(tight, detail, &o, &r));
        CHECK_EQ_U64(r.triangles_with_unmapped_vertex, expected);
        CHECK_EQ_U64(count_flags(flags, nt, LM_PARAM_UNMAPPED_VERTEX), expected);
        CHECK(r.violations >= expected);
        arrays_free(&a);
        free(t);
    }
    lm_param_destroy(pr);
    lm_param_destroy(tight);
    lm_mesh_destroy(turned);
    lm_mesh_destroy(reversed);
    free(flags);
}

static int write_bytes(const char *path, const unsigned char *b, size_t n) {
    FILE *f = fopen(path, "wb");
    if (f == NULL) return 0;
    if (n > 0 && fwrite(b, 1, n, f) != n) {
        fclose(f);
        return 0;
    }
    return fclose(f) == 0;
}

static unsigned char *read_bytes(const char *path, size_t *n) {
    FILE *f = fopen(path, "rb");
    unsigned char *b;
    long len;
    if (f == NULL) return NULL;
    if (fseek(f, 0, SEEK_END) != 0 || (len = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        fclose(f);
        return NULL;
    }
    b = (unsigned char *)malloc((size_t)len + 1);
    if (b != NULL && fread(b, 1, (size_t)len, f) != (size_t)len) {
        free(b);
        b = NULL;
    }
    fclose(f);
    *n = (size_t)len;
    return b;
}

static void test_save_load(void) {
    char path[256], cut[256], bad[256], missing[256];
    LmParam *loaded = NULL, *out = LM_SENTINEL_PARAM;
    LmParamReport r1, r2;
    LmParamCheckOptions o = lm_param_check_options_default();
    LmParamCheckReport c1, c2;
    LmMesh *lc = NULL;
    unsigned char *bytes;
    size_t n = 0;
    snprintf(path, sizeof path, "/tmp/lm_c_test_%d_param.lmp", (int)getpid());
    snprintf(cut, sizeof cut, "/tmp/lm_c_test_%d_param_cut.lmp", (int)getpid());
    snprintf(bad, sizeof bad, "/tmp/lm_c_test_%d_param_bad.lmp", (int)getpid());
    snprintf(missing, sizeof missing, "/tmp/lm_c_test_%d_no_such_dir/param.lmp", (int)getpid());

    CHECK_OK(lm_param_save(param, path));
    CHECK_OK(lm_param_load(path, &loaded));
    CHECK(loaded != NULL);
    {
        Arrays a = arrays_of(param), b = arrays_of(loaded);
        CHECK(arrays_equal(&a, &b));
        arrays_free(&a);
        arrays_free(&b);
    }
    FILL_REPORT(r1);
    FILL_REPORT(r2);
    CHECK_OK(lm_param_report(param, &r1));
    CHECK_OK(lm_param_report(loaded, &r2));
    CHECK(memcmp(&r1, &r2, sizeof r1) == 0);
    CHECK_OK(lm_param_control(loaded, &lc));
    CHECK(same_geometry(lc, control));
    o.fold_samples = 3000;
    FILL_REPORT(c1);
    FILL_REPORT(c2);
    CHECK_OK(lm_param_check(param, detail, &o, &c1));
    CHECK_OK(lm_param_check(loaded, detail, &o, &c2));
    CHECK(memcmp(&c1, &c2, sizeof c1) == 0);
    lm_mesh_destroy(lc);

    /* Truncated and corrupted files: PARSE, with a message; out untouched. */
    bytes = read_bytes(path, &n);
    CHECK(bytes != NULL && n > 100);
    if (bytes != NULL) {
        CHECK(memcmp(bytes, "LMPARAM", 7) == 0);
        CHECK(write_bytes(cut, bytes, n / 2));
        CHECK_STATUS(lm_param_load(cut, &out), LM_STATUS_PARSE, "lm_param_load: ");
        CHECK(strstr(lm_last_error_message(), "truncated") != NULL);
        CHECK(strstr(lm_last_error_message(), "_param_cut.lmp") != NULL);
        CHECK(write_bytes(cut, bytes, n - 1));
        CHECK_STATUS(lm_param_load(cut, &out), LM_STATUS_PARSE, "truncated");
        CHECK(write_bytes(cut, bytes, 10));
        CHECK_STATUS(lm_param_load(cut, &out), LM_STATUS_PARSE, "too short");
        CHECK(write_bytes(cut, bytes, 0));
        CHECK_STATUS(lm_param_load(cut, &out), LM_STATUS_PARSE, "lm_param_load");
        bytes[n / 2] ^= 0x40;
        CHECK(write_bytes(bad, bytes, n));
        CHECK_STATUS(lm_param_load(bad, &out), LM_STATUS_PARSE, "corrupt");
        bytes[n / 2] ^= 0x40;
        bytes[0] = 'X';
        CHECK(write_bytes(bad, bytes, n));
        CHECK_STATUS(lm_param_load(bad, &out), LM_STATUS_PARSE, "magic");
        free(bytes);
    }
    CHECK(out == LM_SENTINEL_PARAM);

    /* Missing files and bad paths. */
    CHECK_STATUS(lm_param_load(missing, &out), LM_STATUS_IO, "lm_param_load: ");
    CHECK(strstr(lm_last_error_message(), "no_such_dir") != NULL);
    CHECK_STATUS(lm_param_save(param, missing), LM_STATUS_IO, "lm_param_save: ");
    CHECK_STATUS(lm_param_load(NULL, &out), LM_STATUS_NULL_ARGUMENT, "lm_param_load: path is NULL");
    CHECK_STATUS(lm_param_load("", &out), LM_STATUS_INVALID_ARGUMENT, "path is empty");
    CHECK_STATUS(lm_param_load(path, NULL), LM_STATUS_NULL_ARGUMENT, "out_param is NULL");
    CHECK_STATUS(lm_param_save(NULL, path), LM_STATUS_NULL_ARGUMENT, "lm_param_save: param is NULL");
    CHECK_STATUS(lm_param_save(param, NULL), LM_STATUS_NULL_ARGUMENT, "path is NULL");
    CHECK(out == LM_SENTINEL_PARAM);

    lm_param_destroy(loaded);
    remove(path);
    remove(cut);
    remove(bad);
}

static void test_build_points(void) {
    size_t nv = lm_mesh_vertex_count(detail), i;
    float *x = positions_of(detail), *rec = (float *)malloc(nv * 4 * sizeof(float));
    LmParam *p1 = NULL, *p2 = NULL, *out = LM_SENTINEL_PARAM, *empty = NULL;
    LmParamReport r = fresh_report();
    Arrays a = arrays_of(param), b;
    CHECK(x && rec);
    for (i = 0; i < nv; i++) {
        memcpy(&rec[4 * i], &x[3 * i], 3 * sizeof(float));
        rec[4 * i + 3] = (float)NAN; /* padding is never read */
    }
    /* Bare points give what the mesh's vertices give; packed and strided alike. */
    CHECK_OK(lm_param_build_points(control, x, nv, 0, NULL, &p1, &r));
    CHECK_EQ_U64(r.points, nv);
    CHECK_EQ_U64(r.mapped, nv);
    b = arrays_of(p1);
    CHECK(arrays_equal(&a, &b));
    arrays_free(&b);
    CHECK_OK(lm_param_build_points(control, rec, nv, 16, NULL, &p2, NULL));
    b = arrays_of(p2);
    CHECK(arrays_equal(&a, &b));
    arrays_free(&b);

    /* A far point is outside every normal-volume of a small envelope, and still mapped
     * (fallback), never dropped. */
    {
        float pts[6] = {0.0f, 0.0f, 1.01f, 5.0f, 0.0f, 0.0f};
        LmParamOptions o = lm_param_options_default();
        LmParam *fp = NULL;
        uint8_t st[2] = {9, 9};
        uint32_t tri[2];
        o.max_abs_d = 0.5;
        r = fresh_report();
        CHECK_OK(lm_param_build_points(control, pts, 2, 0, &o, &fp, &r));
        CHECK_EQ_U64(r.points, 2);
        CHECK_EQ_U64(r.mapped, 1);
        CHECK_EQ_U64(r.outside, 1);
        CHECK_OK(lm_param_copy(fp, tri, NULL, NULL, NULL, st, 2));
        CHECK(st[0] == LM_PARAM_STATUS_MAPPED && st[1] == LM_PARAM_STATUS_OUTSIDE);
        CHECK(tri[0] < 32 && tri[1] < 32);
        lm_param_destroy(fp);
    }

    /* No points: an empty parameterisation. */
    r = fresh_report();
    CHECK_OK(lm_param_build_points(control, NULL, 0, 0, NULL, &empty, &r));
    CHECK_EQ_U64(r.points, 0);
    CHECK_EQ_U64(lm_param_point_count(empty), 0);
    CHECK_OK(lm_param_copy(empty, NULL, NULL, NULL, NULL, NULL, 0));
    {
        uint32_t tri[1] = {7};
        CHECK_OK(lm_param_copy(empty, tri, NULL, NULL, NULL, NULL, 0));
        CHECK(tri[0] == 7);
    }
    lm_param_destroy(empty);

    /* Bad input: strides, NULL, NaN, misaligned; out untouched. */
    FILL_REPORT(r);
    CHECK_STATUS(lm_param_build_points(control, rec, nv, 8, NULL, &out, &r), LM_STATUS_INVALID_ARGUMENT,
                 "lm_param_build_points: points stride_bytes 8");
    CHECK_STATUS(lm_param_build_points(control, rec, nv, 14, NULL, &out, &r), LM_STATUS_INVALID_ARGUMENT, "stride");
    CHECK_STATUS(lm_param_build_points(control, NULL, nv, 0, NULL, &out, &r), LM_STATUS_NULL_ARGUMENT,
                 "points is NULL");
    CHECK_STATUS(lm_param_build_points(NULL, x, nv, 0, NULL, &out, &r), LM_STATUS_NULL_ARGUMENT, "control is NULL");
    CHECK_STATUS(lm_param_build_points(control, x, nv, 0, NULL, NULL, &r), LM_STATUS_NULL_ARGUMENT,
                 "out_param is NULL");
    CHECK_STATUS(lm_param_build_points(control, (const float *)(const void *)((const char *)x + 1), 4, 0, NULL, &out, &r),
                 LM_STATUS_INVALID_ARGUMENT, "aligned");
    x[3 * 5 + 1] = (float)NAN;
    CHECK_STATUS(lm_param_build_points(control, x, nv, 0, NULL, &out, &r), LM_STATUS_INVALID_ARGUMENT,
                 "points[5].y is not finite");
    x[3 * 5 + 1] = (float)INFINITY;
    CHECK_STATUS(lm_param_build_points(control, x, nv, 0, NULL, &out, &r), LM_STATUS_INVALID_ARGUMENT, "points[5]");
    CHECK(out == LM_SENTINEL_PARAM);
    CHECK(REPORT_UNTOUCHED(r));

    arrays_free(&a);
    lm_param_destroy(p1);
    lm_param_destroy(p2);
    free(x);
    free(rec);
}

static void test_bad_arguments(void) {
    LmParam *out = LM_SENTINEL_PARAM;
    LmParamReport r;
    LmParamOptions o;
    LmParamCheckOptions co;
    LmParamCheckReport cr;
    LmMesh *other = sphere(8, bumpy);
    union {
        LmParamOptions o;
        unsigned char bytes[sizeof(LmParamOptions) + 64];
    } big;
    CHECK(other != NULL);

#define BUILD_FAILS(opts, status, substr)                                          \
    do {                                                                           \
        FILL_REPORT(r);                                                            \
        CHECK_STATUS(lm_param_build(control, detail, (opts), &out, &r), status, substr); \
        CHECK(REPORT_UNTOUCHED(r));                                                \
        CHECK(out == LM_SENTINEL_PARAM);                                           \
    } while (0)
#define CHECK_FAILS(d, opts, status, substr)                           \
    do {                                                               \
        FILL_REPORT(cr);                                               \
        CHECK_STATUS(lm_param_check(param, (d), (opts), &cr), status, substr); \
        CHECK(REPORT_UNTOUCHED(cr));                                   \
    } while (0)

    /* NULL handles and outputs. */
    FILL_REPORT(r);
    CHECK_STATUS(lm_param_build(NULL, detail, NULL, &out, &r), LM_STATUS_NULL_ARGUMENT, "lm_param_build: control is NULL");
    CHECK_STATUS(lm_param_build(control, NULL, NULL, &out, &r), LM_STATUS_NULL_ARGUMENT, "lm_param_build: detail is NULL");
    CHECK_STATUS(lm_param_build(control, detail, NULL, NULL, &r), LM_STATUS_NULL_ARGUMENT, "out_param is NULL");
    CHECK(REPORT_UNTOUCHED(r));
    CHECK(out == LM_SENTINEL_PARAM);

    /* Option values. */
    o = lm_param_options_default();
    o.barycentric_tolerance = 0.5;
    BUILD_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->barycentric_tolerance is 0.5: must be in [0, 0.5)");
    o.barycentric_tolerance = -1e-3;
    BUILD_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "barycentric_tolerance");
    o.barycentric_tolerance = (double)NAN;
    BUILD_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "barycentric_tolerance");
    o = lm_param_options_default();
    o.max_abs_d = -1.0;
    BUILD_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->max_abs_d is -1: must be finite and > 0");
    o.max_abs_d = (double)NAN;
    BUILD_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "max_abs_d");
    o.max_abs_d = (double)INFINITY;
    BUILD_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "max_abs_d");
    o = lm_param_options_default();
    o.num_threads = LM_MAX_THREADS + 1;
    BUILD_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "num_threads");
    o = lm_param_options_default();
    o.reserved0 = 1;
    BUILD_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "reserved");
    o = lm_param_options_default();
    o.reserved1 = 7;
    BUILD_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "reserved");
    /* Options size: too small, not a multiple of 4, from a newer header. */
    o = lm_param_options_default();
    o.size = 0;
    BUILD_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "lm_param_build: options->size is 0");
    o.size = 16;
    BUILD_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->size is 16");
    memset(&big, 0, sizeof big);
    big.o = lm_param_options_default();
    big.o.size = (uint32_t)sizeof(LmParamOptions) + 2;
    BUILD_FAILS(&big.o, LM_STATUS_INVALID_ARGUMENT, "options->size");
    big.o.size = (uint32_t)sizeof(LmParamOptions) + 8;
    BUILD_FAILS(&big.o, LM_STATUS_UNSUPPORTED, "newer");
    /* Report size. */
    FILL_REPORT(r);
    r.size = 0;
    CHECK_STATUS(lm_param_build(control, detail, NULL, &out, &r), LM_STATUS_INVALID_ARGUMENT, "out_report->size is 0");
    CHECK(out == LM_SENTINEL_PARAM);

    /* Check: a detail with another vertex count, bad options, NULLs. */
    CHECK_FAILS(other, NULL, LM_STATUS_INVALID_ARGUMENT,
                "lm_param_check: the detail mesh has 258 vertices; the parameterisation maps 1026 points");
    CHECK_FAILS(control, NULL, LM_STATUS_INVALID_ARGUMENT, "18 vertices");
    {
        uint8_t flags[4096];
        memset(flags, 0xCD, sizeof flags);
        CHECK_STATUS(lm_param_check_triangles(param, other, NULL, flags, sizeof flags), LM_STATUS_INVALID_ARGUMENT,
                     "lm_param_check_triangles: the detail mesh has 258 vertices");
        CHECK(all_bytes(flags, sizeof flags, 0xCD));
    }
    co = lm_param_check_options_default();
    co.fold_samples = (uint64_t)LM_PARAM_MAX_FOLD_SAMPLES + 1;
    CHECK_FAILS(detail, &co, LM_STATUS_INVALID_ARGUMENT, "at most 4294967296 fold samples");
    co.fold_samples = UINT64_MAX;
    CHECK_FAILS(detail, &co, LM_STATUS_INVALID_ARGUMENT, "fold samples");
    co = lm_param_check_options_default();
    co.num_threads = LM_MAX_THREADS + 1;
    CHECK_FAILS(detail, &co, LM_STATUS_INVALID_ARGUMENT, "num_threads");
    co = lm_param_check_options_default();
    co.reserved1 = 1;
    CHECK_FAILS(detail, &co, LM_STATUS_INVALID_ARGUMENT, "reserved");
    co = lm_param_check_options_default();
    co.size = 12;
    CHECK_FAILS(detail, &co, LM_STATUS_INVALID_ARGUMENT, "options->size is 12");
    CHECK_FAILS(NULL, NULL, LM_STATUS_NULL_ARGUMENT, "lm_param_check: detail is NULL");
    FILL_REPORT(cr);
    CHECK_STATUS(lm_param_check(NULL, detail, NULL, &cr), LM_STATUS_NULL_ARGUMENT, "lm_param_check: param is NULL");
    CHECK_STATUS(lm_param_check(param, detail, NULL, NULL), LM_STATUS_NULL_ARGUMENT, "out_report is NULL");
    CHECK(REPORT_UNTOUCHED(cr));
#undef BUILD_FAILS
#undef CHECK_FAILS
    lm_mesh_destroy(other);
}

static void test_progress_threads_lifetimes(void) {
    LmMesh *c = sphere(2, NULL), *d = sphere(40, bumpy); /* 6402 points: several work chunks */
    LmParamOptions o = lm_param_options_default();
    LmParamCheckOptions co = lm_param_check_options_default();
    LmParamReport r, plain_report;
    LmParamCheckReport cr, c1, c2, c0;
    LmParam *plain = NULL, *t1 = NULL, *t2 = NULL, *withp = NULL, *out = LM_SENTINEL_PARAM;
    static Recorder rec;
    Arrays a, b;
    double build_ms;
    CHECK(c != NULL && d != NULL);
    CHECK_EQ_U64(lm_mesh_vertex_count(d), 6402);

    FILL_REPORT(plain_report);
    CHECK_OK(lm_param_build(c, d, &o, &plain, &plain_report));
    a = arrays_of(plain);

    /* Thread counts do not change anything. */
    o.num_threads = 1;
    CHECK_OK(lm_param_build(c, d, &o, &t1, NULL));
    o.num_threads = 2;
    CHECK_OK(lm_param_build(c, d, &o, &t2, NULL));
    b = arrays_of(t1);
    CHECK(arrays_equal(&a, &b));
    arrays_free(&b);
    b = arrays_of(t2);
    CHECK(arrays_equal(&a, &b));
    arrays_free(&b);
    co.fold_samples = 10000;
    co.num_threads = 1;
    FILL_REPORT(c1);
    CHECK_OK(lm_param_check(plain, d, &co, &c1));
    co.num_threads = 2;
    FILL_REPORT(c2);
    CHECK_OK(lm_param_check(plain, d, &co, &c2));
    co.num_threads = 0;
    FILL_REPORT(c0);
    CHECK_OK(lm_param_check(plain, d, &co, &c0));
    CHECK(memcmp(&c1, &c2, sizeof c1) == 0 && memcmp(&c1, &c0, sizeof c1) == 0);
    CHECK_EQ_U64(c1.violations, 0);
    CHECK(c1.fold_exactly_once_fraction == 1.0);

    /* Progress: monotone, ends at 1.0, `user` passed through, result unchanged. */
    recorder_init(&rec);
    o.num_threads = 0;
    o.progress = record_progress;
    o.progress_user = &rec;
    FILL_REPORT(r);
    build_ms = lm_test_now_ms();
    CHECK_OK(lm_param_build(c, d, &o, &withp, &r));
    build_ms = lm_test_now_ms() - build_ms;
    CHECK(memcmp(&r, &plain_report, sizeof r) == 0);
    b = arrays_of(withp);
    CHECK(arrays_equal(&a, &b));
    arrays_free(&b);
    CHECK_EQ_U64(rec.wrong_user, 0);
    CHECK(rec.calls >= 2 && rec.calls <= LM_MAX_PROGRESS_CALLS(build_ms));
    CHECK(recorder_monotone_ending_at_one(&rec));
    printf("build progress: %d calls\n", rec.calls);

    /* Cancel during the work and on the final 1.0: CANCELLED, outputs untouched. */
    recorder_init(&rec);
    rec.cancel_above = 0.1f;
    FILL_REPORT(r);
    CHECK_STATUS(lm_param_build(c, d, &o, &out, &r), LM_STATUS_CANCELLED, "lm_param_build: cancelled");
    CHECK(REPORT_UNTOUCHED(r));
    CHECK(out == LM_SENTINEL_PARAM);
    CHECK(rec.cancelled);
    CHECK_EQ_U64(rec.calls_after_cancel, 0);
    recorder_init(&rec);
    rec.cancel_at_one = 1;
    o.num_threads = 1;
    FILL_REPORT(r);
    CHECK_STATUS(lm_param_build(c, d, &o, &out, &r), LM_STATUS_CANCELLED, "cancel");
    CHECK(REPORT_UNTOUCHED(r));
    CHECK(out == LM_SENTINEL_PARAM);
    CHECK(rec.calls > 0 && rec.fractions[rec.calls - 1] == 1.0f);
    {
        size_t nv = lm_mesh_vertex_count(d);
        float *x = positions_of(d);
        recorder_init(&rec);
        rec.cancel_at_one = 1;
        CHECK(x != NULL);
        CHECK_STATUS(lm_param_build_points(c, x, nv, 0, &o, &out, NULL), LM_STATUS_CANCELLED,
                     "lm_param_build_points: cancel");
        CHECK(out == LM_SENTINEL_PARAM);
        free(x);
    }

    /* Check with progress, then cancelled. */
    recorder_init(&rec);
    co.progress = record_progress;
    co.progress_user = &rec;
    FILL_REPORT(cr);
    CHECK_OK(lm_param_check(plain, d, &co, &cr));
    CHECK(memcmp(&cr, &c1, sizeof cr) == 0);
    CHECK(recorder_monotone_ending_at_one(&rec));
    recorder_init(&rec);
    rec.cancel_above = 0.2f;
    FILL_REPORT(cr);
    CHECK_STATUS(lm_param_check(plain, d, &co, &cr), LM_STATUS_CANCELLED, "lm_param_check: cancel");
    CHECK(REPORT_UNTOUCHED(cr));
    CHECK_EQ_U64(rec.calls_after_cancel, 0);
    recorder_init(&rec);
    rec.cancel_at_one = 1;
    {
        size_t nt = lm_mesh_triangle_count(d);
        uint8_t *flags = (uint8_t *)malloc(nt);
        CHECK(flags != NULL);
        memset(flags, 0xCD, nt);
        CHECK_STATUS(lm_param_check_triangles(plain, d, &co, flags, nt), LM_STATUS_CANCELLED, "cancel");
        CHECK(all_bytes(flags, nt, 0xCD));
        free(flags);
    }

    /* The parameterisation outlives the meshes it was built from. */
    lm_mesh_destroy(c);
    lm_mesh_destroy(d);
    {
        LmMesh *kept = NULL;
        size_t n = lm_param_point_count(plain);
        float *pos = (float *)malloc(3 * n * sizeof(float));
        CHECK(pos != NULL);
        CHECK_OK(lm_param_control(plain, &kept));
        CHECK_OK(lm_param_rebuild(plain, kept, pos, 3 * n));
        CHECK(isfinite(pos[0]) && isfinite(pos[3 * n - 1]));
        lm_mesh_destroy(kept);
        free(pos);
    }
    arrays_free(&a);
    lm_param_destroy(plain);
    lm_param_destroy(t1);
    lm_param_destroy(t2);
    lm_param_destroy(withp);
}

int main(void) {
    test_constants_and_defaults();
    test_fixtures();
    if (control == NULL || detail == NULL) return test_summary();
    test_build_and_report();
    if (param == NULL) return test_summary();
    test_copy();
    test_rebuild_and_control();
    test_check();
    test_check_flags();
    test_save_load();
    test_build_points();
    test_bad_arguments();
    test_progress_threads_lifetimes();
    lm_param_destroy(param);
    lm_mesh_destroy(control);
    lm_mesh_destroy(detail);
    return test_summary();
}
