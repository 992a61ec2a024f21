/*
 * C ABI tests of lm_fit and lm_fit_mesh (shape-constrained fitting of a template to captured
 * data): defaults and layout, a coarse template fitted to dense points of the same lumpy shape
 * rotated, scaled and moved (report against the handles and the applied transform), the same
 * through lm_fit_mesh, landmarks / excluded / fixed vertices, strided points with normals, an
 * unconverged fit (LM_STATUS_NOT_CONVERGED with the last iterate returned), determinism
 * across thread counts, every invalid argument with its status (outputs untouched), progress
 * and cancellation.
 *
 * Meshes: octahedra with every face split into n^2 triangles, on a lumpy sphere, stretched
 * into an ellipsoid: the template at n = 8 (258 vertices), the data at n = 40 (6402 points).
 */
#include "shapes.h"

#define MAX_CALLS 4096
#define TEMPLATE_N 8
#define NV 258 /* 4 n^2 + 2 */
#define NT 512 /* 8 n^2 */
#define DATA_N 40
#define NP 6402
#define PI 3.14159265358979323846

/* ---------------------------------------------------------------------------------------- */
/* Meshes                                                                                   */

static double lumpy(double x, double y, double z) {
    return 1.0 + 0.25 * sin(3.0 * x) * cos(2.0 * y) + 0.15 * sin(4.0 * z + 1.0);
}

/* A similarity: x -> scale * R x + t, R the rotation by `degrees` about the unit axis. */
typedef struct Xform {
    double scale, r[3][3], t[3];
} Xform;

static Xform xform(double degrees, double ax, double ay, double az, double scale, double tx, double ty, double tz) {
    Xform x;
    double len = sqrt(ax * ax + ay * ay + az * az), a = degrees * PI / 180.0, c = cos(a), s = sin(a), k = 1.0 - c;
    ax /= len;
    ay /= len;
    az /= len;
    x.scale = scale;
    x.r[0][0] = c + ax * ax * k;
    x.r[0][1] = ax * ay * k - az * s;
    x.r[0][2] = ax * az * k + ay * s;
    x.r[1][0] = ay * ax * k + az * s;
    x.r[1][1] = c + ay * ay * k;
    x.r[1][2] = ay * az * k - ax * s;
    x.r[2][0] = az * ax * k - ay * s;
    x.r[2][1] = az * ay * k + ax * s;
    x.r[2][2] = c + az * az * k;
    x.t[0] = tx;
    x.t[1] = ty;
    x.t[2] = tz;
    return x;
}

static void apply(const Xform *x, const float *p, float *out) {
    int i;
    double q[3];
    for (i = 0; i < 3; i++) {
        q[i] = x->scale * (x->r[i][0] * p[0] + x->r[i][1] * p[1] + x->r[i][2] * p[2]) + x->t[i];
    }
    for (i = 0; i < 3; i++) out[i] = (float)q[i];
}

/* The lumpy sphere at subdivision n stretched by (1.5, 1, 0.8), then moved by `x` (NULL =
 * not moved). NULL on failure. */
static LmMesh *shape(unsigned n, const Xform *x) {
    LmMesh *s = sphere(n, lumpy), *out = NULL;
    float *p = s ? positions_of(s) : NULL;
    uint32_t *t = s ? triangles_of(s) : NULL;
    size_t nv = s ? lm_mesh_vertex_count(s) : 0, i;
    if (p != NULL && t != NULL) {
        for (i = 0; i < nv; i++) {
            float q[3];
            p[3 * i] *= 1.5f;
            p[3 * i + 2] *= 0.8f;
            if (x != NULL) {
                apply(x, p + 3 * i, q);
                memcpy(p + 3 * i, q, sizeof q);
            }
        }
        if (lm_mesh_create(p, nv, 0, t, lm_mesh_triangle_count(s), &out) != LM_STATUS_OK) out = NULL;
    }
    free(p);
    free(t);
    lm_mesh_destroy(s);
    return out;
}

static double diagonal_of(const LmMesh *m) {
    LmTopologyReport r;
    memset(&r, 0, sizeof r);
    r.size = (uint32_t)sizeof r;
    return lm_mesh_topology(m, &r) == LM_STATUS_OK ? r.diagonal : -1.0;
}


/* 1 if two meshes have the same triangles (bit for bit). */
static int same_triangles(const LmMesh *a, const LmMesh *b) {
    size_t nt = lm_mesh_triangle_count(a);
    uint32_t *ta, *tb;
    int same;
    if (a == NULL || b == NULL || nt != lm_mesh_triangle_count(b) || nt == 0) return 0;
    ta = triangles_of(a);
    tb = triangles_of(b);
    same = ta && tb && memcmp(ta, tb, nt * 3 * sizeof(uint32_t)) == 0;
    free(ta);
    free(tb);
    return same;
}

static double dist3(const float *a, const float *b) {
    double dx = (double)a[0] - b[0], dy = (double)a[1] - b[1], dz = (double)a[2] - b[2];
    return sqrt(dx * dx + dy * dy + dz * dz);
}

/* A report with its measured times zeroed, for comparisons. */
static LmFitReport untimed(LmFitReport r) {
    r.seconds = r.seconds_matching = r.seconds_solving = r.seconds_metro = 0.0;
    return r;
}

/* ---------------------------------------------------------------------------------------- */
/* Progress                                                                                 */

#include "recorder.h"

/* ---------------------------------------------------------------------------------------- */
/* Shared fixtures                                                                          */

static LmMesh *tmpl;       /* the template: shape(TEMPLATE_N), not moved */
static LmMesh *data;       /* the data: shape(DATA_N) moved by `moved` */
static LmMesh *data_still; /* the data not moved (for prealign NONE) */
static float *points;      /* data's positions, packed */
static float *points_still;
static double diag;        /* data's bounding-box diagonal */
static Xform moved;

/* Metro mean bounds, relative to the diagonal, set with margin over the measured values.
 * Against points, forward distances go to the nearest point, so they include the points'
 * spacing (measured 5.4e-3); backward ones go to the fitted surface (measured 2.4e-3). Against
 * the data mesh both go to surfaces (measured 2.2e-3 and 2.5e-3; the template moved by the
 * true transform has 1.7e-3 and 2.0e-3: the coarse template's chords). */
#define POINTS_FORWARD_BOUND 1e-2
#define POINTS_BACKWARD_BOUND 4e-3
#define MESH_BOUND 4e-3

/* The options of the fits below: the defaults with tolerance 3e-4. With the default 1e-4 the
 * last level's RMS move decays slowly on this case: the fit to points needs 81 of its 82
 * iterations and the one to the mesh does not converge in them, too close to call. */
static LmFitOptions fit_options(void) {
    LmFitOptions o = lm_fit_options_default();
    o.tolerance = 3e-4;
    return o;
}

static void test_defaults_and_layout(void) {
    LmFitOptions o = lm_fit_options_default();
    CHECK(LM_FIT_MATCHING_RPM == 0 && LM_FIT_MATCHING_CLOSEST_POINT == 1 && LM_FIT_MATCHING_SYMMETRIC == 2);
    CHECK(LM_FIT_SOLVER_LINEAR == 0 && LM_FIT_SOLVER_GRADIENT_DESCENT == 1);
    CHECK(LM_FIT_PREALIGN_NONE == 0 && LM_FIT_PREALIGN_SIMILARITY == 1);
    CHECK(LM_FIT_NO_SIMILARITY_STEPS == 1 && LM_FIT_NO_SHAPE_ANNEALING == 2 && LM_FIT_NO_VERTEX_SLACK == 4 &&
          LM_FIT_NO_METRO == 8);
    /* The Rust API's FitOptions::default(), field by field. */
    CHECK_EQ_U64(o.size, sizeof(LmFitOptions));
    CHECK_EQ_U64(o.flags, 0);
    CHECK_EQ_U64(o.matching, LM_FIT_MATCHING_RPM);
    CHECK_EQ_U64(o.solver, LM_FIT_SOLVER_LINEAR);
    CHECK_EQ_U64(o.prealign, LM_FIT_PREALIGN_SIMILARITY);
    CHECK_EQ_U64(o.iterations_per_level, 6);
    CHECK_EQ_U64(o.final_iterations, 80);
    CHECK_EQ_U64(o.sinkhorn_iterations, 3);
    CHECK_EQ_U64(o.gradient_steps, 10);
    CHECK_EQ_U64(o.num_threads, 0);
    CHECK(o.shape_weight == 1.0 && o.data_weight == 1.0 && o.landmark_weight == 10.0);
    CHECK(o.initial_sigma == 0.0 && o.final_sigma == 0.0);
    CHECK(o.anneal_rate == 0.7);
    CHECK(o.tolerance == 1e-4);
    CHECK(o.support == 3.0);
    CHECK(o.normal_agreement == 0.0);
    CHECK(o.gradient_step == 0.5);
    CHECK_EQ_U64(o.metro_face_samples, 50000);
    CHECK_EQ_U64(o.metro_edge_samples, 50000);
    CHECK(o.landmark_vertices == NULL && o.landmark_points == NULL && o.landmark_count == 0);
    CHECK(o.excluded_vertices == NULL && o.excluded_count == 0);
    CHECK(o.fixed_vertices == NULL && o.fixed_count == 0);
    CHECK(o.point_normals == NULL && o.point_normal_stride_bytes == 0);
    /* Layout: size first, 8-byte fields aligned. */
    CHECK_EQ_U64(offsetof(LmFitOptions, size), 0);
    CHECK_EQ_U64(offsetof(LmFitOptions, flags), 4);
    CHECK_EQ_U64(offsetof(LmFitOptions, shape_weight), 40);
    CHECK_EQ_U64(offsetof(LmFitOptions, metro_face_samples), 120);
    CHECK_EQ_U64(offsetof(LmFitOptions, landmark_vertices), 136);
    CHECK_EQ_U64(offsetof(LmFitReport, size), 0);
    CHECK_EQ_U64(offsetof(LmFitReport, converged), 4);
    CHECK_EQ_U64(offsetof(LmFitReport, last_move), 24);
    CHECK_EQ_U64(sizeof(LmSimilarity), 64);
    CHECK_EQ_U64(sizeof(LmFitReport) % 8, 0);
}

static void test_fixtures(void) {
    moved = xform(20.0, 0.3, 1.0, 0.2, 1.3, 0.4, -0.2, 0.3);
    tmpl = shape(TEMPLATE_N, NULL);
    data = shape(DATA_N, &moved);
    data_still = shape(DATA_N, NULL);
    CHECK(tmpl != NULL && data != NULL && data_still != NULL);
    if (tmpl == NULL || data == NULL || data_still == NULL) return;
    CHECK_EQ_U64(lm_mesh_vertex_count(tmpl), NV);
    CHECK_EQ_U64(lm_mesh_triangle_count(tmpl), NT);
    CHECK_EQ_U64(lm_mesh_vertex_count(data), NP);
    points = positions_of(data);
    points_still = positions_of(data_still);
    CHECK(points != NULL && points_still != NULL);
    diag = diagonal_of(data);
    CHECK(diag > 0.0);
}

/* The main case: the coarse template onto the moved dense points, defaults. */
static void test_fit_points(void) {
    LmMesh *fitted = LM_SENTINEL_MESH;
    LmFitReport r;
    float *before = positions_of(tmpl), *fp;
    double qn, angle, fwd, bwd;
    size_t i;

    LmFitOptions o = fit_options();

    FILL_REPORT(r);
    CHECK_OK(lm_fit(tmpl, points, NP, 0, &o, NULL, NULL, &fitted, &r));
    if (fitted == LM_SENTINEL_MESH || fitted == NULL) {
        free(before);
        return;
    }
    fwd = r.metro.forward.mean / diag;
    bwd = r.metro.backward.mean / diag;
    qn = sqrt(r.similarity.rotation[0] * r.similarity.rotation[0] + r.similarity.rotation[1] * r.similarity.rotation[1] +
              r.similarity.rotation[2] * r.similarity.rotation[2] + r.similarity.rotation[3] * r.similarity.rotation[3]);
    angle = 2.0 * acos(fabs(r.similarity.rotation[3]) / qn) * 180.0 / PI;
    printf("points: %u iterations, %u levels, converged %u, last move %.3g, sigma %.3g -> %.3g, matched %llu, "
           "points used %llu, pairs %llu, metro mean %.3e / %.3e, hausdorff %.3e of the diagonal, drift %.3e, "
           "similarity scale %.4f angle %.2f, %.3f s (matching %.3f, solving %.3f, metro %.3f)\n",
           r.iterations, r.levels, r.converged, r.last_move, r.initial_sigma, r.final_sigma,
           (unsigned long long)r.matched_vertices, (unsigned long long)r.points_used, (unsigned long long)r.pairs, fwd,
           bwd, r.metro.hausdorff / diag, r.drift.rms, r.similarity.scale, angle, r.seconds, r.seconds_matching,
           r.seconds_solving, r.seconds_metro);

    /* The report. */
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.converged, 1);
    CHECK(r.iterations >= r.levels && r.levels >= 2);
    CHECK(r.last_move >= 0.0 && r.last_move <= 3e-4 * diag);
    CHECK(r.initial_sigma > r.final_sigma && r.final_sigma > 0.0);
    CHECK_EQ_U64(r.matched_vertices, NV);
    CHECK(r.points_used > 0 && r.points_used <= NP);
    CHECK(r.pairs > 0);
    CHECK_EQ_U64(r.reserved0, 0);
    CHECK(r.data_energy >= 0.0 && isfinite(r.data_energy));
    CHECK(r.shape_energy >= 0.0 && isfinite(r.shape_energy));
    CHECK(r.landmark_energy == 0.0 && r.landmark_rms == 0.0);
    CHECK(r.drift.rms >= 0.0 && r.drift.rms < 0.05);
    CHECK(r.drift.max >= r.drift.alpha_rms && r.drift.max >= r.drift.beta_rms && r.drift.max >= r.drift.h_rms);
    CHECK(r.drift.median > 0.0 && r.drift.median <= r.drift.max);
    CHECK(fabs(r.diagonal - diag) <= 1e-6 * diag);
    CHECK_EQ_U64(r.fallback_corners, 0);
    CHECK_EQ_U64(r.degenerate_frames, 0);
    CHECK(r.cg_iterations > 0);
    CHECK(r.seconds >= r.seconds_matching && r.seconds_matching >= 0.0 && r.seconds_solving >= 0.0 &&
          r.seconds_metro >= 0.0);
    /* Metro between the fitted mesh and the points: small. */
    CHECK_EQ_U64(r.has_metro, 1);
    CHECK_EQ_U64(r.metro.size, sizeof(LmMetroReport));
    CHECK(r.metro.forward.samples > 0);
    CHECK_EQ_U64(r.metro.backward.samples, NP);
    CHECK(r.metro.hausdorff ==
          (r.metro.forward.max > r.metro.backward.max ? r.metro.forward.max : r.metro.backward.max));
    CHECK(fwd < POINTS_FORWARD_BOUND && bwd < POINTS_BACKWARD_BOUND);
    CHECK(r.metro.hausdorff < 0.03 * diag);
    /* The pre-alignment has no rotation (no landmarks): centroids and radii; the similarity
     * steps find about the applied rotation and scale (S is invariant to similarities, so
     * the vertex updates share that work: only roughly). */
    CHECK(r.prealign.rotation[0] == 0.0 && r.prealign.rotation[1] == 0.0 && r.prealign.rotation[2] == 0.0 &&
          r.prealign.rotation[3] == 1.0);
    CHECK(r.prealign.scale > 1.1 && r.prealign.scale < 1.5);
    CHECK_NEAR(qn, 1.0, 1e-9);
    CHECK_NEAR(r.similarity.scale, moved.scale, 0.06);
    CHECK_NEAR(angle, 20.0, 4.0);
    CHECK_NEAR(r.similarity.translation[0], moved.t[0], 0.05 * diag);
    CHECK_NEAR(r.similarity.translation[1], moved.t[1], 0.05 * diag);
    CHECK_NEAR(r.similarity.translation[2], moved.t[2], 0.05 * diag);

    /* The fitted mesh: the template's topology; each vertex near where the applied transform
     * puts it (vertices may slide a little along the surface). */
    CHECK_EQ_U64(lm_mesh_vertex_count(fitted), NV);
    CHECK(same_triangles(fitted, tmpl));
    fp = positions_of(fitted);
    CHECK(fp != NULL && before != NULL);
    if (fp != NULL && before != NULL) {
        double worst = 0.0, sum = 0.0;
        for (i = 0; i < NV; i++) {
            float q[3];
            double d;
            apply(&moved, before + 3 * i, q);
            d = dist3(q, fp + 3 * i);
            sum += d * d;
            if (d > worst) worst = d;
        }
        printf("points: vertex rms %.3e, max %.3e of the diagonal from the truth\n", sqrt(sum / NV) / diag, worst / diag);
        CHECK(sqrt(sum / NV) < 0.03 * diag);
    }
    free(fp);
    /* The template is untouched. */
    {
        float *after = positions_of(tmpl);
        CHECK(before && after && memcmp(before, after, NV * 3 * sizeof(float)) == 0);
        free(after);
    }
    free(before);
    lm_mesh_destroy(fitted);
}

/* lm_fit_mesh: the same data as a mesh (distances to its surface, its normals). */
static void test_fit_mesh(void) {
    LmMesh *fitted = LM_SENTINEL_MESH;
    LmFitReport r;
    LmFitOptions o = fit_options();
    double fwd, bwd;

    FILL_REPORT(r);
    CHECK_OK(lm_fit_mesh(tmpl, data, &o, NULL, NULL, &fitted, &r));
    if (fitted == LM_SENTINEL_MESH || fitted == NULL) return;
    fwd = r.metro.forward.mean / diag;
    bwd = r.metro.backward.mean / diag;
    printf("mesh: %u iterations, converged %u, matched %llu, metro mean %.3e / %.3e, hausdorff %.3e, drift %.3e\n",
           r.iterations, r.converged, (unsigned long long)r.matched_vertices, fwd, bwd, r.metro.hausdorff / diag,
           r.drift.rms);
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.converged, 1);
    CHECK_EQ_U64(r.matched_vertices, NV);
    CHECK_EQ_U64(r.has_metro, 1);
    CHECK(fwd < MESH_BOUND && bwd < MESH_BOUND);
    CHECK(r.metro.hausdorff < 0.03 * diag);
    CHECK_NEAR(r.similarity.scale, moved.scale, 0.06);
    CHECK(same_triangles(fitted, tmpl));
    lm_mesh_destroy(fitted);

    /* Without Metro: has_metro 0, the metro fields 0 but size. */
    o.flags = LM_FIT_NO_METRO;
    fitted = LM_SENTINEL_MESH;
    FILL_REPORT(r);
    CHECK_OK(lm_fit_mesh(tmpl, data, &o, NULL, NULL, &fitted, &r));
    CHECK(fitted != LM_SENTINEL_MESH && fitted != NULL);
    CHECK_EQ_U64(r.has_metro, 0);
    CHECK_EQ_U64(r.metro.size, sizeof(LmMetroReport));
    CHECK(all_bytes((const unsigned char *)&r.metro + 4, sizeof r.metro - 4, 0));
    CHECK(r.seconds_metro >= 0.0 && r.seconds_metro < 0.5 * r.seconds + 1e-3);
    CHECK_EQ_U64(r.converged, 1);
    if (fitted != LM_SENTINEL_MESH) lm_mesh_destroy(fitted);

    /* The data mesh's own normals are used: point_normals must be NULL; data_mesh required. */
    o = fit_options();
    o.point_normals = points;
    fitted = LM_SENTINEL_MESH;
    FILL_REPORT(r);
    CHECK_STATUS(lm_fit_mesh(tmpl, data, &o, NULL, NULL, &fitted, &r), LM_STATUS_INVALID_ARGUMENT,
                 "lm_fit_mesh: options->point_normals must be NULL");
    CHECK(REPORT_UNTOUCHED(r) && fitted == LM_SENTINEL_MESH);
    CHECK_STATUS(lm_fit_mesh(tmpl, NULL, NULL, NULL, NULL, &fitted, &r), LM_STATUS_NULL_ARGUMENT,
                 "lm_fit_mesh: data_mesh is NULL");
    CHECK_STATUS(lm_fit_mesh(NULL, data, NULL, NULL, NULL, &fitted, &r), LM_STATUS_NULL_ARGUMENT,
                 "lm_fit_mesh: template_mesh is NULL");
    CHECK_STATUS(lm_fit_mesh(tmpl, data, NULL, NULL, NULL, NULL, &r), LM_STATUS_NULL_ARGUMENT,
                 "lm_fit_mesh: out_fitted is NULL");
    CHECK(REPORT_UNTOUCHED(r) && fitted == LM_SENTINEL_MESH);
}

/* Landmarks, excluded and fixed vertices, without pre-alignment: fixed vertices keep the
 * template's positions bit for bit, excluded ones are not matched, the landmark spring wins. */
static void test_landmarks_excluded_fixed(void) {
    static const uint32_t fixed[] = {0, 5, 17, 5};
    static const uint32_t excluded[] = {1, 2, 3, 4};
    static const uint32_t lv[] = {10};
    float target[3], *tp = positions_of(tmpl), *fp = NULL;
    LmFitOptions o = fit_options();
    LmMesh *fitted = LM_SENTINEL_MESH;
    LmFitReport r;
    size_t i;
    CHECK(tp != NULL);
    if (tp == NULL) return;
    /* Landmark: vertex 10 onto a point 5 % outside its place on the data. */
    for (i = 0; i < 3; i++) target[i] = 1.05f * tp[3 * 10 + i];
    o.prealign = LM_FIT_PREALIGN_NONE;
    o.fixed_vertices = fixed;
    o.fixed_count = 4; /* a duplicate is allowed */
    o.excluded_vertices = excluded;
    o.excluded_count = 4;
    o.landmark_vertices = lv;
    o.landmark_points = target;
    o.landmark_count = 1;
    o.landmark_weight = 100.0;
    o.metro_face_samples = 5000;
    o.metro_edge_samples = 5000;
    FILL_REPORT(r);
    CHECK_OK(lm_fit(tmpl, points_still, NP, 0, &o, NULL, NULL, &fitted, &r));
    if (fitted == LM_SENTINEL_MESH || fitted == NULL) {
        free(tp);
        return;
    }
    printf("landmarks: converged %u, matched %llu, landmark rms %.3e of its offset, energy %.3g, metro mean %.3e\n",
           r.converged, (unsigned long long)r.matched_vertices, r.landmark_rms / dist3(target, tp + 3 * 10),
           r.landmark_energy, r.metro.backward.mean / diag);
    CHECK_EQ_U64(r.converged, 1);
    CHECK_EQ_U64(r.matched_vertices, NV - 4);
    /* The spring wins over the data: the landmark ends within a tenth of its offset from the
     * surface (measured: 1.5 %). */
    CHECK(r.landmark_rms > 0.0 && r.landmark_rms < 0.1 * dist3(target, tp + 3 * 10));
    CHECK_NEAR(r.landmark_energy, 100.0 * r.landmark_rms * r.landmark_rms, 1e-9 * (1.0 + r.landmark_energy));
    /* No pre-alignment, no similarity steps with fixed vertices: the identity. */
    CHECK(r.prealign.scale == 1.0 && r.prealign.rotation[3] == 1.0 && r.prealign.translation[0] == 0.0);
    CHECK(r.similarity.scale == 1.0 && r.similarity.rotation[3] == 1.0 && r.similarity.translation[2] == 0.0);
    fp = positions_of(fitted);
    CHECK(fp != NULL);
    if (fp != NULL) {
        for (i = 0; i < sizeof fixed / sizeof fixed[0]; i++) {
            CHECK(memcmp(fp + 3 * fixed[i], tp + 3 * fixed[i], 3 * sizeof(float)) == 0);
        }
        CHECK(dist3(fp + 3 * 10, target) < 0.1 * dist3(target, tp + 3 * 10));
        /* Excluded vertices follow through the shape term: near their place on the surface. */
        for (i = 0; i < 4; i++) CHECK(dist3(fp + 3 * excluded[i], tp + 3 * excluded[i]) < 0.05 * diag);
    }
    /* The caller's arrays are not written. */
    CHECK(fixed[0] == 0 && fixed[3] == 5 && excluded[3] == 4 && lv[0] == 10);
    CHECK(target[0] == 1.05f * tp[30]);
    free(fp);
    free(tp);
    lm_mesh_destroy(fitted);
}

/* Strided points (a record of position, normal and a pad), with and without the normals. */
typedef struct Record {
    float p[3];
    float pad;
    float n[3];
} Record;

static void test_strided_points_with_normals(void) {
    Record *rec = (Record *)malloc(NP * sizeof(Record));
    float *normals = (float *)malloc(NP * 3 * sizeof(float));
    LmFitOptions o = fit_options();
    LmMesh *packed = NULL, *strided = NULL, *with_normals = NULL, *out = LM_SENTINEL_MESH;
    LmFitReport r1, r2, r3;
    size_t i;
    CHECK(rec != NULL && normals != NULL);
    if (rec == NULL || normals == NULL) goto done;
    CHECK_OK(lm_mesh_copy_vertex_normals(data, normals, NP * 3));
    for (i = 0; i < NP; i++) {
        memcpy(rec[i].p, points + 3 * i, sizeof rec[i].p);
        memcpy(rec[i].n, normals + 3 * i, sizeof rec[i].n);
        rec[i].pad = (float)NAN; /* never read */
    }
    o.flags = LM_FIT_NO_METRO;
    /* The stride changes nothing. */
    FILL_REPORT(r1);
    CHECK_OK(lm_fit(tmpl, points, NP, 0, &o, NULL, NULL, &packed, &r1));
    FILL_REPORT(r2);
    CHECK_OK(lm_fit(tmpl, rec[0].p, NP, sizeof(Record), &o, NULL, NULL, &strided, &r2));
    CHECK(same_geometry(packed, strided));
    {
        LmFitReport a = untimed(r1), b = untimed(r2);
        CHECK(memcmp(&a, &b, sizeof a) == 0);
    }
    /* With normals (strided too); the fit uses them (front/back test) and still converges. */
    o.point_normals = rec[0].n;
    o.point_normal_stride_bytes = sizeof(Record);
    o.metro_face_samples = 5000;
    o.metro_edge_samples = 5000;
    o.flags = 0;
    FILL_REPORT(r3);
    CHECK_OK(lm_fit(tmpl, rec[0].p, NP, sizeof(Record), &o, NULL, NULL, &with_normals, &r3));
    printf("normals: converged %u, %u iterations, matched %llu, metro mean %.3e / %.3e\n", r3.converged, r3.iterations,
           (unsigned long long)r3.matched_vertices, r3.metro.forward.mean / diag, r3.metro.backward.mean / diag);
    CHECK_EQ_U64(r3.converged, 1);
    CHECK_EQ_U64(r3.matched_vertices, NV);
    CHECK(r3.metro.forward.mean < POINTS_FORWARD_BOUND * diag && r3.metro.backward.mean < POINTS_BACKWARD_BOUND * diag);
    CHECK(with_normals != NULL && same_triangles(with_normals, tmpl));
    /* Packed normals give the same result as strided ones. */
    o.point_normals = normals;
    o.point_normal_stride_bytes = 0;
    {
        LmMesh *again = NULL;
        LmFitReport r4;
        FILL_REPORT(r4);
        CHECK_OK(lm_fit(tmpl, points, NP, 0, &o, NULL, NULL, &again, &r4));
        CHECK(same_geometry(again, with_normals));
        CHECK_EQ_U64(r4.iterations, r3.iterations);
        lm_mesh_destroy(again);
    }
    /* Bad normals: a stride, a NaN. */
    o.point_normal_stride_bytes = 8;
    FILL_REPORT(r1);
    CHECK_STATUS(lm_fit(tmpl, points, NP, 0, &o, NULL, NULL, &out, &r1), LM_STATUS_INVALID_ARGUMENT,
                 "options->point_normals stride_bytes 8 is invalid");
    CHECK(REPORT_UNTOUCHED(r1) && out == LM_SENTINEL_MESH);
    o.point_normal_stride_bytes = 0;
    normals[3 * 100 + 1] = (float)NAN;
    CHECK_STATUS(lm_fit(tmpl, points, NP, 0, &o, NULL, NULL, &out, &r1), LM_STATUS_INVALID_ARGUMENT,
                 "options->point_normals[100]");
    CHECK(REPORT_UNTOUCHED(r1) && out == LM_SENTINEL_MESH);
done:
    lm_mesh_destroy(packed);
    lm_mesh_destroy(strided);
    lm_mesh_destroy(with_normals);
    free(rec);
    free(normals);
}

/* Too few iterations: LM_STATUS_NOT_CONVERGED, and still the last iterate and the report. */
static void test_unconverged(void) {
    LmFitOptions o = lm_fit_options_default();
    LmMesh *fitted = LM_SENTINEL_MESH;
    LmFitReport r;
    o.final_iterations = 1;
    o.iterations_per_level = 1;
    o.metro_face_samples = 2000;
    o.metro_edge_samples = 2000;
    FILL_REPORT(r);
    CHECK_STATUS(lm_fit(tmpl, points, NP, 0, &o, NULL, NULL, &fitted, &r), LM_STATUS_NOT_CONVERGED,
                 "lm_fit: the fit did not converge");
    CHECK(fitted != LM_SENTINEL_MESH && fitted != NULL);
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.converged, 0);
    CHECK_EQ_U64(r.iterations, r.levels);
    CHECK(r.last_move > 1e-4 * diag);
    CHECK_EQ_U64(r.has_metro, 1);
    CHECK(r.metro.backward.samples == NP);
    printf("unconverged: %u iterations, last move %.3e of the diagonal, metro mean %.3e\n", r.iterations,
           r.last_move / diag, r.metro.backward.mean / diag);
    if (fitted != LM_SENTINEL_MESH && fitted != NULL) {
        CHECK_EQ_U64(lm_mesh_vertex_count(fitted), NV);
        CHECK(same_triangles(fitted, tmpl));
        lm_mesh_destroy(fitted);
    }
    /* Also with closest-point matching through lm_fit_mesh, and with no report. */
    o.matching = LM_FIT_MATCHING_CLOSEST_POINT;
    o.flags = LM_FIT_NO_METRO;
    fitted = LM_SENTINEL_MESH;
    CHECK_STATUS(lm_fit_mesh(tmpl, data, &o, NULL, NULL, &fitted, NULL), LM_STATUS_NOT_CONVERGED,
                 "lm_fit_mesh: the fit did not converge");
    CHECK(fitted != LM_SENTINEL_MESH && fitted != NULL);
    if (fitted != LM_SENTINEL_MESH) lm_mesh_destroy(fitted);
}

/* One thread and two, with a progress callback and without a report: bit-identical results;
 * progress is monotone and ends at exactly 1.0. */
static void test_threads_and_progress(void) {
    LmFitOptions o = fit_options();
    LmMesh *a = NULL, *b = NULL, *c = NULL;
    LmFitReport ra, rb;
    static Recorder rec;
    o.metro_face_samples = 5000;
    o.metro_edge_samples = 5000;
    o.num_threads = 1;
    FILL_REPORT(ra);
    CHECK_OK(lm_fit(tmpl, points, NP, 0, &o, NULL, NULL, &a, &ra));
    o.num_threads = 2;
    recorder_init(&rec);
    FILL_REPORT(rb);
    CHECK_OK(lm_fit(tmpl, points, NP, 0, &o, record_progress, &rec, &b, &rb));
    CHECK(same_geometry(a, b));
    {
        LmFitReport x = untimed(ra), y = untimed(rb);
        CHECK(memcmp(&x, &y, sizeof x) == 0);
    }
    CHECK_EQ_U64(rec.wrong_user, 0);
    CHECK(rec.calls >= 2);
    CHECK(recorder_monotone_ending_at_one(&rec));
    printf("progress: %d calls\n", rec.calls);
    /* out_report NULL. */
    o.num_threads = 0;
    CHECK_OK(lm_fit(tmpl, points, NP, 0, &o, NULL, NULL, &c, NULL));
    CHECK(same_geometry(a, c));
    /* Symmetric matching: also the same for one thread and two, and not the RPM result. */
    {
        LmFitOptions so = o;
        LmMesh *s1 = NULL, *s2 = NULL;
        so.matching = LM_FIT_MATCHING_SYMMETRIC;
        so.flags = LM_FIT_NO_METRO;
        so.num_threads = 1;
        CHECK_OK(lm_fit(tmpl, points, NP, 0, &so, NULL, NULL, &s1, NULL));
        so.num_threads = 2;
        CHECK_OK(lm_fit(tmpl, points, NP, 0, &so, NULL, NULL, &s2, NULL));
        CHECK(s1 != NULL && s2 != NULL && same_geometry(s1, s2) && !same_geometry(s1, a));
        if (s1 != NULL) lm_mesh_destroy(s1);
        if (s2 != NULL) lm_mesh_destroy(s2);
    }
    /* A caller that knows only the first 16 bytes of the report. */
    {
        struct {
            LmFitReport r;
            unsigned char guard[8];
        } shortr;
        LmMesh *d = NULL;
        memset(&shortr, 0xAB, sizeof shortr);
        shortr.r.size = 16;
        o.flags = LM_FIT_NO_METRO;
        CHECK_OK(lm_fit(tmpl, points, NP, 0, &o, NULL, NULL, &d, &shortr.r));
        CHECK_EQ_U64(shortr.r.size, 16);
        CHECK_EQ_U64(shortr.r.converged, 1);
        CHECK_EQ_U64(shortr.r.iterations, ra.iterations);
        CHECK(all_bytes((const unsigned char *)&shortr + 16, sizeof shortr - 16, 0xAB));
        lm_mesh_destroy(d);
    }
    /* NULL options are the defaults: the same status (OK or, see fit_options, maybe
     * NOT_CONVERGED: outputs written either way) and bit-identical outputs. */
    {
        LmFitOptions d = lm_fit_options_default();
        LmMesh *e = NULL, *f = NULL;
        LmFitReport re, rf;
        LmStatus se, sf;
        FILL_REPORT(re);
        FILL_REPORT(rf);
        se = lm_fit(tmpl, points, NP, 0, NULL, NULL, NULL, &e, &re);
        sf = lm_fit(tmpl, points, NP, 0, &d, NULL, NULL, &f, &rf);
        CHECK(se == LM_STATUS_OK || se == LM_STATUS_NOT_CONVERGED);
        CHECK_EQ_I64(se, sf);
        CHECK_EQ_U64(re.converged, se == LM_STATUS_OK);
        CHECK(same_geometry(e, f));
        {
            LmFitReport x = untimed(re), y = untimed(rf);
            CHECK(memcmp(&x, &y, sizeof x) == 0);
        }
        printf("defaults: %s after %u iterations\n", lm_status_name(se), re.iterations);
        lm_mesh_destroy(e);
        lm_mesh_destroy(f);
    }
    lm_mesh_destroy(a);
    lm_mesh_destroy(b);
    lm_mesh_destroy(c);
}

/* ---------------------------------------------------------------------------------------- */
/* Invalid arguments: each with its status and message; no output written.                  */

static void test_bad_arguments(void) {
    LmMesh *out = LM_SENTINEL_MESH;
    LmFitReport r;
    LmFitOptions o;
    float *nan_points = (float *)malloc(NP * 3 * sizeof(float));
    static float same[30]; /* 10 identical points */
    static uint32_t storage[8];
    const uint32_t *misaligned = (const uint32_t *)(const void *)((const char *)storage + 2);
    static const uint32_t vertices[] = {3, NV};
    static const float targets[] = {0, 0, 0, 1, 1, 1};
    union {
        LmFitOptions o;
        unsigned char bytes[sizeof(LmFitOptions) + 64];
    } big;
    CHECK(nan_points != NULL);
    if (nan_points == NULL) return;
    memcpy(nan_points, points, NP * 3 * sizeof(float));
    nan_points[3 * 7 + 1] = (float)NAN;

#define FAILS(pts_, count_, stride_, opts, status, substr)                                                  \
    do {                                                                                                    \
        FILL_REPORT(r);                                                                                     \
        CHECK_STATUS(lm_fit(tmpl, (pts_), (count_), (stride_), (opts), NULL, NULL, &out, &r), status, substr); \
        CHECK(REPORT_UNTOUCHED(r));                                                                         \
        CHECK(out == LM_SENTINEL_MESH);                                                                     \
    } while (0)

    /* NULL handles, data and outputs. */
    FILL_REPORT(r);
    CHECK_STATUS(lm_fit(NULL, points, NP, 0, NULL, NULL, NULL, &out, &r), LM_STATUS_NULL_ARGUMENT,
                 "lm_fit: template_mesh is NULL");
    CHECK(REPORT_UNTOUCHED(r) && out == LM_SENTINEL_MESH);
    FAILS(NULL, NP, 0, NULL, LM_STATUS_NULL_ARGUMENT, "lm_fit: points is NULL");
    CHECK_STATUS(lm_fit(tmpl, points, NP, 0, NULL, NULL, NULL, NULL, &r), LM_STATUS_NULL_ARGUMENT,
                 "lm_fit: out_fitted is NULL");
    CHECK(REPORT_UNTOUCHED(r));

    /* The points: none, a NaN, strides, an overflowing span, too few for RPM, all at one place. */
    FAILS(points, 0, 0, NULL, LM_STATUS_INVALID_ARGUMENT, "lm_fit: point_count is 0");
    FAILS(NULL, 0, 0, NULL, LM_STATUS_INVALID_ARGUMENT, "point_count is 0");
    FAILS(nan_points, NP, 0, NULL, LM_STATUS_INVALID_ARGUMENT, "points[7].y is not finite");
    FAILS(points, NP, 8, NULL, LM_STATUS_INVALID_ARGUMENT, "points stride_bytes 8 is invalid");
    FAILS(points, NP, 14, NULL, LM_STATUS_INVALID_ARGUMENT, "points stride_bytes 14 is invalid");
    FAILS(points, 3, SIZE_MAX - 3, NULL, LM_STATUS_INVALID_ARGUMENT, "overflow the address space");
    if ((uint64_t)SIZE_MAX > (uint64_t)UINT32_MAX) {
        FAILS(points, (size_t)UINT32_MAX + 1u, 0, NULL, LM_STATUS_INVALID_ARGUMENT, "exceeds the limit");
    }
    FAILS(points, 100, 0, NULL, LM_STATUS_INVALID_ARGUMENT,
          "robust point matching needs at least as many data points as template vertices");
    o = lm_fit_options_default();
    o.matching = LM_FIT_MATCHING_CLOSEST_POINT;
    FAILS(same, 10, 0, &o, LM_STATUS_INVALID_ARGUMENT, "the data points all coincide");
    FAILS((const float *)(const void *)((const char *)points + 2), NP - 1, 0, NULL, LM_STATUS_INVALID_ARGUMENT,
          "points is not 4-byte aligned");

    /* Landmarks: out of range, arrays NULL with a count, misaligned, a non-finite target. */
    o = lm_fit_options_default();
    o.landmark_vertices = vertices;
    o.landmark_points = targets;
    o.landmark_count = 2;
    FAILS(points, NP, 0, &o, LM_STATUS_INVALID_ARGUMENT,
          "options->landmark_vertices[1] is vertex 258, out of range: the template has 258 vertices");
    o.landmark_vertices = NULL;
    FAILS(points, NP, 0, &o, LM_STATUS_NULL_ARGUMENT,
          "options->landmark_vertices (with options->landmark_count 2) is NULL");
    o.landmark_vertices = vertices;
    o.landmark_count = 1;
    o.landmark_points = NULL;
    FAILS(points, NP, 0, &o, LM_STATUS_NULL_ARGUMENT, "options->landmark_points (with options->landmark_count 1) is NULL");
    o.landmark_points = targets;
    o.landmark_vertices = misaligned;
    FAILS(points, NP, 0, &o, LM_STATUS_INVALID_ARGUMENT, "options->landmark_vertices is not 4-byte aligned");
    {
        float inf_target[3] = {0.0f, 0.0f, 0.0f};
        inf_target[2] = (float)INFINITY;
        o.landmark_vertices = vertices;
        o.landmark_points = inf_target;
        FAILS(points, NP, 0, &o, LM_STATUS_INVALID_ARGUMENT, "options->landmark_points[0] (0, 0, inf) is not finite");
    }

    /* Excluded and fixed vertices. */
    o = lm_fit_options_default();
    o.excluded_vertices = vertices;
    o.excluded_count = 2;
    FAILS(points, NP, 0, &o, LM_STATUS_INVALID_ARGUMENT, "options->excluded_vertices[1] is 258, out of range");
    o.excluded_vertices = NULL;
    FAILS(points, NP, 0, &o, LM_STATUS_NULL_ARGUMENT, "options->excluded_vertices (with options->excluded_count 2)");
    o = lm_fit_options_default();
    o.fixed_vertices = vertices;
    o.fixed_count = 2;
    FAILS(points, NP, 0, &o, LM_STATUS_INVALID_ARGUMENT, "options->fixed_vertices[1] is 258, out of range");
    o.fixed_vertices = NULL;
    FAILS(points, NP, 0, &o, LM_STATUS_NULL_ARGUMENT, "options->fixed_vertices (with options->fixed_count 2)");
    o.fixed_vertices = misaligned;
    o.fixed_count = 1;
    FAILS(points, NP, 0, &o, LM_STATUS_INVALID_ARGUMENT, "options->fixed_vertices is not 4-byte aligned");

    /* Option values. */
#define BAD_OPTION(field, value, substr)                                            \
    do {                                                                            \
        o = lm_fit_options_default();                                               \
        o.field = (value);                                                          \
        FAILS(points, NP, 0, &o, LM_STATUS_INVALID_ARGUMENT, substr);               \
    } while (0)
    BAD_OPTION(anneal_rate, 1.0, "lm_fit: options->anneal_rate is 1: must be in (0, 1)");
    BAD_OPTION(anneal_rate, 0.0, "options->anneal_rate is 0");
    BAD_OPTION(shape_weight, -1.0, "options->shape_weight is -1: must be finite and >= 0");
    BAD_OPTION(data_weight, (double)NAN, "options->data_weight is NaN");
    BAD_OPTION(landmark_weight, (double)INFINITY, "options->landmark_weight is inf");
    BAD_OPTION(tolerance, -1e-3, "options->tolerance is -0.001");
    BAD_OPTION(initial_sigma, -1.0, "options->initial_sigma is -1: must be finite and > 0, or 0 for the default");
    BAD_OPTION(final_sigma, (double)NAN, "options->final_sigma is NaN");
    BAD_OPTION(support, 0.0, "options->support is 0");
    BAD_OPTION(normal_agreement, 1.5, "options->normal_agreement is 1.5: must be in [-1, 1]");
    BAD_OPTION(gradient_step, 2.0, "options->gradient_step is 2: must be in (0, 1]");
    BAD_OPTION(final_iterations, 0, "options->final_iterations is 0");
    BAD_OPTION(matching, 3, "options->matching 3 is not an LM_FIT_MATCHING_* value");
    BAD_OPTION(solver, 7, "options->solver 7 is not an LM_FIT_SOLVER_* value");
    BAD_OPTION(prealign, 3, "options->prealign 3 is not an LM_FIT_PREALIGN_* value");
    BAD_OPTION(flags, 32, "options->flags has unknown bits 0x20");
    BAD_OPTION(num_threads, LM_MAX_THREADS + 1, "num_threads");
    BAD_OPTION(metro_face_samples, (uint64_t)LM_METRO_MAX_SAMPLES + 1, "options->metro_face_samples");
    BAD_OPTION(metro_edge_samples, (uint64_t)LM_METRO_MAX_SAMPLES + 1, "options->metro_edge_samples");
#undef BAD_OPTION

    /* Options and report sizes. */
    o = lm_fit_options_default();
    o.size = 0;
    FAILS(points, NP, 0, &o, LM_STATUS_INVALID_ARGUMENT, "lm_fit: options->size is 0");
    o.size = 24;
    FAILS(points, NP, 0, &o, LM_STATUS_INVALID_ARGUMENT, "options->size is 24");
    o.size = (uint32_t)sizeof(LmFitOptions) - 8;
    FAILS(points, NP, 0, &o, LM_STATUS_INVALID_ARGUMENT, "options->size");
    memset(&big, 0, sizeof big);
    big.o = lm_fit_options_default();
    big.o.size = (uint32_t)sizeof(LmFitOptions) + 2;
    FAILS(points, NP, 0, &big.o, LM_STATUS_INVALID_ARGUMENT, "options->size");
    big.o.size = (uint32_t)sizeof(LmFitOptions) + 8;
    FAILS(points, NP, 0, &big.o, LM_STATUS_UNSUPPORTED, "newer");
    FILL_REPORT(r);
    r.size = 2;
    CHECK_STATUS(lm_fit(tmpl, points, NP, 0, NULL, NULL, NULL, &out, &r), LM_STATUS_INVALID_ARGUMENT,
                 "out_report->size is 2");
    CHECK(r.size == 2 && all_bytes((const unsigned char *)&r + 4, sizeof r - 4, 0xAB));
    CHECK(out == LM_SENTINEL_MESH);
    CHECK(all_bytes(storage, sizeof storage, 0));
#undef FAILS
    free(nan_points);
}

/* ---------------------------------------------------------------------------------------- */
/* Progress and cancellation                                                                */

static void test_cancel(void) {
    LmFitOptions o = lm_fit_options_default();
    LmMesh *out = LM_SENTINEL_MESH;
    LmFitReport r;
    static Recorder rec;
    o.metro_face_samples = 2000;
    o.metro_edge_samples = 2000;

    /* At the first call: CANCELLED, outputs untouched, no call after the cancel. */
    recorder_init(&rec);
    rec.cancel_above = -1.0f;
    FILL_REPORT(r);
    CHECK_STATUS(lm_fit(tmpl, points, NP, 0, &o, record_progress, &rec, &out, &r), LM_STATUS_CANCELLED,
                 "lm_fit: cancel");
    CHECK(REPORT_UNTOUCHED(r) && out == LM_SENTINEL_MESH);
    CHECK_EQ_U64(rec.calls, 1);
    /* During the work. */
    recorder_init(&rec);
    rec.cancel_above = 0.3f;
    FILL_REPORT(r);
    CHECK_STATUS(lm_fit_mesh(tmpl, data, &o, record_progress, &rec, &out, &r), LM_STATUS_CANCELLED,
                 "lm_fit_mesh: cancel");
    CHECK(REPORT_UNTOUCHED(r) && out == LM_SENTINEL_MESH);
    CHECK(rec.cancelled);
    CHECK_EQ_U64(rec.calls_after_cancel, 0);
    /* On the final 1.0, after the fit and Metro (and also when the fit did not converge). */
    recorder_init(&rec);
    rec.cancel_at_one = 1;
    FILL_REPORT(r);
    CHECK_STATUS(lm_fit(tmpl, points, NP, 0, &o, record_progress, &rec, &out, &r), LM_STATUS_CANCELLED, "cancel");
    CHECK(REPORT_UNTOUCHED(r) && out == LM_SENTINEL_MESH);
    CHECK(rec.calls > 0 && rec.fractions[rec.calls - 1] == 1.0f);
    CHECK_EQ_U64(rec.calls_after_cancel, 0);
    recorder_init(&rec);
    rec.cancel_at_one = 1;
    o.final_iterations = 1;
    o.iterations_per_level = 1;
    FILL_REPORT(r);
    CHECK_STATUS(lm_fit(tmpl, points, NP, 0, &o, record_progress, &rec, &out, &r), LM_STATUS_CANCELLED, "cancel");
    CHECK(REPORT_UNTOUCHED(r) && out == LM_SENTINEL_MESH);
}

int main(void) {
    test_defaults_and_layout();
    test_fixtures();
    if (tmpl != NULL && data != NULL && data_still != NULL && points != NULL && points_still != NULL) {
        test_fit_points();
        test_fit_mesh();
        test_landmarks_excluded_fixed();
        test_strided_points_with_normals();
        test_unconverged();
        test_threads_and_progress();
        test_bad_arguments();
        test_cancel();
    }
    free(points);
    free(points_still);
    lm_mesh_destroy(tmpl);
    lm_mesh_destroy(data);
    lm_mesh_destroy(data_still);
    return test_summary();
}
