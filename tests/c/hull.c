/*
 * C ABI tests of lm_visual_hull and lm_hull_options_default: the hull of a sphere's exact
 * silhouettes (computed here, ray by ray) against the sphere, row strides, determinism across
 * thread counts, progress and cancellation, every error path naming its view, outputs untouched
 * on failure and inputs never modified.
 */
#include "common.h"

#define VIEWS 6
#define W 200
#define H 160
#define RADIUS 0.5

static LmCamera cams[VIEWS];
static LmImage images[VIEWS];
static unsigned char pixels[VIEWS][H][W];

/* A camera at `eye` looking at the origin, world up +y (OpenCV axes: x right, y down, z ahead). */
static LmCamera look_at_origin(double ex, double ey, double ez) {
    LmCamera c;
    double z[3], x[3], y[3], n;
    int i;
    memset(&c, 0, sizeof c);
    c.size = (uint32_t)sizeof c;
    n = sqrt(ex * ex + ey * ey + ez * ez);
    z[0] = -ex / n, z[1] = -ey / n, z[2] = -ez / n;
    /* x = z cross up, up = (0, 1, 0) */
    x[0] = -z[2], x[1] = 0.0, x[2] = z[0];
    n = sqrt(x[0] * x[0] + x[2] * x[2]);
    x[0] /= n, x[2] /= n;
    y[0] = z[1] * x[2] - z[2] * x[1], y[1] = z[2] * x[0] - z[0] * x[2], y[2] = z[0] * x[1] - z[1] * x[0];
    for (i = 0; i < 3; i++) {
        c.r[i] = x[i], c.r[3 + i] = y[i], c.r[6 + i] = z[i];
    }
    c.t[0] = -(x[0] * ex + x[1] * ey + x[2] * ez);
    c.t[1] = -(y[0] * ex + y[1] * ey + y[2] * ez);
    c.t[2] = -(z[0] * ex + z[1] * ey + z[2] * ez);
    c.k[0] = 260.0, c.k[2] = (W - 1) * 0.5;
    c.k[4] = 260.0, c.k[5] = (H - 1) * 0.5;
    c.k[8] = 1.0;
    return c;
}

/* Pixel (u, v) is foreground when its centre's ray passes within RADIUS of the origin. */
static void render_sphere(const LmCamera *c, unsigned char *out, size_t stride) {
    double centre[3];
    int u, v, i;
    for (i = 0; i < 3; i++) centre[i] = -(c->r[i] * c->t[0] + c->r[3 + i] * c->t[1] + c->r[6 + i] * c->t[2]);
    for (v = 0; v < H; v++) {
        for (u = 0; u < W; u++) {
            double dc[3], d[3], n, along, dist2;
            dc[1] = (v - c->k[5]) / c->k[4];
            dc[0] = (u - c->k[2]) / c->k[0];
            dc[2] = 1.0;
            for (i = 0; i < 3; i++) d[i] = c->r[i] * dc[0] + c->r[3 + i] * dc[1] + c->r[6 + i] * dc[2];
            n = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            along = -(centre[0] * d[0] + centre[1] * d[1] + centre[2] * d[2]) / n;
            dist2 = centre[0] * centre[0] + centre[1] * centre[1] + centre[2] * centre[2] - along * along;
            out[(size_t)v * stride + (size_t)u] = dist2 <= RADIUS * RADIUS ? 255 : 0;
        }
    }
}

static void setup(void) {
    /* Five in front at different heights and angles, one behind looking down (the paper's rig). */
    const double az[VIEWS] = {-60, -30, 0, 30, 60, 180}, el[VIEWS] = {5, 20, -5, 25, 10, 45};
    int i;
    for (i = 0; i < VIEWS; i++) {
        double a = az[i] * 3.14159265358979323846 / 180.0, e = el[i] * 3.14159265358979323846 / 180.0;
        cams[i] = look_at_origin(3.0 * sin(a) * cos(e), 3.0 * sin(e), 3.0 * cos(a) * cos(e));
        render_sphere(&cams[i], &pixels[i][0][0], W);
        memset(&images[i], 0, sizeof images[i]);
        images[i].size = (uint32_t)sizeof images[i];
        images[i].width = W;
        images[i].height = H;
        images[i].stride_bytes = 0;
        images[i].pixels = &pixels[i][0][0];
    }
}

static LmHullReport fresh_report(void) {
    LmHullReport r;
    memset(&r, 0, sizeof r);
    r.size = (uint32_t)sizeof r;
    return r;
}

static float *positions_of(const LmMesh *m) {
    size_t n = 3 * lm_mesh_vertex_count(m);
    float *p = (float *)malloc(n * sizeof *p + 1);
    if (p != NULL) CHECK_OK(lm_mesh_copy_positions(m, p, n));
    return p;
}

static void test_options_default(void) {
    LmHullOptions o = lm_hull_options_default();
    CHECK_EQ_U64(o.size, sizeof(LmHullOptions));
    CHECK_EQ_U64(o.resolution, 256);
    CHECK_EQ_U64(o.outside, LM_HULL_OUTSIDE_KEEP);
    CHECK_EQ_U64(o.smoothing_iterations, 0);
    CHECK_EQ_U64(o.num_threads, 0);
    CHECK_EQ_U64(o.mask_threshold, 0);
    CHECK_EQ_U64(o.use_bounds, 0);
    CHECK(LM_HULL_OUTSIDE_KEEP == 0 && LM_HULL_OUTSIDE_CARVE == 1);
}

/* The hull contains the sphere (every vertex, on the hull's boundary, is outside the sphere
 * up to a voxel), hugs it (6 views), is a closed genus-0 surface (F = 2V - 4) and reprojects
 * onto the silhouettes. */
static void test_sphere(void) {
    LmHullOptions o = lm_hull_options_default();
    LmHullReport r = fresh_report();
    LmMesh *hull = NULL;
    float *p;
    size_t v, nv;
    double rmin = 1e9, rmax = 0.0;
    o.resolution = 64;
    CHECK_OK(lm_visual_hull(cams, images, VIEWS, &o, NULL, NULL, &hull, &r));
    if (hull == NULL) return;
    nv = lm_mesh_vertex_count(hull);
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.views, VIEWS);
    CHECK_EQ_U64(r.resolution, 64);
    CHECK_EQ_U64(r.vertices, nv);
    CHECK_EQ_U64(r.triangles, lm_mesh_triangle_count(hull));
    CHECK_EQ_U64(r.triangles, 2 * nv - 4);
    CHECK(r.voxels_occupied > 0 && r.voxels_visited > r.voxels_occupied / 64);
    CHECK(r.grid[0] >= 1 && r.grid[0] <= 64 && r.grid[1] <= 64 && r.grid[2] <= 64);
    CHECK(r.voxel_size > 0.0 && r.bounds[0] < -RADIUS && r.bounds[3] > RADIUS);
    CHECK(r.min_reprojection_iou >= 0.99 && r.min_reprojection_iou <= r.mean_reprojection_iou);
    CHECK(r.mean_reprojection_iou <= 1.0);
    CHECK(r.silhouette_pixels > 0);
    CHECK(r.seconds_total >= r.seconds_carve && r.seconds_carve >= 0.0);
    p = positions_of(hull);
    for (v = 0; p != NULL && v < nv; v++) {
        double d = sqrt((double)p[3 * v] * p[3 * v] + (double)p[3 * v + 1] * p[3 * v + 1] +
                        (double)p[3 * v + 2] * p[3 * v + 2]);
        if (d < rmin) rmin = d;
        if (d > rmax) rmax = d;
    }
    CHECK(rmin >= RADIUS - r.voxel_size);
    CHECK(rmax <= 1.5 * RADIUS);
    printf("sphere hull: %zu vertices, |p| in [%.4f, %.4f] (radius %.2f, voxel %.4f), IoU min %.4f mean %.4f\n", nv,
           rmin, rmax, RADIUS, r.voxel_size, r.min_reprojection_iou, r.mean_reprojection_iou);
    free(p);
    lm_mesh_destroy(hull);
}

/* Padded rows (garbage beyond the width) give the same hull as packed ones; 1 and 2 threads
 * give the same hull. */
static void test_stride_and_threads(void) {
    static unsigned char padded[VIEWS][H][W + 13];
    LmImage img[VIEWS];
    LmHullOptions o = lm_hull_options_default();
    LmMesh *a = NULL, *b = NULL, *c = NULL;
    int i;
    memset(padded, 255, sizeof padded);
    for (i = 0; i < VIEWS; i++) {
        int y;
        for (y = 0; y < H; y++) memcpy(&padded[i][y][0], &pixels[i][y][0], W);
        img[i] = images[i];
        img[i].stride_bytes = W + 13;
        img[i].pixels = &padded[i][0][0];
    }
    o.resolution = 48;
    o.num_threads = 1;
    CHECK_OK(lm_visual_hull(cams, images, VIEWS, &o, NULL, NULL, &a, NULL));
    o.num_threads = 2;
    CHECK_OK(lm_visual_hull(cams, images, VIEWS, &o, NULL, NULL, &b, NULL));
    CHECK_OK(lm_visual_hull(cams, img, VIEWS, &o, NULL, NULL, &c, NULL));
    if (a && b && c) {
        float *pa = positions_of(a), *pb = positions_of(b), *pc = positions_of(c);
        size_t n = 3 * lm_mesh_vertex_count(a) * sizeof(float);
        CHECK_EQ_U64(lm_mesh_vertex_count(b), lm_mesh_vertex_count(a));
        CHECK_EQ_U64(lm_mesh_vertex_count(c), lm_mesh_vertex_count(a));
        CHECK(pa && pb && pc && memcmp(pa, pb, n) == 0 && memcmp(pa, pc, n) == 0);
        free(pa);
        free(pb);
        free(pc);
    }
    lm_mesh_destroy(a);
    lm_mesh_destroy(b);
    lm_mesh_destroy(c);
}

typedef struct Progress {
    float last;
    int calls, backwards, cancel;
} Progress;

static int on_progress(void *user, float fraction) {
    Progress *p = (Progress *)user;
    if (fraction < p->last) p->backwards++;
    p->last = fraction;
    p->calls++;
    return p->cancel;
}

static void test_progress_and_cancel(void) {
    LmHullOptions o = lm_hull_options_default();
    Progress pr = {0.0f, 0, 0, 0};
    LmMesh *hull = NULL, *sentinel = (LmMesh *)(void *)&pr;
    LmHullReport r = fresh_report(), untouched;
    o.resolution = 32;
    CHECK_OK(lm_visual_hull(cams, images, VIEWS, &o, on_progress, &pr, &hull, NULL));
    CHECK(pr.calls > 0 && pr.backwards == 0 && pr.last == 1.0f);
    lm_mesh_destroy(hull);
    pr.last = 0.0f, pr.cancel = 1;
    hull = sentinel;
    memset(&r, 0xab, sizeof r);
    r.size = (uint32_t)sizeof r;
    untouched = r;
    CHECK_STATUS(lm_visual_hull(cams, images, VIEWS, &o, on_progress, &pr, &hull, &r), LM_STATUS_CANCELLED, NULL);
    CHECK(hull == sentinel);
    CHECK(memcmp(&r, &untouched, sizeof r) == 0);
}

/* Each fault: the status, a message naming the view and the fault, outputs untouched. */
static void expect_error(const LmCamera *c, const LmImage *s, size_t n, const LmHullOptions *o, LmStatus status,
                         const char *want1, const char *want2) {
    LmMesh *sentinel = (LmMesh *)(void *)&status, *hull = sentinel;
    LmHullReport r = fresh_report();
    CHECK_STATUS(lm_visual_hull(c, s, n, o, NULL, NULL, &hull, &r), status, want1);
    if (want2 != NULL) CHECK(strstr(lm_last_error_message(), want2) != NULL);
    CHECK(hull == sentinel);
    CHECK_EQ_U64(r.vertices, 0);
}

static void test_errors(void) {
    LmCamera c[VIEWS];
    LmImage s[VIEWS];
    LmHullOptions o = lm_hull_options_default();
    static unsigned char empty[H][W];
    LmMesh *hull = NULL;
    memcpy(c, cams, sizeof c);
    memcpy(s, images, sizeof s);
    o.resolution = 32;
    expect_error(NULL, s, VIEWS, &o, LM_STATUS_NULL_ARGUMENT, "cameras", NULL);
    expect_error(c, NULL, VIEWS, &o, LM_STATUS_NULL_ARGUMENT, "silhouettes", NULL);
    CHECK_STATUS(lm_visual_hull(c, s, VIEWS, &o, NULL, NULL, NULL, NULL), LM_STATUS_NULL_ARGUMENT, "out_hull");
    expect_error(c, s, 1, &o, LM_STATUS_INVALID_ARGUMENT, "at least 2 views", NULL);
    expect_error(c, s, 0, &o, LM_STATUS_INVALID_ARGUMENT, "at least 2 views", NULL);

    c[2].k[0] = 0.0;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "views[2]", "singular");
    c[2] = cams[2];
    c[4].r[1] = 0.3;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "views[4]", "not orthonormal");
    c[4] = cams[4];
    c[1].k[2] = 500.0; /* the principal point outside a 200 x 160 image: size disagrees with K */
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "views[1]", "principal point");
    c[1] = cams[1];
    c[3].t[0] = NAN;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "views[3]", "non-finite");
    c[3] = cams[3];
    c[0].reserved0 = 1;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "cameras[0].reserved0", NULL);
    c[0] = cams[0];
    c[5].size = 8;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "cameras[5].size", NULL);
    c[5] = cams[5];

    s[1].pixels = &empty[0][0];
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "views[1]", "empty");
    s[1] = images[1];
    s[2].stride_bytes = W - 1;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "silhouettes[2].stride_bytes", NULL);
    s[2] = images[2];
    s[3].width = 0;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "silhouettes[3]", NULL);
    s[3] = images[3];
    s[4].pixels = NULL;
    expect_error(c, s, VIEWS, &o, LM_STATUS_NULL_ARGUMENT, "silhouettes[4].pixels", NULL);
    s[4] = images[4];

    o.resolution = 4;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "resolution", NULL);
    o.resolution = 32;
    o.outside = 7;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "outside", NULL);
    o.outside = LM_HULL_OUTSIDE_CARVE;
    CHECK_OK(lm_visual_hull(c, s, VIEWS, &o, NULL, NULL, &hull, NULL));
    lm_mesh_destroy(hull);
    hull = NULL;
    o.outside = LM_HULL_OUTSIDE_KEEP;
    o.use_bounds = 1; /* min > max on y */
    o.bounds[0] = -1, o.bounds[1] = 1, o.bounds[2] = -1, o.bounds[3] = 1, o.bounds[4] = -1, o.bounds[5] = 1;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "bounds", NULL);
    o.bounds[1] = -1, o.bounds[4] = 1;
    CHECK_OK(lm_visual_hull(c, s, VIEWS, &o, NULL, NULL, &hull, NULL));
    lm_mesh_destroy(hull);
    o.use_bounds = 0;
    o.mask_threshold = 255;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "mask_threshold", NULL);
    o = lm_hull_options_default();
    o.size = 6;
    expect_error(c, s, VIEWS, &o, LM_STATUS_INVALID_ARGUMENT, "options->size", NULL);
    {
        LmHullReport r = fresh_report();
        r.size = 2;
        hull = NULL;
        CHECK_STATUS(lm_visual_hull(c, s, VIEWS, NULL, NULL, NULL, &hull, &r), LM_STATUS_INVALID_ARGUMENT,
                     "out_report");
        CHECK(hull == NULL);
    }
    /* Nothing the caller passed was modified. */
    CHECK(memcmp(c, cams, sizeof c) == 0);
    CHECK(memcmp(s, images, sizeof s) == 0);
}

/* A report struct from an older header (only its first fields) gets exactly those. */
static void test_short_report(void) {
    LmHullOptions o = lm_hull_options_default();
    LmHullReport r;
    LmMesh *hull = NULL;
    o.resolution = 16;
    memset(&r, 0xcd, sizeof r);
    r.size = (uint32_t)offsetof(LmHullReport, voxel_size);
    CHECK_OK(lm_visual_hull(cams, images, VIEWS, &o, NULL, NULL, &hull, &r));
    CHECK_EQ_U64(r.size, offsetof(LmHullReport, voxel_size));
    CHECK_EQ_U64(r.views, VIEWS);
    {
        unsigned char rest[sizeof r];
        memset(rest, 0xcd, sizeof rest);
        CHECK(memcmp((unsigned char *)&r + offsetof(LmHullReport, voxel_size), rest,
                     sizeof r - offsetof(LmHullReport, voxel_size)) == 0);
    }
    lm_mesh_destroy(hull);
}

int main(void) {
    unsigned char before[VIEWS][H][W];
    setup();
    memcpy(before, pixels, sizeof before);
    test_options_default();
    test_sphere();
    test_stride_and_threads();
    test_progress_and_cancel();
    test_errors();
    test_short_report();
    CHECK(memcmp(before, pixels, sizeof before) == 0);
    return test_summary();
}
