/*
 * C ABI tests of lm_simplify_injective (control-mesh generation by injective edge collapse):
 * defaults and layout, a closed bumpy sphere simplified to a target (report against the
 * returned handles, the independent lm_param_check, lm_param_build on the result), out_param
 * and out_report NULL, a short report, determinism across thread counts, the unconstrained
 * flag, the error limit, locked vertices and edges, boundary preservation on an open grid,
 * every invalid argument with its status (outputs untouched), progress and cancellation.
 *
 * Meshes: an octahedron whose faces are subdivided into n^2 triangles each, welded, pushed
 * onto a bumpy sphere (n = 12: 578 vertices, 1152 triangles); bumpy (n+1)^2 grids.
 */
#include "shapes.h"

#define MAX_CALLS 4096

/* ---------------------------------------------------------------------------------------- */
/* Meshes                                                                                   */

static double grid_bump(double x, double y) {
    return 0.05 * sin(3.0 * x) * cos(2.0 * y + 0.5);
}


/* The index of the vertex of `m` (positions `p`) at exactly `x`, or -1. */
static long find_vertex(const float *p, size_t nv, const float *x) {
    size_t i;
    for (i = 0; i < nv; i++) {
        if (memcmp(p + 3 * i, x, 3 * sizeof(float)) == 0) return (long)i;
    }
    return -1;
}

/* 1 if some triangle of `t` (nt triangles) has both vertices a and b. */
static int has_edge(const uint32_t *t, size_t nt, uint32_t a, uint32_t b) {
    size_t i;
    for (i = 0; i < nt; i++) {
        int ha = t[3 * i] == a || t[3 * i + 1] == a || t[3 * i + 2] == a;
        int hb = t[3 * i] == b || t[3 * i + 1] == b || t[3 * i + 2] == b;
        if (ha && hb) return 1;
    }
    return 0;
}

static LmTopologyReport topology_of(const LmMesh *m) {
    LmTopologyReport r;
    memset(&r, 0, sizeof r);
    r.size = (uint32_t)sizeof r;
    if (lm_mesh_topology(m, &r) != LM_STATUS_OK) r.diagonal = -1.0;
    return r;
}

/* A report with its measured times zeroed, for comparisons. */
static LmSimplifyReport untimed(LmSimplifyReport r) {
    r.seconds_setup = r.seconds_collapse = r.seconds_check = r.seconds_metro = r.seconds_total = 0.0;
    return r;
}

static char param_sentinel_byte;
#define LM_SENTINEL_PARAM ((LmParam *)(void *)&param_sentinel_byte)

/* ---------------------------------------------------------------------------------------- */
/* Progress                                                                                 */

#include "recorder.h"

/* ---------------------------------------------------------------------------------------- */
/* Shared fixtures                                                                          */

#define SPHERE_N 12
#define NV 578  /* 4 n^2 + 2 */
#define NT 1152 /* 8 n^2 */
#define TARGET 120
#define RIDGE_N 32 /* 1089 vertices, 2048 triangles */

static LmMesh *input;       /* bumpy sphere, n = SPHERE_N: NV vertices, NT triangles */
static LmMesh *control;     /* input simplified to TARGET triangles, injective, defaults */
static LmParam *param;      /* input's vertices over control */
static LmSimplifyReport report;
static double input_diag;

static LmSimplifyOptions target_options(uint64_t target) {
    LmSimplifyOptions o = lm_simplify_options_default();
    o.target_triangles = target;
    return o;
}

static void test_defaults_and_layout(void) {
    LmSimplifyOptions o = lm_simplify_options_default();
    CHECK(LM_SIMPLIFY_UNCONSTRAINED == 1 && LM_SIMPLIFY_PRESERVE_BOUNDARY == 2 && LM_SIMPLIFY_NO_METRO == 4);
    CHECK(LM_SIMPLIFY_STOP_TARGET_REACHED == 0 && LM_SIMPLIFY_STOP_MAX_ERROR == 1 && LM_SIMPLIFY_STOP_BLOCKED == 2);
    CHECK_EQ_U64(o.size, sizeof(LmSimplifyOptions));
    CHECK_EQ_U64(o.flags, 0);
    CHECK_EQ_U64(o.target_triangles, 0);
    CHECK(o.max_error == 0.0 && o.max_error_relative == 0.0 && o.max_abs_d == 0.0);
    CHECK(o.max_normal_deviation_degrees == 90.0);
    CHECK(o.min_triangle_quality == 0.02);
    CHECK(o.barycentric_tolerance == 1e-9);
    CHECK_EQ_U64(o.fold_samples, 100000);
    CHECK_EQ_U64(o.metro_face_samples, 0);
    CHECK(o.locked_vertices == NULL && o.locked_vertex_count == 0);
    CHECK(o.locked_edges == NULL && o.locked_edge_count == 0);
    CHECK_EQ_U64(o.num_threads, 0);
    CHECK_EQ_U64(o.reserved0, 0);
    CHECK(o.fold_guard == 1.0); /* the fold guard is on by default */
    /* Layout: size first, 8-byte fields aligned, pointer-sized fields at the end. */
    CHECK_EQ_U64(offsetof(LmSimplifyOptions, size), 0);
    CHECK_EQ_U64(offsetof(LmSimplifyOptions, flags), 4);
    CHECK_EQ_U64(offsetof(LmSimplifyOptions, target_triangles), 8);
    CHECK_EQ_U64(offsetof(LmSimplifyOptions, metro_face_samples), 72);
    CHECK_EQ_U64(offsetof(LmSimplifyOptions, locked_vertices), 80);
    /* Fields added after the first version go at the end. */
    CHECK_EQ_U64(offsetof(LmSimplifyOptions, fold_guard), 120);
    CHECK_EQ_U64(sizeof(LmSimplifyOptions), 128);
    CHECK_EQ_U64(offsetof(LmSimplifyReport, rejected_fold), sizeof(LmSimplifyReport) - 8);
    CHECK_EQ_U64(offsetof(LmSimplifyReport, size), 0);
    CHECK_EQ_U64(offsetof(LmSimplifyReport, stop_reason), 4);
    CHECK_EQ_U64(offsetof(LmSimplifyReport, input_vertices), 8);
    CHECK_EQ_U64(sizeof(LmSimplifyReport) % 8, 0);
}

static void test_fixtures(void) {
    LmTopologyReport t;
    input = sphere(SPHERE_N, bumpy);
    CHECK(input != NULL);
    if (input == NULL) return;
    CHECK_EQ_U64(lm_mesh_vertex_count(input), NV);
    CHECK_EQ_U64(lm_mesh_triangle_count(input), NT);
    t = topology_of(input);
    CHECK_EQ_I64(t.genus, 0);
    CHECK_EQ_U64(t.boundary_edges, 0);
    input_diag = t.diagonal;
}

/* The main case: the sphere to TARGET triangles, injective, every output checked. */
static void test_injective_to_target(void) {
    LmSimplifyOptions o = target_options(TARGET);
    LmParamReport pr;
    LmParamCheckReport cr;
    LmParamCheckOptions co = lm_param_check_options_default();
    LmTopologyReport t;
    float *before = positions_of(input);
    uint32_t *before_t = triangles_of(input);
    size_t nv, nt;

    FILL_REPORT(report);
    CHECK_OK(lm_simplify_injective(input, &o, NULL, NULL, &control, &param, &report));
    if (control == NULL || param == NULL) {
        free(before);
        free(before_t);
        return;
    }
    nv = lm_mesh_vertex_count(control);
    nt = lm_mesh_triangle_count(control);
    printf("injective: %llu -> %llu triangles (%llu vertices), %llu collapses applied of %llu tried, rejected %llu "
           "(topology %llu, flip %llu, quality %llu, lock %llu, unmappable %llu, eq10 %llu, mapped_flip %llu); "
           "violations %llu, mapped %.6f, fold once %.6f, hausdorff %.3g of the diagonal, %.3f s\n",
           (unsigned long long)report.input_triangles, (unsigned long long)report.triangles,
           (unsigned long long)report.vertices, (unsigned long long)report.collapses_applied,
           (unsigned long long)report.collapses_tried, (unsigned long long)report.rejected_total,
           (unsigned long long)report.rejected_topology, (unsigned long long)report.rejected_flip,
           (unsigned long long)report.rejected_quality, (unsigned long long)report.rejected_lock,
           (unsigned long long)report.rejected_unmappable, (unsigned long long)report.rejected_eq10,
           (unsigned long long)report.rejected_mapped_flip, (unsigned long long)report.violations,
           report.mapped_fraction, report.fold_exactly_once_fraction, report.metro_hausdorff / report.metro_diagonal,
           report.seconds_total);

    /* The report against the handles. */
    CHECK_EQ_U64(report.size, sizeof report);
    CHECK_EQ_U64(report.input_vertices, NV);
    CHECK_EQ_U64(report.input_triangles, NT);
    CHECK_EQ_U64(report.vertices, nv);
    CHECK_EQ_U64(report.triangles, nt);
    CHECK_EQ_U64(report.target_triangles, TARGET);
    CHECK(nt <= TARGET && nt >= TARGET - 2);
    CHECK_EQ_U64(report.target_reached, 1);
    CHECK_EQ_U64(report.stop_reason, LM_SIMPLIFY_STOP_TARGET_REACHED);
    CHECK(report.collapses_applied > 0);
    CHECK(report.collapses_tried >= report.collapses_applied + report.rejected_total);
    CHECK_EQ_U64(report.rejected_total, report.rejected_topology + report.rejected_flip + report.rejected_quality +
                                            report.rejected_lock + report.rejected_unmappable + report.rejected_eq10 +
                                            report.rejected_mapped_flip + report.rejected_fold);
    CHECK_EQ_U64(report.rejected_lock, 0);
    CHECK_EQ_U64(report.rejected_fold, 0);
    CHECK_EQ_U64(report.initial_violations, 0);
    CHECK(report.max_collapse_error > 0.0 && isfinite(report.max_collapse_error));
    /* Closed genus 0 stays closed genus 0: V = F / 2 + 2. */
    CHECK_EQ_U64(nv, nt / 2 + 2);
    t = topology_of(control);
    CHECK_EQ_I64(t.genus, 0);
    CHECK_EQ_U64(t.boundary_edges, 0);
    CHECK_EQ_U64(t.non_manifold_edges, 0);
    CHECK_EQ_U64(t.consistently_oriented, 1);

    /* The guarantees, as the report states them. */
    CHECK_EQ_U64(report.points, NV);
    CHECK_EQ_U64(report.mapped, NV);
    CHECK_EQ_U64(report.outside, 0);
    CHECK(report.mapped_fraction == 1.0);
    CHECK_EQ_U64(report.check_triangles, NT);
    CHECK_EQ_U64(report.violations, 0);
    CHECK_EQ_U64(report.eq10_violations, 0);
    CHECK_EQ_U64(report.flipped, 0);
    CHECK_EQ_U64(report.triangles_with_unmapped_vertex, 0);
    CHECK_EQ_U64(report.fold_samples, 100000);
    CHECK_EQ_U64(report.fold_exactly_once + report.fold_none + report.fold_multiple, report.fold_samples);
    CHECK(report.fold_exactly_once_fraction == 1.0);
    CHECK(report.fold_none_fraction == 0.0 && report.fold_multiple_fraction == 0.0);
    CHECK(report.roundtrip_max_error >= 0.0 && report.roundtrip_max_error < 1e-4 * input_diag);

    /* Metro: computed, consistent, small on a smooth sphere. */
    CHECK_EQ_U64(report.metro_computed, 1);
    CHECK_NEAR(report.metro_diagonal, input_diag, 1e-9 * input_diag);
    CHECK(report.metro_forward.samples > 0 && report.metro_backward.samples > 0);
    CHECK(report.metro_hausdorff ==
          (report.metro_forward.max > report.metro_backward.max ? report.metro_forward.max : report.metro_backward.max));
    CHECK(report.metro_forward.mean <= report.metro_forward.rms && report.metro_forward.rms <= report.metro_forward.max);
    CHECK(report.metro_hausdorff > 0.0 && report.metro_hausdorff < 0.05 * input_diag);
    CHECK(report.seconds_total >= report.seconds_collapse && report.seconds_collapse >= 0.0);
    CHECK(report.seconds_setup >= 0.0 && report.seconds_check >= 0.0 && report.seconds_metro >= 0.0);

    /* The parameterisation: one point per input vertex, its control equals out_control. */
    CHECK_EQ_U64(lm_param_point_count(param), lm_mesh_vertex_count(input));
    memset(&pr, 0, sizeof pr);
    pr.size = (uint32_t)sizeof pr;
    CHECK_OK(lm_param_report(param, &pr));
    CHECK_EQ_U64(pr.points, NV);
    CHECK_EQ_U64(pr.mapped, NV);
    CHECK_NEAR(pr.max_abs_d_limit, input_diag, 1e-9 * input_diag); /* default envelope: the input's diagonal */
    {
        LmMesh *stored = NULL;
        CHECK_OK(lm_param_control(param, &stored));
        CHECK(same_geometry(stored, control));
        lm_mesh_destroy(stored);
    }

    /* The independent check agrees: 0 violations, fold test exactly once everywhere. */
    FILL_REPORT(cr);
    CHECK_OK(lm_param_check(param, input, &co, &cr));
    CHECK_EQ_U64(cr.triangles, NT);
    CHECK_EQ_U64(cr.violations, 0);
    CHECK_EQ_U64(cr.triangles_with_unmapped_vertex, 0);
    CHECK(cr.fold_exactly_once_fraction == 1.0);
    CHECK_EQ_U64(cr.eq10_violations, report.eq10_violations);
    CHECK_EQ_U64(cr.flipped, report.flipped);
    CHECK(cr.roundtrip_max_error == report.roundtrip_max_error);

    /* lm_param_build of the control over the input, with the same envelope, gives the same
     * parameterisation, bit for bit. */
    {
        LmParamOptions po = lm_param_options_default();
        LmParam *rebuilt = NULL;
        Arrays a = arrays_of(param), b;
        po.max_abs_d = pr.max_abs_d_limit;
        CHECK_OK(lm_param_build(control, input, &po, &rebuilt, NULL));
        b = arrays_of(rebuilt);
        CHECK(a.n == NV && arrays_equal(&a, &b));
        arrays_free(&a);
        arrays_free(&b);
        lm_param_destroy(rebuilt);
    }

    /* The input is untouched. */
    CHECK(before != NULL && before_t != NULL);
    if (before && before_t) {
        float *after = positions_of(input);
        uint32_t *after_t = triangles_of(input);
        CHECK(after && memcmp(before, after, NV * 3 * sizeof(float)) == 0);
        CHECK(after_t && memcmp(before_t, after_t, NT * 3 * sizeof(uint32_t)) == 0);
        free(after);
        free(after_t);
    }
    free(before);
    free(before_t);
}

/* out_param and out_report may be NULL; thread counts and a progress callback do not change
 * anything; progress is monotone and ends at exactly 1.0; a short report gets its first bytes. */
static void test_optional_outputs_threads_progress(void) {
    LmSimplifyOptions o = target_options(TARGET);
    LmMesh *c1 = NULL, *c2 = NULL, *tiny = make_grid(4, grid_bump, 0.0), *c3 = NULL;
    LmParam *p2 = NULL;
    LmSimplifyReport r2;
    static Recorder rec;
    struct {
        LmSimplifyReport r;
        unsigned char guard[8];
    } shortr;

    /* One thread, no parameterisation, no report. */
    o.num_threads = 1;
    CHECK_OK(lm_simplify_injective(input, &o, NULL, NULL, &c1, NULL, NULL));
    CHECK(same_geometry(c1, control));

    /* Two threads with progress: the same outputs and report. */
    o.num_threads = 2;
    recorder_init(&rec);
    FILL_REPORT(r2);
    CHECK_OK(lm_simplify_injective(input, &o, record_progress, &rec, &c2, &p2, &r2));
    CHECK(same_geometry(c2, control));
    {
        Arrays a = arrays_of(param), b = arrays_of(p2);
        CHECK(arrays_equal(&a, &b));
        arrays_free(&a);
        arrays_free(&b);
    }
    {
        LmSimplifyReport x = untimed(report), y = untimed(r2);
        CHECK(memcmp(&x, &y, sizeof x) == 0);
    }
    CHECK_EQ_U64(rec.wrong_user, 0);
    CHECK(rec.calls >= 2);
    CHECK(recorder_monotone_ending_at_one(&rec));
    printf("progress: %d calls\n", rec.calls);

    /* A caller that knows only the first 16 bytes of the report (a small mesh suffices). */
    CHECK(tiny != NULL);
    o = target_options(8);
    o.fold_guard = 0.0; /* the guard stops this small mesh above 8 */
    memset(&shortr, 0xAB, sizeof shortr);
    shortr.r.size = 16;
    CHECK_OK(lm_simplify_injective(tiny, &o, NULL, NULL, &c3, NULL, &shortr.r));
    CHECK_EQ_U64(shortr.r.size, 16);
    CHECK_EQ_U64(shortr.r.stop_reason, LM_SIMPLIFY_STOP_TARGET_REACHED);
    CHECK_EQ_U64(shortr.r.input_vertices, 25);
    CHECK(all_bytes((const unsigned char *)&shortr + 16, sizeof shortr - 16, 0xAB));
    lm_mesh_destroy(c1);
    lm_mesh_destroy(c2);
    lm_mesh_destroy(c3);
    lm_mesh_destroy(tiny);
    lm_param_destroy(p2);
}

/* A grid with a narrow ridge along x = 0.5: plain QEM folds the ridge's flanks over, so the
 * constraint has work to do. */
static double ridge(double x, double y) {
    double d = (x - 0.5) / 0.03;
    (void)y;
    return 0.3 * exp(-d * d);
}

/* LM_SIMPLIFY_UNCONSTRAINED: plain QEM through the same code. On the ridge grid the injective
 * run rejects collapses for injectivity and ends with 0 violations; the unconstrained run never
 * rejects for injectivity and its result has violations, which the report's check measures. */
static void test_unconstrained(void) {
    LmMesh *grid = make_grid(RIDGE_N, ridge, 0.0), *ci = NULL, *cu = NULL;
    LmParam *pu = NULL;
    LmSimplifyOptions o = target_options(20);
    LmSimplifyReport ri, ru;
    CHECK(grid != NULL);
    if (grid == NULL) return;
    o.fold_guard = 0.0; /* eq 10 and the orientation test alone: the guard stops above 20 here */
    o.flags = LM_SIMPLIFY_NO_METRO;
    o.fold_samples = 0;
    FILL_REPORT(ri);
    CHECK_OK(lm_simplify_injective(grid, &o, NULL, NULL, &ci, NULL, &ri));
    o.flags = LM_SIMPLIFY_UNCONSTRAINED | LM_SIMPLIFY_NO_METRO;
    FILL_REPORT(ru);
    CHECK_OK(lm_simplify_injective(grid, &o, NULL, NULL, &cu, &pu, &ru));
    if (ci == NULL || cu == NULL) goto done;
    printf("ridge to 20, injective: %llu triangles, violations %llu, rejected for injectivity %llu "
           "(unmappable %llu, eq10 %llu, mapped_flip %llu)\n",
           (unsigned long long)ri.triangles, (unsigned long long)ri.violations,
           (unsigned long long)(ri.rejected_unmappable + ri.rejected_eq10 + ri.rejected_mapped_flip),
           (unsigned long long)ri.rejected_unmappable, (unsigned long long)ri.rejected_eq10,
           (unsigned long long)ri.rejected_mapped_flip);
    printf("ridge to 20, unconstrained: %llu triangles, violations %llu (eq10 %llu, flipped %llu, unmapped-vertex "
           "%llu), mapped %.4f\n",
           (unsigned long long)ru.triangles, (unsigned long long)ru.violations,
           (unsigned long long)ru.eq10_violations, (unsigned long long)ru.flipped,
           (unsigned long long)ru.triangles_with_unmapped_vertex, ru.mapped_fraction);
    CHECK_EQ_U64(ri.target_reached, 1);
    CHECK_EQ_U64(ri.violations, 0);
    CHECK(ri.mapped_fraction == 1.0);
    CHECK(ri.rejected_unmappable + ri.rejected_eq10 + ri.rejected_mapped_flip > 0);
    /* Where the constraint rejects, one thread gives the same result. */
    {
        LmMesh *c1 = NULL;
        LmSimplifyReport r1;
        o.flags = LM_SIMPLIFY_NO_METRO;
        o.num_threads = 1;
        FILL_REPORT(r1);
        CHECK_OK(lm_simplify_injective(grid, &o, NULL, NULL, &c1, NULL, &r1));
        CHECK(same_geometry(c1, ci));
        {
            LmSimplifyReport x = untimed(ri), y = untimed(r1);
            CHECK(memcmp(&x, &y, sizeof x) == 0);
        }
        lm_mesh_destroy(c1);
        o.num_threads = 0;
        o.flags = LM_SIMPLIFY_UNCONSTRAINED | LM_SIMPLIFY_NO_METRO;
    }
    CHECK_EQ_U64(ru.triangles, lm_mesh_triangle_count(cu));
    CHECK_EQ_U64(ru.vertices, lm_mesh_vertex_count(cu));
    CHECK(ru.triangles <= 20);
    CHECK_EQ_U64(ru.target_reached, 1);
    CHECK_EQ_U64(ru.rejected_unmappable, 0);
    CHECK_EQ_U64(ru.rejected_eq10, 0);
    CHECK_EQ_U64(ru.rejected_mapped_flip, 0);
    CHECK(ru.violations > 0);
    CHECK(ru.mapped_fraction < 1.0 && ru.outside > 0);
    CHECK_EQ_U64(ru.check_triangles, lm_mesh_triangle_count(grid));
    CHECK_EQ_U64(ru.points, lm_mesh_vertex_count(grid));
    CHECK_EQ_U64(lm_param_point_count(pu), lm_mesh_vertex_count(grid));
    /* The report's check is the independent check. */
    {
        LmParamCheckReport cr;
        LmParamCheckOptions co = lm_param_check_options_default();
        co.fold_samples = 0;
        FILL_REPORT(cr);
        CHECK_OK(lm_param_check(pu, grid, &co, &cr));
        CHECK_EQ_U64(cr.violations, ru.violations);
        CHECK_EQ_U64(cr.triangles_with_unmapped_vertex, ru.triangles_with_unmapped_vertex);
    }
    /* NO_METRO and fold_samples 0: those parts are skipped and zero. */
    CHECK_EQ_U64(ru.metro_computed, 0);
    CHECK(ru.metro_hausdorff == 0.0 && ru.metro_diagonal == 0.0);
    CHECK(ru.metro_forward.samples == 0 && ru.metro_backward.samples == 0);
    CHECK_EQ_U64(ru.fold_samples, 0);
    CHECK(ru.fold_exactly_once_fraction == 0.0);
done:
    lm_mesh_destroy(ci);
    lm_mesh_destroy(cu);
    lm_param_destroy(pu);
    lm_mesh_destroy(grid);
}

/* A target the constraint cannot reach: LM_STATUS_OK with the smallest injective mesh reached,
 * stop_reason BLOCKED, and the reasons counted. */
static void test_blocked(void) {
    LmMesh *grid = make_grid(RIDGE_N, ridge, 0.0), *c = NULL;
    LmSimplifyOptions o = target_options(8);
    LmSimplifyReport r;
    CHECK(grid != NULL);
    if (grid == NULL) return;
    o.fold_guard = 0.0;
    o.flags = LM_SIMPLIFY_NO_METRO;
    o.fold_samples = 0;
    FILL_REPORT(r);
    CHECK_OK(lm_simplify_injective(grid, &o, NULL, NULL, &c, NULL, &r));
    if (c != NULL) {
        printf("ridge to 8, injective: stopped at %llu triangles, stop %u, rejected %llu (topology %llu, flip %llu, "
               "quality %llu, unmappable %llu, eq10 %llu, mapped_flip %llu)\n",
               (unsigned long long)r.triangles, (unsigned)r.stop_reason, (unsigned long long)r.rejected_total,
               (unsigned long long)r.rejected_topology, (unsigned long long)r.rejected_flip,
               (unsigned long long)r.rejected_quality, (unsigned long long)r.rejected_unmappable,
               (unsigned long long)r.rejected_eq10, (unsigned long long)r.rejected_mapped_flip);
        CHECK_EQ_U64(r.stop_reason, LM_SIMPLIFY_STOP_BLOCKED);
        CHECK_EQ_U64(r.target_reached, 0);
        CHECK_EQ_U64(r.target_triangles, 8);
        CHECK(r.triangles > 8);
        CHECK_EQ_U64(r.triangles, lm_mesh_triangle_count(c));
        CHECK(r.rejected_unmappable + r.rejected_eq10 + r.rejected_mapped_flip > 0);
        CHECK_EQ_U64(r.violations, 0);
        CHECK(r.mapped_fraction == 1.0);
    }
    lm_mesh_destroy(c);
    c = NULL;
    {
        /* A caller of the first version: options and report both end before the fields added
           later (fold_guard, rejected_fold). The call gets the default guard (on, 1), as the
           guarded run below, and leaves the bytes beyond the caller's report size alone. */
        LmSimplifyReport old_r, g;
        LmSimplifyOptions old_o = o;
        LmMesh *g_c = NULL;
        old_o.size = (uint32_t)offsetof(LmSimplifyOptions, fold_guard);
        old_o.fold_guard = 5.0; /* beyond the caller's size: must be ignored */
        FILL_REPORT(old_r);
        old_r.size = (uint32_t)offsetof(LmSimplifyReport, rejected_fold);
        CHECK_OK(lm_simplify_injective(grid, &old_o, NULL, NULL, &c, NULL, &old_r));
        CHECK_EQ_U64(old_r.size, offsetof(LmSimplifyReport, rejected_fold));
        CHECK_EQ_U64(old_r.rejected_fold, 0xABABABABABABABABull);
        lm_mesh_destroy(c);
        c = NULL;
        /* The fold guard: refused collapses are counted, the total includes them. */
        o.fold_guard = 1.0;
        FILL_REPORT(g);
        CHECK_OK(lm_simplify_injective(grid, &o, NULL, NULL, &g_c, NULL, &g));
        printf("ridge to 8, fold guard 1: stopped at %llu triangles, rejected fold %llu of %llu\n",
               (unsigned long long)g.triangles, (unsigned long long)g.rejected_fold,
               (unsigned long long)g.rejected_total);
        CHECK_EQ_U64(g.rejected_total, g.rejected_topology + g.rejected_flip + g.rejected_quality + g.rejected_lock +
                                           g.rejected_unmappable + g.rejected_eq10 + g.rejected_mapped_flip +
                                           g.rejected_fold);
        CHECK_EQ_U64(g.violations, 0);
        CHECK(g.mapped_fraction == 1.0);
        CHECK_EQ_U64(old_r.triangles, g.triangles);
        lm_mesh_destroy(g_c);
    }
    lm_mesh_destroy(grid);
}

/* Only an error limit: stops before the first collapse above it. */
static void test_max_error(void) {
    LmSimplifyOptions o = lm_simplify_options_default();
    LmMesh *c = NULL;
    LmSimplifyReport r;
    o.max_error_relative = 0.002;
    o.flags = LM_SIMPLIFY_NO_METRO;
    o.fold_samples = 1000;
    FILL_REPORT(r);
    CHECK_OK(lm_simplify_injective(input, &o, NULL, NULL, &c, NULL, &r));
    if (c == NULL) return;
    printf("max_error_relative 0.002: %llu -> %llu triangles, stop %u\n", (unsigned long long)r.input_triangles,
           (unsigned long long)r.triangles, (unsigned)r.stop_reason);
    CHECK_EQ_U64(r.target_triangles, 0);
    CHECK_EQ_U64(r.target_reached, 0);
    CHECK(r.stop_reason == LM_SIMPLIFY_STOP_MAX_ERROR || r.stop_reason == LM_SIMPLIFY_STOP_BLOCKED);
    CHECK(r.triangles < NT && r.triangles > 4);
    CHECK(r.max_collapse_error <= 0.002 * input_diag);
    CHECK_EQ_U64(r.violations, 0);
    /* A tighter absolute limit as well: the smaller one wins, fewer collapses. */
    {
        LmMesh *c2 = NULL;
        LmSimplifyReport r2;
        o.max_error = 0.0005 * input_diag;
        FILL_REPORT(r2);
        CHECK_OK(lm_simplify_injective(input, &o, NULL, NULL, &c2, NULL, &r2));
        CHECK(r2.triangles >= r.triangles);
        CHECK(r2.max_collapse_error <= 0.0005 * input_diag);
        lm_mesh_destroy(c2);
    }
    lm_mesh_destroy(c);
}

/* Locked vertices survive unmoved; locked edges survive as edges between unmoved vertices. */
static void test_locks(void) {
    static const uint32_t locked_v[] = {0, 7, 100, 313, NV - 1, 7};
    uint32_t locked_e[4], copy_v[6], copy_e[4];
    LmSimplifyOptions o = target_options(TARGET);
    LmMesh *c = NULL;
    LmParam *p = NULL;
    LmSimplifyReport r;
    uint32_t *it = triangles_of(input);
    float *ip = positions_of(input);
    if (it == NULL || ip == NULL) {
        CHECK(0);
        free(it);
        free(ip);
        return;
    }
    /* Edges of triangles 10 and 700, the second one reversed. */
    locked_e[0] = it[30];
    locked_e[1] = it[31];
    locked_e[2] = it[3 * 700 + 2];
    locked_e[3] = it[3 * 700 + 1];
    memcpy(copy_v, locked_v, sizeof copy_v);
    memcpy(copy_e, locked_e, sizeof copy_e);
    o.locked_vertices = locked_v;
    o.locked_vertex_count = 6;
    o.locked_edges = locked_e;
    o.locked_edge_count = 2;
    FILL_REPORT(r);
    CHECK_OK(lm_simplify_injective(input, &o, NULL, NULL, &c, &p, &r));
    CHECK(memcmp(copy_v, locked_v, sizeof copy_v) == 0 && memcmp(copy_e, locked_e, sizeof copy_e) == 0);
    if (c != NULL) {
        size_t nv = lm_mesh_vertex_count(c), nt = lm_mesh_triangle_count(c), i;
        float *cp = positions_of(c);
        uint32_t *ct = triangles_of(c);
        printf("locks: %llu -> %llu triangles, rejected by lock %llu\n", (unsigned long long)r.input_triangles,
               (unsigned long long)r.triangles, (unsigned long long)r.rejected_lock);
        CHECK(cp != NULL && ct != NULL);
        CHECK_EQ_U64(r.violations, 0);
        CHECK(r.mapped_fraction == 1.0);
        CHECK(r.triangles <= TARGET);
        for (i = 0; cp && i < 6; i++) CHECK(find_vertex(cp, nv, ip + 3 * locked_v[i]) >= 0);
        for (i = 0; cp && ct && i < 2; i++) {
            long a = find_vertex(cp, nv, ip + 3 * locked_e[2 * i]), b = find_vertex(cp, nv, ip + 3 * locked_e[2 * i + 1]);
            CHECK(a >= 0 && b >= 0);
            if (a >= 0 && b >= 0) CHECK(has_edge(ct, nt, (uint32_t)a, (uint32_t)b));
        }
        free(cp);
        free(ct);
    }
    lm_mesh_destroy(c);
    lm_param_destroy(p);
    free(it);
    free(ip);
}

/* The boundary vertices of the (n+1)^2 grid `grid` missing (moved or gone) in `c`; -1 on error. */
static long missing_boundary(const LmMesh *grid, unsigned n, const LmMesh *c) {
    float *gp = positions_of(grid), *cp = positions_of(c);
    size_t nv = lm_mesh_vertex_count(c);
    unsigned i, j;
    long missing = 0;
    if (gp == NULL || cp == NULL) missing = -1;
    for (j = 0; missing >= 0 && j <= n; j++) {
        for (i = 0; i <= n; i++) {
            if ((i == 0 || j == 0 || i == n || j == n) && find_vertex(cp, nv, gp + 3 * ((size_t)j * (n + 1) + i)) < 0) {
                missing++;
            }
        }
    }
    free(gp);
    free(cp);
    return missing;
}

/* LM_SIMPLIFY_PRESERVE_BOUNDARY on an open grid: every boundary vertex stays where it is;
 * without the flag, boundary vertices are collapsed too. */
static void test_preserve_boundary(void) {
    const unsigned n = 16;
    LmMesh *grid = make_grid(n, grid_bump, 0.0), *c = NULL, *free_c = NULL;
    LmSimplifyOptions o = target_options(120);
    LmSimplifyReport r, rf;
    CHECK(grid != NULL);
    if (grid == NULL) return;
    o.flags = LM_SIMPLIFY_PRESERVE_BOUNDARY | LM_SIMPLIFY_NO_METRO;
    o.fold_samples = 10000;
    FILL_REPORT(r);
    CHECK_OK(lm_simplify_injective(grid, &o, NULL, NULL, &c, NULL, &r));
    o.flags = LM_SIMPLIFY_NO_METRO;
    FILL_REPORT(rf);
    CHECK_OK(lm_simplify_injective(grid, &o, NULL, NULL, &free_c, NULL, &rf));
    if (c != NULL && free_c != NULL) {
        LmTopologyReport tin = topology_of(grid), tout = topology_of(c);
        long kept_missing = missing_boundary(grid, n, c), free_missing = missing_boundary(grid, n, free_c);
        printf("preserve boundary: %llu -> %llu triangles, %ld of %u boundary vertices missing; without the flag "
               "%llu triangles, %ld missing\n",
               (unsigned long long)r.input_triangles, (unsigned long long)r.triangles, kept_missing, 4 * n,
               (unsigned long long)rf.triangles, free_missing);
        CHECK_EQ_I64(kept_missing, 0);
        CHECK(free_missing > 0);
        CHECK_EQ_U64(tout.boundary_loops, 1);
        CHECK_EQ_U64(tout.boundary_edges, tin.boundary_edges);
        CHECK(r.triangles <= 120);
        CHECK_EQ_U64(r.violations, 0);
        CHECK(r.mapped_fraction == 1.0);
        CHECK_EQ_U64(rf.violations, 0);
    }
    lm_mesh_destroy(free_c);
    lm_mesh_destroy(c);
    lm_mesh_destroy(grid);
}

/* ---------------------------------------------------------------------------------------- */
/* Invalid arguments: each with its status and message; no output written.                  */

static void test_bad_arguments(void) {
    LmMesh *out = LM_SENTINEL_MESH;
    LmParam *outp = LM_SENTINEL_PARAM;
    LmSimplifyReport r;
    LmSimplifyOptions o;
    uint32_t edges[4];
    uint32_t *it = triangles_of(input);
    static uint32_t storage[8];
    const uint32_t *misaligned = (const uint32_t *)(const void *)((const char *)storage + 2);
    union {
        LmSimplifyOptions o;
        unsigned char bytes[sizeof(LmSimplifyOptions) + 64];
    } big;
    CHECK(it != NULL);
    if (it == NULL) return;

#define FAILS(mesh_, opts, status, substr)                                                             \
    do {                                                                                               \
        FILL_REPORT(r);                                                                                \
        CHECK_STATUS(lm_simplify_injective((mesh_), (opts), NULL, NULL, &out, &outp, &r), status, substr); \
        CHECK(REPORT_UNTOUCHED(r));                                                                    \
        CHECK(out == LM_SENTINEL_MESH && outp == LM_SENTINEL_PARAM);                                   \
    } while (0)

    /* NULL handles and outputs. */
    o = target_options(TARGET);
    FAILS(NULL, &o, LM_STATUS_NULL_ARGUMENT, "lm_simplify_injective: mesh is NULL");
    FILL_REPORT(r);
    CHECK_STATUS(lm_simplify_injective(input, &o, NULL, NULL, NULL, &outp, &r), LM_STATUS_NULL_ARGUMENT,
                 "lm_simplify_injective: out_control is NULL");
    CHECK(REPORT_UNTOUCHED(r) && outp == LM_SENTINEL_PARAM);

    /* No stopping criterion: NULL options (the defaults set none) and explicit defaults. */
    FAILS(input, NULL, LM_STATUS_INVALID_ARGUMENT, "options is NULL, and the defaults set no stopping criterion");
    o = lm_simplify_options_default();
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->target_triangles is not set, nor is options->max_error");

    /* Limits coded as "0 = none" must otherwise be finite and > 0. */
    o = target_options(TARGET);
    o.max_error = -1.0;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->max_error is -1: must be finite and >= 0, or 0 for none");
    o.max_error = (double)NAN;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->max_error is NaN");
    o.max_error = (double)INFINITY;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->max_error is inf");
    o = target_options(TARGET);
    o.max_error_relative = -0.5;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->max_error_relative is -0.5");
    o = target_options(TARGET);
    o.max_abs_d = -2.0;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->max_abs_d is -2");
    o = target_options(TARGET);
    o.fold_guard = -1.0;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->fold_guard is -1: must be finite and > 0, or 0 for off");
    /* Plain QEM has no map to guard: the default guard is no error there, and refuses nothing. */
    o.fold_guard = 1.0;
    o.flags = LM_SIMPLIFY_UNCONSTRAINED | LM_SIMPLIFY_NO_METRO;
    {
        LmMesh *plain = NULL;
        LmSimplifyReport pr;
        FILL_REPORT(pr);
        CHECK_OK(lm_simplify_injective(input, &o, NULL, NULL, &plain, NULL, &pr));
        CHECK_EQ_U64(pr.rejected_fold, 0);
        lm_mesh_destroy(plain);
    }

    /* Ranges of the other options. */
    o = target_options(TARGET);
    o.min_triangle_quality = 1.0;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "min_triangle_quality");
    o.min_triangle_quality = -0.1;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "min_triangle_quality");
    o = target_options(TARGET);
    o.max_normal_deviation_degrees = (double)NAN;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "max_normal_deviation_degrees");
    o.max_normal_deviation_degrees = -1.0;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "max_normal_deviation_degrees");
    o = target_options(TARGET);
    o.barycentric_tolerance = 0.5;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "barycentric_tolerance");
    o = target_options(TARGET);
    o.fold_samples = (uint64_t)LM_PARAM_MAX_FOLD_SAMPLES + 1;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "fold samples");
    o = target_options(TARGET);
    o.metro_face_samples = (uint64_t)LM_METRO_MAX_SAMPLES + 1;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "samples");

    /* Flags, threads, reserved. */
    o = target_options(TARGET);
    o.flags = 8;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->flags has unknown bits 0x8");
    o.flags = LM_SIMPLIFY_UNCONSTRAINED | 0x100;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "unknown bits 0x100");
    o = target_options(TARGET);
    o.num_threads = LM_MAX_THREADS + 1;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "num_threads");
    o = target_options(TARGET);
    o.reserved0 = 3;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->reserved0 (3) must be 0");

    /* Options and report sizes. */
    o = target_options(TARGET);
    o.size = 0;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "lm_simplify_injective: options->size is 0");
    o.size = 24;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->size is 24");
    memset(&big, 0, sizeof big);
    big.o = target_options(TARGET);
    big.o.size = (uint32_t)sizeof(LmSimplifyOptions) + 2;
    FAILS(input, &big.o, LM_STATUS_INVALID_ARGUMENT, "options->size");
    big.o.size = (uint32_t)sizeof(LmSimplifyOptions) + 8;
    FAILS(input, &big.o, LM_STATUS_UNSUPPORTED, "newer");
    o = target_options(TARGET);
    FILL_REPORT(r);
    r.size = 2;
    CHECK_STATUS(lm_simplify_injective(input, &o, NULL, NULL, &out, &outp, &r), LM_STATUS_INVALID_ARGUMENT,
                 "out_report->size is 2");
    CHECK(r.size == 2 && all_bytes((const unsigned char *)&r + 4, sizeof r - 4, 0xAB));
    CHECK(out == LM_SENTINEL_MESH && outp == LM_SENTINEL_PARAM);

    /* Locked vertices: out of range, NULL with a count, misaligned. */
    {
        static const uint32_t bad_v[] = {3, NV};
        o = target_options(TARGET);
        o.locked_vertices = bad_v;
        o.locked_vertex_count = 2;
        FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT,
              "options->locked_vertices[1] is 578, out of range: the mesh has 578 vertices");
        o.locked_vertex_count = 1; /* only the valid one: accepted (checked in test_locks) */
        o.locked_vertices = NULL;
        FAILS(input, &o, LM_STATUS_NULL_ARGUMENT, "options->locked_vertices (with options->locked_vertex_count 1) is NULL");
        o.locked_vertices = misaligned;
        FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->locked_vertices is not 4-byte aligned");
        if ((uint64_t)SIZE_MAX > (uint64_t)UINT32_MAX) {
            o.locked_vertices = bad_v;
            o.locked_vertex_count = (size_t)UINT32_MAX + 1u;
            FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->locked_vertex_count 4294967296 exceeds the limit");
        }
    }

    /* Locked edges: not an edge, out of range, degenerate, NULL with a count, misaligned. */
    o = target_options(TARGET);
    edges[0] = it[0];
    edges[1] = it[1];
    edges[2] = it[0];
    edges[3] = NV - 1; /* far across the sphere from vertex it[0] */
    CHECK(!has_edge(it, NT, edges[2], edges[3]));
    o.locked_edges = edges;
    o.locked_edge_count = 2;
    {
        char msg[160];
        snprintf(msg, sizeof msg, "options->locked_edges[1] is (%u, 577): not an edge of the mesh", (unsigned)it[0]);
        FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, msg);
    }
    edges[3] = 5000;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "out of range: the mesh has 578 vertices");
    edges[3] = edges[2];
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "not an edge (both ends are the same vertex)");
    o.locked_edges = NULL;
    FAILS(input, &o, LM_STATUS_NULL_ARGUMENT, "options->locked_edges (with options->locked_edge_count 2) is NULL");
    o.locked_edges = misaligned;
    FAILS(input, &o, LM_STATUS_INVALID_ARGUMENT, "options->locked_edges is not 4-byte aligned");
    /* The caller's arrays are never written. */
    CHECK(edges[0] == it[0] && edges[1] == it[1] && edges[2] == it[0] && edges[3] == it[0]);
    CHECK(all_bytes(storage, sizeof storage, 0));
#undef FAILS
    free(it);
}

/* ---------------------------------------------------------------------------------------- */
/* Progress and cancellation                                                                */

static void test_cancel(void) {
    LmSimplifyOptions o = target_options(TARGET);
    LmMesh *out = LM_SENTINEL_MESH, *small = make_grid(8, grid_bump, 0.0);
    LmParam *outp = LM_SENTINEL_PARAM;
    LmSimplifyReport r;
    static Recorder rec;

    /* Cancel at the first call, during the work, and on the final 1.0: CANCELLED, outputs
     * untouched, no call after the cancel. */
    recorder_init(&rec);
    rec.cancel_above = -1.0f;
    FILL_REPORT(r);
    CHECK_STATUS(lm_simplify_injective(input, &o, record_progress, &rec, &out, &outp, &r), LM_STATUS_CANCELLED,
                 "lm_simplify_injective: cancel");
    CHECK(REPORT_UNTOUCHED(r) && out == LM_SENTINEL_MESH && outp == LM_SENTINEL_PARAM);
    CHECK_EQ_U64(rec.calls, 1);
    recorder_init(&rec);
    rec.cancel_above = 0.3f;
    FILL_REPORT(r);
    CHECK_STATUS(lm_simplify_injective(input, &o, record_progress, &rec, &out, &outp, &r), LM_STATUS_CANCELLED,
                 "cancel");
    CHECK(REPORT_UNTOUCHED(r) && out == LM_SENTINEL_MESH && outp == LM_SENTINEL_PARAM);
    CHECK(rec.cancelled);
    CHECK_EQ_U64(rec.calls_after_cancel, 0);
    /* On the final 1.0 (a smaller mesh: the whole run happens first). */
    CHECK(small != NULL);
    recorder_init(&rec);
    rec.cancel_at_one = 1;
    o = target_options(16);
    o.num_threads = 1;
    FILL_REPORT(r);
    CHECK_STATUS(lm_simplify_injective(small, &o, record_progress, &rec, &out, NULL, &r), LM_STATUS_CANCELLED,
                 "cancel");
    CHECK(REPORT_UNTOUCHED(r) && out == LM_SENTINEL_MESH);
    CHECK(rec.calls > 0 && rec.fractions[rec.calls - 1] == 1.0f);
    CHECK_EQ_U64(rec.calls_after_cancel, 0);
    lm_mesh_destroy(small);
}

int main(void) {
    test_defaults_and_layout();
    test_fixtures();
    if (input == NULL) return test_summary();
    test_injective_to_target();
    if (control != NULL && param != NULL) {
        test_optional_outputs_threads_progress();
    }
    test_unconstrained();
    test_blocked();
    test_max_error();
    test_locks();
    test_preserve_boundary();
    test_bad_arguments();
    test_cancel();
    /* The parameterisation outlives the input it was built from. */
    lm_mesh_destroy(input);
    if (param != NULL) {
        LmParamReport pr;
        memset(&pr, 0, sizeof pr);
        pr.size = (uint32_t)sizeof pr;
        CHECK_OK(lm_param_report(param, &pr));
        CHECK_EQ_U64(pr.points, NV);
    }
    lm_param_destroy(param);
    lm_mesh_destroy(control);
    return test_summary();
}
