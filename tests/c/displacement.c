/*
 * C ABI tests of displacement maps: LmAtlas (generated, from mesh UVs, from corner UVs with
 * every kind of bad layout), baking an image (report identities, mask bits, the texel
 * convention against an analytic height field, threads, progress, cancellation, hole filling
 * off), rebuilding at level 3 against the analytic surface (also over a deformed control),
 * per-face arrays (lattice order, shared samples identical across edges and corners), image
 * files (16-bit PNG within the quantisation step, EXR exact, wrong buffers, wrong meshes) and
 * argument validation (NULLs, sizes, levels, capacities with buffers left untouched, meshes of
 * another topology).
 *
 * Meshes: a flat control (the unit square as a 2 x 2 grid: 9 vertices, 8 triangles) under a
 * 48 x 48 height-field detail z = h(x, y); over a flat control every normal is +z, so d is the
 * height itself. And the octahedral unit sphere (18 vertices, 32 triangles) under a bumpy
 * sphere, radius r(direction), for a multi-chart atlas over a closed surface.
 */
#include "displacement_helpers.h" /* with recorder.h: MAX_CALLS 4096 */

/* ---------------------------------------------------------------------------------------- */
/* Fixtures                                                                                 */

#define GEN 128   /* the flat control's generated atlas and image size */
#define SPH 256   /* the sphere's */
#define PLANAR 64 /* the planar atlas's image size */

static LmMesh *flat, *flat_detail, *sph, *sph_detail;
static LmMesh *flat_other;   /* flat's counts, another topology */
static LmMesh *flat_moved;   /* flat moved by +1 along z: a deformed copy */
static LmMesh *flat_bigger;  /* a 3 x 3 grid: other counts */
static LmParam *flat_param, *sph_param;
static LmAtlas *planar, *gen, *sph_atlas;
static float planar_uvs[8 * 6];

static void test_constants_and_defaults(void) {
    LmAtlasOptions a = lm_atlas_options_default();
    LmBakeOptions b = lm_bake_options_default();
    static const size_t per_face[7] = {3, 6, 15, 45, 153, 561, 2145};
    unsigned level;
    CHECK(LM_BAKE_CHART == 1 && LM_BAKE_GUTTER == 2 && LM_BAKE_COVERED == 4 && LM_BAKE_FOLD == 8 &&
          LM_BAKE_RAY_FILLED == 16 && LM_BAKE_DIFFUSED == 32);
    CHECK_EQ_U64(LM_DISPLACEMENT_MAX_LEVEL, 6);
    CHECK_EQ_U64(LM_DISPLACEMENT_MAX_IMAGE_SIDE, 32768);
    CHECK_EQ_U64(LM_ATLAS_MAX_SIZE, 32768);
    CHECK_EQ_U64(a.size, sizeof(LmAtlasOptions));
    CHECK_EQ_U64(a.reserved0, 0);
    CHECK_EQ_U64(a.width, 2048);
    CHECK_EQ_U64(a.height, 2048);
    CHECK(a.gutter_texels == 2.0);
    CHECK_EQ_U64(b.size, sizeof(LmBakeOptions));
    CHECK_EQ_U64(b.reserved0, 0);
    CHECK_EQ_U64(b.reserved1, 0);
    CHECK(b.gutter_texels == 2.0 && b.max_abs_d == 0.0);
    CHECK_EQ_U64(b.fill_holes, 1);
    CHECK_EQ_U64(b.diffusion_iterations, 2000);
    CHECK_EQ_U64(b.num_threads, 0);
    CHECK(b.progress == NULL && b.progress_user == NULL);
    /* Layouts: size first, no hidden padding. */
    CHECK_EQ_U64(sizeof(LmAtlasOptions), 24);
    CHECK_EQ_U64(offsetof(LmAtlasOptions, gutter_texels), 16);
    CHECK_EQ_U64(sizeof(LmAtlasReport), 56);
    CHECK_EQ_U64(offsetof(LmAtlasReport, utilisation), 24);
    CHECK_EQ_U64(offsetof(LmBakeOptions, gutter_texels), 8);
    CHECK_EQ_U64(offsetof(LmBakeOptions, fill_holes), 24);
    CHECK_EQ_U64(offsetof(LmBakeOptions, progress), 40);
    CHECK_EQ_U64(offsetof(LmBakeReport, samples), 8);
    CHECK_EQ_U64(offsetof(LmBakeReport, coverage_fraction), 104);
    CHECK_EQ_U64(sizeof(LmBakeReport), 128);
    for (level = 0; level <= 6; level++) CHECK_EQ_U64(lm_displacement_face_samples(level), per_face[level]);
    CHECK_EQ_U64(lm_displacement_face_samples(7), 0);
    CHECK_EQ_U64(lm_displacement_face_samples(UINT32_MAX), 0);
}

static int make_fixtures(void) {
    LmParamReport pr;
    size_t t;
    float *p;
    uint32_t *tri;
    flat = make_grid(2, NULL, 0.0);
    flat_detail = make_grid(48, height, 0.0);
    flat_bigger = make_grid(3, NULL, 0.0);
    sph = sphere(2, NULL);
    sph_detail = sphere(16, bumpy);
    CHECK(flat && flat_detail && flat_bigger && sph && sph_detail);
    if (!(flat && flat_detail && flat_bigger && sph && sph_detail)) return 0;
    flat_other = variant(flat, 0.0f, 1);
    flat_moved = variant(flat, 1.0f, 0);
    CHECK(flat_other && flat_moved);
    CHECK_EQ_U64(lm_mesh_vertex_count(flat), 9);
    CHECK_EQ_U64(lm_mesh_triangle_count(flat), 8);
    CHECK_EQ_U64(lm_mesh_vertex_count(sph), 18);
    CHECK_EQ_U64(lm_mesh_triangle_count(sph), 32);
    CHECK_EQ_U64(lm_mesh_vertex_count(sph_detail), 1026);

    memset(&pr, 0, sizeof pr);
    pr.size = (uint32_t)sizeof pr;
    CHECK_OK(lm_param_build(flat, flat_detail, NULL, &flat_param, &pr));
    CHECK_EQ_U64(pr.outside, 0);
    CHECK_OK(lm_param_build(sph, sph_detail, NULL, &sph_param, &pr));
    CHECK_EQ_U64(pr.outside, 0);

    /* The planar atlas: u = x, v = y, one chart filling the image. */
    p = positions_of(flat);
    tri = triangles_of(flat);
    CHECK(p && tri);
    if (!(p && tri && flat_param && sph_param)) {
        free(p);
        free(tri);
        return 0;
    }
    for (t = 0; t < 24; t++) {
        planar_uvs[2 * t] = p[3 * tri[t]];
        planar_uvs[2 * t + 1] = p[3 * tri[t] + 1];
    }
    free(p);
    free(tri);
    CHECK_OK(lm_atlas_from_corner_uvs(flat, planar_uvs, 8, &planar));
    return planar != NULL && flat_other && flat_moved;
}

/* ---------------------------------------------------------------------------------------- */
/* Atlases                                                                                  */

static void test_atlas_from_uvs(void) {
    float uvs[8 * 6], back[8 * 6 + 1];
    uint32_t charts[9];
    LmAtlas *a = NULL, *out = LM_SENTINEL_ATLAS;
    LmAtlasReport r = fresh_atlas_report();
    size_t i;

    CHECK_EQ_U64(lm_atlas_triangle_count(planar), 8);
    CHECK_EQ_U64(lm_atlas_chart_count(planar), 1);
    CHECK_EQ_U64(lm_atlas_triangle_count(NULL), 0);
    CHECK_EQ_U64(lm_atlas_chart_count(NULL), 0);
    memset(back, 0xCD, sizeof back);
    CHECK_OK(lm_atlas_copy_uvs(planar, back, 48));
    CHECK(memcmp(back, planar_uvs, sizeof planar_uvs) == 0);
    CHECK(all_bytes(&back[48], sizeof(float), 0xCD));
    memset(charts, 0xCD, sizeof charts);
    CHECK_OK(lm_atlas_copy_charts(planar, charts, 8));
    for (i = 0; i < 8; i++) CHECK_EQ_U64(charts[i], 0);
    CHECK(all_bytes(&charts[8], sizeof(uint32_t), 0xCD));
    /* Capacities, NULLs, misalignment: nothing written. */
    memset(back, 0xCD, sizeof back);
    CHECK_STATUS(lm_atlas_copy_uvs(planar, back, 47), LM_STATUS_BUFFER_TOO_SMALL,
                 "lm_atlas_copy_uvs: out capacity is 47 floats, 48 needed");
    CHECK_STATUS(lm_atlas_copy_uvs(planar, (float *)(void *)((char *)back + 1), 48), LM_STATUS_INVALID_ARGUMENT,
                 "aligned");
    CHECK(all_bytes(back, sizeof back, 0xCD));
    CHECK_STATUS(lm_atlas_copy_uvs(NULL, back, 48), LM_STATUS_NULL_ARGUMENT, "atlas is NULL");
    CHECK_STATUS(lm_atlas_copy_uvs(planar, NULL, 48), LM_STATUS_NULL_ARGUMENT, "out is NULL");
    memset(charts, 0xCD, sizeof charts);
    CHECK_STATUS(lm_atlas_copy_charts(planar, charts, 7), LM_STATUS_BUFFER_TOO_SMALL, "7 triangles, 8 needed");
    CHECK(all_bytes(charts, sizeof charts, 0xCD));
    CHECK_STATUS(lm_atlas_copy_charts(planar, NULL, 8), LM_STATUS_NULL_ARGUMENT, "out is NULL");

    /* Its figures: the whole image, uniform density, one chart. */
    CHECK_OK(lm_atlas_report(planar, flat, PLANAR, PLANAR, &r));
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.charts, 1);
    CHECK_EQ_U64(r.width, PLANAR);
    CHECK_EQ_U64(r.height, PLANAR);
    CHECK_EQ_U64(r.reserved0 | r.reserved1, 0);
    CHECK_NEAR(r.utilisation, 1.0, 1e-12);
    CHECK_NEAR(r.density_min_ratio, 1.0, 1e-9);
    CHECK_NEAR(r.density_max_ratio, 1.0, 1e-9);
    CHECK(isinf(r.min_chart_gap_texels) && r.min_chart_gap_texels > 0);
    /* Over a deformed copy: accepted; over another topology or size: refused. */
    CHECK_OK(lm_atlas_report(planar, flat_moved, PLANAR, PLANAR, &r));
    FILL_REPORT(r);
    CHECK_STATUS(lm_atlas_report(planar, flat_other, PLANAR, PLANAR, &r), LM_STATUS_INVALID_ATLAS,
                 "lm_atlas_report: control has another topology than the mesh the atlas was made for: triangle 0");
    CHECK_STATUS(lm_atlas_report(planar, flat_bigger, PLANAR, PLANAR, &r), LM_STATUS_INVALID_ATLAS,
                 "control has 16 vertices and 18 triangles, but the atlas was made for a mesh of 9 vertices and 8");
    CHECK_STATUS(lm_atlas_report(planar, flat, 0, PLANAR, &r), LM_STATUS_INVALID_ARGUMENT, "size 0 x 64");
    CHECK_STATUS(lm_atlas_report(planar, flat, PLANAR, 32769, &r), LM_STATUS_INVALID_ARGUMENT, "out of range");
    CHECK_STATUS(lm_atlas_report(planar, flat, PLANAR, PLANAR, NULL), LM_STATUS_NULL_ARGUMENT, "out_report is NULL");
    CHECK_STATUS(lm_atlas_report(NULL, flat, PLANAR, PLANAR, &r), LM_STATUS_NULL_ARGUMENT, "atlas is NULL");
    CHECK(REPORT_UNTOUCHED(r));
    r.size = 0;
    CHECK_STATUS(lm_atlas_report(planar, flat, PLANAR, PLANAR, &r), LM_STATUS_INVALID_ARGUMENT, "out_report->size is 0");

    /* The mesh's own UVs give the same atlas. */
    {
        float *p = positions_of(flat), uv[18];
        uint32_t *t = triangles_of(flat);
        LmMesh *with_uvs = NULL;
        CHECK(p && t);
        for (i = 0; p && i < 9; i++) {
            uv[2 * i] = p[3 * i];
            uv[2 * i + 1] = p[3 * i + 1];
        }
        CHECK_OK(lm_mesh_create_with_attributes(p, 9, 0, uv, 0, NULL, 0, t, 8, &with_uvs));
        CHECK_OK(lm_atlas_from_mesh_uvs(with_uvs, &a));
        memset(back, 0, sizeof back);
        CHECK_OK(lm_atlas_copy_uvs(a, back, 48));
        CHECK(memcmp(back, planar_uvs, sizeof planar_uvs) == 0);
        CHECK_EQ_U64(lm_atlas_chart_count(a), 1);
        lm_atlas_destroy(a);
        a = NULL;
        CHECK_STATUS(lm_atlas_from_mesh_uvs(flat, &out), LM_STATUS_INVALID_ATLAS,
                     "lm_atlas_from_mesh_uvs: the control mesh has no UVs");
        CHECK_STATUS(lm_atlas_from_mesh_uvs(NULL, &out), LM_STATUS_NULL_ARGUMENT, "control is NULL");
        CHECK_STATUS(lm_atlas_from_mesh_uvs(with_uvs, NULL), LM_STATUS_NULL_ARGUMENT, "out_atlas is NULL");
        lm_mesh_destroy(with_uvs);
        free(p);
        free(t);
    }

    /* Bad layouts: each INVALID_ATLAS naming the triangle; the output untouched. */
#define BAD_UVS(count, status, substr)                                                            \
    do {                                                                                          \
        CHECK_STATUS(lm_atlas_from_corner_uvs(flat, uvs, (count), &out), (status), (substr));     \
        CHECK(out == LM_SENTINEL_ATLAS);                                                          \
        memcpy(uvs, planar_uvs, sizeof uvs);                                                      \
    } while (0)
    memcpy(uvs, planar_uvs, sizeof uvs);
    uvs[6 * 3 + 2] = 1.5f; /* triangle 3 corner 1 u */
    BAD_UVS(8, LM_STATUS_INVALID_ATLAS, "triangle 3 corner 1: u = 1.5 is not in [0, 1]");
    uvs[6 * 5 + 5] = -0.25f;
    BAD_UVS(8, LM_STATUS_INVALID_ATLAS, "triangle 5 corner 2: v = -0.25 is not in [0, 1]");
    uvs[6 * 2 + 1] = (float)NAN;
    BAD_UVS(8, LM_STATUS_INVALID_ATLAS, "triangle 2 corner 0: v = NaN");
    uvs[6 * 4 + 0] = (float)INFINITY;
    BAD_UVS(8, LM_STATUS_INVALID_ATLAS, "triangle 4 corner 0: u = inf");
    /* Triangle 7 laid over triangle 0 (no shared mesh vertices: an overlap, not a fold). */
    memcpy(&uvs[6 * 7], &uvs[0], 6 * sizeof(float));
    BAD_UVS(8, LM_STATUS_INVALID_ATLAS, "triangles 0 and 7 overlap in UV");
    /* A degenerate UV triangle: all corners at one point. */
    for (i = 1; i < 3; i++) {
        uvs[6 * 6 + 2 * i] = uvs[6 * 6];
        uvs[6 * 6 + 2 * i + 1] = uvs[6 * 6 + 1];
    }
    BAD_UVS(8, LM_STATUS_INVALID_ATLAS, "triangle 6 is degenerate in UV");
    BAD_UVS(7, LM_STATUS_INVALID_ATLAS, "lm_atlas_from_corner_uvs: triangle_count is 7 but the control mesh has 8");
    BAD_UVS(9, LM_STATUS_INVALID_ATLAS, "triangle_count is 9");
    BAD_UVS(0, LM_STATUS_INVALID_ATLAS, "triangle_count is 0");
    CHECK_STATUS(lm_atlas_from_corner_uvs(flat, NULL, 8, &out), LM_STATUS_NULL_ARGUMENT, "uvs is NULL");
    CHECK_STATUS(lm_atlas_from_corner_uvs(flat, (const float *)(const void *)((const char *)uvs + 2), 8, &out),
                 LM_STATUS_INVALID_ARGUMENT, "uvs is not 4-byte aligned");
    CHECK_STATUS(lm_atlas_from_corner_uvs(NULL, uvs, 8, &out), LM_STATUS_NULL_ARGUMENT, "control is NULL");
    CHECK_STATUS(lm_atlas_from_corner_uvs(flat, uvs, 8, NULL), LM_STATUS_NULL_ARGUMENT, "out_atlas is NULL");
    CHECK(out == LM_SENTINEL_ATLAS);
#undef BAD_UVS
    /* Touching along the shared diagonal and mirrored charts are fine: mirror u. */
    for (i = 0; i < 24; i++) uvs[2 * i] = 1.0f - planar_uvs[2 * i];
    CHECK_OK(lm_atlas_from_corner_uvs(flat, uvs, 8, &a));
    CHECK_EQ_U64(lm_atlas_chart_count(a), 1);
    lm_atlas_destroy(a);
    lm_atlas_destroy(NULL);
}

static void test_atlas_generate(void) {
    LmAtlasOptions o = lm_atlas_options_default();
    LmAtlasReport r = fresh_atlas_report(), again = fresh_atlas_report();
    LmAtlas *out = LM_SENTINEL_ATLAS, *small = NULL;
    float *uvs;
    size_t i, bad = 0;
    uint32_t charts[32];

    /* The flat control at GEN x GEN. */
    o.width = GEN;
    o.height = GEN;
    CHECK_OK(lm_atlas_generate(flat, &o, &gen, &r));
    CHECK(gen != NULL);
    if (gen == NULL) return;
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.width, GEN);
    CHECK_EQ_U64(r.height, GEN);
    CHECK_EQ_U64(r.charts, lm_atlas_chart_count(gen));
    CHECK(r.utilisation > 0.2 && r.utilisation <= 1.0);
    CHECK(r.charts == 1 ? isinf(r.min_chart_gap_texels) != 0 : r.min_chart_gap_texels >= 5.0 - 1e-6);
    CHECK_NEAR(r.density_min_ratio, 1.0, 1e-6); /* isometric */
    CHECK_NEAR(r.density_max_ratio, 1.0, 1e-6);
    CHECK_OK(lm_atlas_report(gen, flat, GEN, GEN, &again));
    CHECK(memcmp(&r, &again, sizeof r) == 0);
    uvs = (float *)malloc(48 * sizeof(float));
    CHECK(uvs != NULL && lm_atlas_copy_uvs(gen, uvs, 48) == LM_STATUS_OK);
    for (i = 0; uvs && i < 48; i++) bad += !(uvs[i] >= 0.0f && uvs[i] <= 1.0f);
    CHECK_EQ_U64(bad, 0);
    free(uvs);
    printf("flat atlas: %u charts, utilisation %.3f\n", r.charts, r.utilisation);

    /* The sphere at SPH x SPH: several charts, at least 2 gutters + 1 texel apart. NULL report
     * and NULL options (defaults) are fine. */
    o.width = SPH;
    o.height = SPH;
    FILL_REPORT(r);
    CHECK_OK(lm_atlas_generate(sph, &o, &sph_atlas, &r));
    CHECK(sph_atlas != NULL);
    CHECK(r.charts >= 2 && r.charts <= 32);
    CHECK(r.min_chart_gap_texels >= 5.0 - 1e-6);
    CHECK_NEAR(r.density_min_ratio, 1.0, 1e-6);
    CHECK_NEAR(r.density_max_ratio, 1.0, 1e-6);
    CHECK(r.utilisation > 0.2 && r.utilisation < 1.0);
    printf("sphere atlas: %u charts, utilisation %.3f, gap %.2f texels\n", r.charts, r.utilisation,
           r.min_chart_gap_texels);
    CHECK_OK(lm_atlas_copy_charts(sph_atlas, charts, 32));
    for (i = 0, bad = 0; i < 32; i++) bad += charts[i] >= r.charts;
    CHECK_EQ_U64(bad, 0);
    o.width = 16;
    o.height = 16;
    o.gutter_texels = 0.0;
    CHECK_OK(lm_atlas_generate(flat, &o, &small, NULL));
    lm_atlas_destroy(small);

    /* Bad options and arguments: nothing written. */
#define GEN_FAILS(opts, status, substr)                                                   \
    do {                                                                                  \
        FILL_REPORT(r);                                                                   \
        CHECK_STATUS(lm_atlas_generate(sph, (opts), &out, &r), (status), (substr));       \
        CHECK(REPORT_UNTOUCHED(r));                                                       \
        CHECK(out == LM_SENTINEL_ATLAS);                                                  \
    } while (0)
    o = lm_atlas_options_default();
    o.width = 0;
    GEN_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "lm_atlas_generate: options->width is 0: must be in [1, 32768]");
    o.width = 32769;
    GEN_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->width is 32769");
    o = lm_atlas_options_default();
    o.height = 0;
    GEN_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->height is 0");
    o = lm_atlas_options_default();
    o.gutter_texels = -1.0;
    GEN_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->gutter_texels is -1");
    o.gutter_texels = (double)NAN;
    GEN_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "gutter_texels");
    o = lm_atlas_options_default();
    o.reserved0 = 3;
    GEN_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->reserved0 (3) must be 0");
    o = lm_atlas_options_default();
    o.size = 8;
    GEN_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->size is 8");
    /* 32 triangles cannot be packed into 4 x 4 texels with a gutter of 2. */
    o = lm_atlas_options_default();
    o.width = 4;
    o.height = 4;
    GEN_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "do not fit a 4x4 atlas");
#undef GEN_FAILS
    FILL_REPORT(r);
    CHECK_STATUS(lm_atlas_generate(NULL, NULL, &out, &r), LM_STATUS_NULL_ARGUMENT, "control is NULL");
    CHECK_STATUS(lm_atlas_generate(sph, NULL, NULL, &r), LM_STATUS_NULL_ARGUMENT, "out_atlas is NULL");
    r.size = 2;
    CHECK_STATUS(lm_atlas_generate(sph, NULL, &out, &r), LM_STATUS_INVALID_ARGUMENT, "out_report->size is 2");
    CHECK(out == LM_SENTINEL_ATLAS);
}

/* ---------------------------------------------------------------------------------------- */
/* Image bakes and rebuilds                                                                 */

static float *gen_image;     /* the flat detail baked over `gen` at GEN x GEN */
static uint8_t *gen_mask;
static LmBakeReport gen_report;

static void test_bake_planar(void) {
    size_t n = (size_t)PLANAR * PLANAR, i;
    float *img = (float *)malloc(n * sizeof(float));
    uint8_t *mask = (uint8_t *)malloc(n);
    LmBakeReport r = fresh_bake_report();
    double err = 0.0, flipped = 0.0;
    float lo = INFINITY, hi = -INFINITY;
    CHECK(img && mask);
    if (!(img && mask)) goto done;
    CHECK_OK(lm_displacement_bake(flat_param, flat, flat_detail, planar, PLANAR, PLANAR, NULL, img, mask, n, &r));
    check_bake_report(&r, mask, n, n);
    /* One chart filling the image: every texel is the chart's, none in a gutter. */
    CHECK_EQ_U64(r.samples, n);
    CHECK_EQ_U64(r.empty, 0);
    CHECK_EQ_U64(r.gutter, 0);
    CHECK_EQ_U64(r.fold, 0);
    CHECK_EQ_U64(count_bit(mask, n, LM_BAKE_CHART), n);
    CHECK(r.coverage_fraction > 0.99);
    /* The texel convention: row 0 at the top (v = 1), centres at +0.5; d is the height. */
    for (i = 0; i < n; i++) {
        double x = (double)(i % PLANAR), y = (double)(i / PLANAR);
        double u = (x + 0.5) / PLANAR, v = 1.0 - (y + 0.5) / PLANAR;
        double e = fabs(img[i] - height(u, v)), f = fabs(img[i] - height(u, 1.0 - v));
        if (e > err) err = e;
        if (f > flipped) flipped = f;
        if (img[i] < lo) lo = img[i];
        if (img[i] > hi) hi = img[i];
    }
    printf("planar bake: max |d - h| %.3g (with v flipped: %.3g)\n", err, flipped);
    CHECK(err < 1e-4);
    CHECK(flipped > 0.02);
    CHECK_NEAR(r.min_d, lo, 1e-7);
    CHECK_NEAR(r.max_d, hi, 1e-7);
done:
    free(img);
    free(mask);
}

static void test_bake_generated_and_rebuild(void) {
    size_t n = (size_t)GEN * GEN, i, bad = 0;
    LmBakeOptions o = lm_bake_options_default();
    LmBakeReport r;
    LmMesh *rebuilt = NULL, *moved = NULL;
    float *img = (float *)malloc(n * sizeof(float));
    uint8_t *mask = (uint8_t *)malloc(n);
    static Recorder rec;
    unsigned threads;
    gen_image = (float *)malloc(n * sizeof(float));
    gen_mask = (uint8_t *)malloc(n);
    CHECK(gen_image && gen_mask && img && mask);
    if (!(gen_image && gen_mask && img && mask)) goto done;

    gen_report = fresh_bake_report();
    CHECK_OK(lm_displacement_bake(flat_param, flat, flat_detail, gen, GEN, GEN, &o, gen_image, gen_mask, n, &gen_report));
    check_bake_report(&gen_report, gen_mask, n, n);
    CHECK_EQ_U64(gen_report.unfilled, 0);
    CHECK(gen_report.coverage_fraction > 0.9);
    CHECK(gen_report.gutter > 0);
    CHECK_EQ_U64(count_bit(gen_mask, n, LM_BAKE_CHART), gen_report.samples);
    for (i = 0; i < n; i++) bad += gen_mask[i] == 0 && gen_image[i] != 0.0f;
    CHECK_EQ_U64(bad, 0);
    printf("generated bake: %llu samples (%llu gutter), %llu covered, %llu ray-filled, %llu diffused, %llu empty\n",
           (unsigned long long)gen_report.samples, (unsigned long long)gen_report.gutter,
           (unsigned long long)gen_report.covered, (unsigned long long)gen_report.ray_filled,
           (unsigned long long)gen_report.diffused, (unsigned long long)gen_report.empty);

    /* Rebuild at level 3: the 16 x 16 lattice of the unit square on the height field. */
    CHECK_OK(lm_displacement_rebuild(flat, gen, gen_image, GEN, GEN, 3, &rebuilt));
    CHECK_EQ_U64(lm_mesh_vertex_count(rebuilt), 289);
    CHECK_EQ_U64(lm_mesh_triangle_count(rebuilt), 512);
    {
        /* Bilinear lookups near the square's border mix in gutter texels beyond the detail,
         * which are diffused: the error there is a fraction of a texel times the slope. */
        double e = mesh_height_error(rebuilt, 0.0), texel = texel_size(gen, flat, GEN);
        printf("rebuild level 3 from the image: max |z - h| %.3g (texel %.3g)\n", e, texel);
        CHECK(texel > 0.0 && e < 0.2 * texel);
    }
    {
        LmTopologyReport t;
        FILL_REPORT(t);
        CHECK_OK(lm_mesh_topology(rebuilt, &t));
        CHECK_EQ_U64(t.non_manifold_edges, 0);
        CHECK_EQ_U64(t.boundary_loops, 1);
        CHECK_EQ_U64(t.consistently_oriented, 1);
    }
    /* Over a deformed control (moved up by 1) the detail rides along. */
    CHECK_OK(lm_displacement_rebuild(flat_moved, gen, gen_image, GEN, GEN, 3, &moved));
    {
        float *a = positions_of(rebuilt), *b = positions_of(moved);
        double worst = 0.0;
        CHECK(a && b);
        for (i = 0; a && b && i < 289; i++) {
            double d = fabs(a[3 * i] - b[3 * i]) + fabs(a[3 * i + 1] - b[3 * i + 1]) +
                       fabs(a[3 * i + 2] + 1.0 - b[3 * i + 2]);
            if (d > worst) worst = d;
        }
        CHECK(worst < 1e-6);
        free(a);
        free(b);
    }

    /* Thread counts change nothing. */
    for (threads = 1; threads <= 2; threads++) {
        o.num_threads = threads;
        r = fresh_bake_report();
        CHECK_OK(lm_displacement_bake(flat_param, flat, flat_detail, gen, GEN, GEN, &o, img, mask, n, &r));
        CHECK(memcmp(img, gen_image, n * sizeof(float)) == 0);
        CHECK(memcmp(mask, gen_mask, n) == 0);
        CHECK(memcmp(&r, &gen_report, sizeof r) == 0);
    }
    o.num_threads = 0;

    /* Progress: monotone, ends at 1.0; the result is unchanged. Without out_mask and report. */
    recorder_init(&rec);
    o.progress = record_progress;
    o.progress_user = &rec;
    CHECK_OK(lm_displacement_bake(flat_param, flat, flat_detail, gen, GEN, GEN, &o, img, NULL, n, NULL));
    CHECK(memcmp(img, gen_image, n * sizeof(float)) == 0);
    CHECK(rec.calls >= 2);
    CHECK(recorder_monotone_ending_at_one(&rec));
    printf("bake progress: %d calls\n", rec.calls);

    /* Cancel at the first call and on the final 1.0: CANCELLED, nothing written. */
    recorder_init(&rec);
    rec.cancel_above = -1.0f;
    memset(img, 0xCD, n * sizeof(float));
    memset(mask, 0xCD, n);
    FILL_REPORT(r);
    CHECK_STATUS(lm_displacement_bake(flat_param, flat, flat_detail, gen, GEN, GEN, &o, img, mask, n, &r),
                 LM_STATUS_CANCELLED, "lm_displacement_bake: cancel");
    CHECK(all_bytes(img, n * sizeof(float), 0xCD) && all_bytes(mask, n, 0xCD));
    CHECK(REPORT_UNTOUCHED(r));
    CHECK_EQ_U64(rec.calls, 1);
    CHECK_EQ_U64(rec.calls_after_cancel, 0);
    recorder_init(&rec);
    rec.cancel_at_one = 1;
    CHECK_STATUS(lm_displacement_bake(flat_param, flat, flat_detail, gen, GEN, GEN, &o, img, mask, n, &r),
                 LM_STATUS_CANCELLED, "cancel");
    CHECK(all_bytes(img, n * sizeof(float), 0xCD) && all_bytes(mask, n, 0xCD));
    CHECK(REPORT_UNTOUCHED(r));
    CHECK(rec.calls >= 2 && rec.fractions[rec.calls - 1] == 1.0f);
    o.progress = NULL;
    o.progress_user = NULL;

    /* Holes left unfilled: the gutter beyond the detail's border stays at 0. */
    o.fill_holes = 0;
    r = fresh_bake_report();
    CHECK_OK(lm_displacement_bake(flat_param, flat, flat_detail, gen, GEN, GEN, &o, img, mask, n, &r));
    check_bake_report(&r, mask, n, n);
    CHECK_EQ_U64(r.filled, 0);
    CHECK(r.unfilled > 0);
    CHECK_EQ_U64(r.unfilled, gen_report.filled);
    CHECK_EQ_U64(r.covered, gen_report.covered);
    for (i = 0, bad = 0; i < n; i++) {
        if ((mask[i] & LM_BAKE_CHART) && !(mask[i] & LM_BAKE_COVERED)) bad += img[i] != 0.0f;
        else bad += img[i] != gen_image[i];
    }
    CHECK_EQ_U64(bad, 0);
done:
    lm_mesh_destroy(rebuilt);
    lm_mesh_destroy(moved);
    free(img);
    free(mask);
}

static void test_bake_errors(void) {
    size_t n = (size_t)GEN * GEN;
    float *img = (float *)malloc((n + 1) * sizeof(float));
    uint8_t *mask = (uint8_t *)malloc(n);
    LmBakeOptions o;
    LmBakeReport r;
    union {
        LmBakeOptions o;
        unsigned char bytes[sizeof(LmBakeOptions) + 64];
    } big;
    CHECK(img && mask);
    if (!(img && mask)) goto done;
    memset(img, 0xCD, (n + 1) * sizeof(float));
    memset(mask, 0xCD, n);

#define BAKE_FAILS(p, c, d, a, w, h, opts, im, mk, cap, status, substr)                                \
    do {                                                                                             \
        FILL_REPORT(r);                                                                              \
        CHECK_STATUS(lm_displacement_bake((p), (c), (d), (a), (w), (h), (opts), (im), (mk), (cap), &r), \
                     (status), (substr));                                                            \
        CHECK(REPORT_UNTOUCHED(r));                                                                  \
        CHECK(all_bytes(img, (n + 1) * sizeof(float), 0xCD) && all_bytes(mask, n, 0xCD));            \
    } while (0)
#define FLAT_FAILS(opts, status, substr) \
    BAKE_FAILS(flat_param, flat, flat_detail, gen, GEN, GEN, (opts), img, mask, n, (status), (substr))

    /* NULLs. */
    BAKE_FAILS(NULL, flat, flat_detail, gen, GEN, GEN, NULL, img, mask, n, LM_STATUS_NULL_ARGUMENT,
               "lm_displacement_bake: param is NULL");
    BAKE_FAILS(flat_param, NULL, flat_detail, gen, GEN, GEN, NULL, img, mask, n, LM_STATUS_NULL_ARGUMENT,
               "control is NULL");
    BAKE_FAILS(flat_param, flat, NULL, gen, GEN, GEN, NULL, img, mask, n, LM_STATUS_NULL_ARGUMENT, "detail is NULL");
    BAKE_FAILS(flat_param, flat, flat_detail, NULL, GEN, GEN, NULL, img, mask, n, LM_STATUS_NULL_ARGUMENT,
               "atlas is NULL");
    BAKE_FAILS(flat_param, flat, flat_detail, gen, GEN, GEN, NULL, NULL, mask, n, LM_STATUS_NULL_ARGUMENT,
               "out_image is NULL");
    /* Capacity: one texel short, with and without the mask. */
    BAKE_FAILS(flat_param, flat, flat_detail, gen, GEN, GEN, NULL, img, mask, n - 1, LM_STATUS_BUFFER_TOO_SMALL,
               "lm_displacement_bake: out_image and out_mask capacity is 16383 texels, 16384 needed; nothing was written");
    BAKE_FAILS(flat_param, flat, flat_detail, gen, GEN, GEN, NULL, img, NULL, n - 1, LM_STATUS_BUFFER_TOO_SMALL,
               "out_image capacity is 16383 texels");
    BAKE_FAILS(flat_param, flat, flat_detail, gen, GEN, GEN, NULL, img, mask, 0, LM_STATUS_BUFFER_TOO_SMALL,
               "capacity is 0 texels");
    BAKE_FAILS(flat_param, flat, flat_detail, gen, GEN, GEN, NULL, (float *)(void *)((char *)img + 2), mask, n,
               LM_STATUS_INVALID_ARGUMENT, "out_image is not 4-byte aligned");
    /* Image sizes. */
    BAKE_FAILS(flat_param, flat, flat_detail, gen, 0, GEN, NULL, img, mask, n, LM_STATUS_INVALID_ARGUMENT,
               "image size 0 x 128 is out of range");
    BAKE_FAILS(flat_param, flat, flat_detail, gen, GEN, 0, NULL, img, mask, n, LM_STATUS_INVALID_ARGUMENT,
               "image size 128 x 0");
    BAKE_FAILS(flat_param, flat, flat_detail, gen, 32769, 1, NULL, img, mask, n, LM_STATUS_INVALID_ARGUMENT,
               "must be in [1, 32768]");
    /* Meshes: another topology (the atlas refuses it first), a deformed control (not the
     * parameterisation's), a detail with another vertex count, an atlas of another mesh. */
    BAKE_FAILS(flat_param, flat_other, flat_detail, gen, GEN, GEN, NULL, img, mask, n, LM_STATUS_INVALID_ATLAS,
               "control has another topology");
    BAKE_FAILS(flat_param, flat_moved, flat_detail, gen, GEN, GEN, NULL, img, mask, n, LM_STATUS_INVALID_ARGUMENT,
               "not the one the parameterisation was built on");
    BAKE_FAILS(flat_param, flat, sph_detail, gen, GEN, GEN, NULL, img, mask, n, LM_STATUS_INVALID_ARGUMENT,
               "the parameterisation has 2401 points but the detail mesh has 1026 vertices");
    BAKE_FAILS(flat_param, flat, flat_detail, sph_atlas, GEN, GEN, NULL, img, mask, n, LM_STATUS_INVALID_ATLAS,
               "the atlas was made for a mesh of 18 vertices and 32 triangles");
    BAKE_FAILS(sph_param, flat, flat_detail, gen, GEN, GEN, NULL, img, mask, n, LM_STATUS_INVALID_ARGUMENT,
               "not the one the parameterisation was built on");

    /* Options. */
    o = lm_bake_options_default();
    o.fill_holes = 2;
    FLAT_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->fill_holes is 2: must be 0 or 1");
    o = lm_bake_options_default();
    o.gutter_texels = 65.0;
    FLAT_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->gutter_texels is 65: must be in [0, 64]");
    o.gutter_texels = -0.5;
    FLAT_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "gutter_texels");
    o.gutter_texels = (double)NAN;
    FLAT_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "gutter_texels");
    o = lm_bake_options_default();
    o.max_abs_d = -1.0;
    FLAT_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->max_abs_d is -1: must be finite and > 0");
    o.max_abs_d = (double)INFINITY;
    FLAT_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "max_abs_d");
    o = lm_bake_options_default();
    o.num_threads = LM_MAX_THREADS + 1;
    FLAT_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "num_threads 1025 exceeds 1024");
    o = lm_bake_options_default();
    o.reserved0 = 1;
    FLAT_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "reserved");
    o = lm_bake_options_default();
    o.reserved1 = 1;
    FLAT_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->reserved1 (1)");
    o = lm_bake_options_default();
    o.size = 0;
    FLAT_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "lm_displacement_bake: options->size is 0");
    o.size = 40;
    FLAT_FAILS(&o, LM_STATUS_INVALID_ARGUMENT, "options->size is 40");
    memset(&big, 0, sizeof big);
    big.o = lm_bake_options_default();
    big.o.size = (uint32_t)sizeof(LmBakeOptions) + 8;
    FLAT_FAILS(&big.o, LM_STATUS_UNSUPPORTED, "newer");
    FILL_REPORT(r);
    r.size = 1;
    CHECK_STATUS(lm_displacement_bake(flat_param, flat, flat_detail, gen, GEN, GEN, NULL, img, mask, n, &r),
                 LM_STATUS_INVALID_ARGUMENT, "out_report->size is 1");
    CHECK(all_bytes(img, (n + 1) * sizeof(float), 0xCD) && all_bytes(mask, n, 0xCD));
#undef FLAT_FAILS
#undef BAKE_FAILS
done:
    free(img);
    free(mask);
}

static void test_rebuild_errors(void) {
    LmMesh *out = LM_SENTINEL_MESH, *ok = NULL;
    size_t n = (size_t)GEN * GEN, i;
    float *nan_image = (float *)malloc((n + 1) * sizeof(float));
    CHECK(nan_image != NULL);
    if (nan_image == NULL) return;
#define REBUILD_FAILS(c, a, im, w, h, level, status, substr)                                         \
    do {                                                                                             \
        CHECK_STATUS(lm_displacement_rebuild((c), (a), (im), (w), (h), (level), &out), (status), (substr)); \
        CHECK(out == LM_SENTINEL_MESH);                                                              \
    } while (0)
    REBUILD_FAILS(NULL, gen, gen_image, GEN, GEN, 3, LM_STATUS_NULL_ARGUMENT, "lm_displacement_rebuild: control is NULL");
    REBUILD_FAILS(flat, NULL, gen_image, GEN, GEN, 3, LM_STATUS_NULL_ARGUMENT, "atlas is NULL");
    REBUILD_FAILS(flat, gen, NULL, GEN, GEN, 3, LM_STATUS_NULL_ARGUMENT, "image is NULL");
    CHECK_STATUS(lm_displacement_rebuild(flat, gen, gen_image, GEN, GEN, 3, NULL), LM_STATUS_NULL_ARGUMENT,
                 "out_mesh is NULL");
    REBUILD_FAILS(flat, gen, gen_image, GEN, GEN, 7, LM_STATUS_INVALID_ARGUMENT, "level 7 is out of range: must be in [0, 6]");
    REBUILD_FAILS(flat, gen, gen_image, 0, GEN, 3, LM_STATUS_INVALID_ARGUMENT, "image size 0 x 128");
    REBUILD_FAILS(flat, gen, gen_image, GEN, 40000, 3, LM_STATUS_INVALID_ARGUMENT, "image size 128 x 40000");
    REBUILD_FAILS(flat, gen, (const float *)(const void *)((const char *)gen_image + 1), GEN, GEN, 3,
                  LM_STATUS_INVALID_ARGUMENT, "image is not 4-byte aligned");
    /* A control with another topology, or other counts. */
    REBUILD_FAILS(flat_other, gen, gen_image, GEN, GEN, 3, LM_STATUS_INVALID_ATLAS,
                  "control has another topology than the mesh the atlas was made for: triangle 0 is [0, 1, 3]");
    REBUILD_FAILS(flat_bigger, gen, gen_image, GEN, GEN, 3, LM_STATUS_INVALID_ATLAS, "16 vertices and 18 triangles");
    REBUILD_FAILS(sph, gen, gen_image, GEN, GEN, 3, LM_STATUS_INVALID_ATLAS, "18 vertices and 32 triangles");
    /* A NaN image: the rebuilt vertices are not finite. */
    for (i = 0; i < n; i++) nan_image[i] = (float)NAN;
    REBUILD_FAILS(flat, gen, nan_image, GEN, GEN, 2, LM_STATUS_INVALID_ARGUMENT, "is not finite");
    /* Level 0 is the control itself; any image size is accepted (1 x 1 here). */
    nan_image[0] = 0.25f;
    CHECK_OK(lm_displacement_rebuild(flat, gen, nan_image, 1, 1, 0, &ok));
    CHECK_EQ_U64(lm_mesh_vertex_count(ok), 9);
    CHECK(mesh_height_error(ok, 0.25) < 0.1 + 1e-6);
    lm_mesh_destroy(ok);
#undef REBUILD_FAILS
    free(nan_image);
}

/* ---------------------------------------------------------------------------------------- */
/* Per-face arrays                                                                          */

static void test_faces(void) {
    const unsigned level = 3;
    size_t per = lm_displacement_face_samples(level), n = 8 * per, compared = 0, i;
    float *values = (float *)malloc((n + 1) * sizeof(float)), *again = (float *)malloc(n * sizeof(float));
    uint8_t *mask = (uint8_t *)malloc(n);
    LmBakeReport r = fresh_bake_report();
    LmBakeOptions o = lm_bake_options_default();
    LmMesh *from_faces = NULL, *from_image = NULL, *out = LM_SENTINEL_MESH;
    static Recorder rec;
    CHECK(values && again && mask);
    CHECK_EQ_U64(per, 45);
    if (!(values && again && mask)) goto done;

    memset(values, 0xCD, (n + 1) * sizeof(float));
    CHECK_OK(lm_displacement_bake_faces(flat_param, flat, flat_detail, level, NULL, values, mask, n, &r));
    CHECK(all_bytes(&values[n], sizeof(float), 0xCD));
    check_bake_report(&r, NULL, 0, 289); /* distinct lattice points: the level-3 mesh's vertices */
    CHECK_EQ_U64(r.empty, 0);
    CHECK_EQ_U64(r.gutter, 0);
    CHECK_EQ_U64(r.covered, r.samples);
    CHECK_EQ_U64(count_bit(mask, n, LM_BAKE_CHART), n);
    CHECK_EQ_U64(count_bit(mask, n, LM_BAKE_COVERED), n);
    /* The lattice order: point (i, j) of face t at weights ((N-i-j)/N, i/N, j/N); these points
     * are detail vertices, so d is the height to float precision. */
    {
        double e = faces_height_error(flat, values, level);
        printf("per-face bake level 3: max |d - h| %.3g\n", e);
        CHECK(e < 1e-6);
    }
    /* Shared samples: identical in every face holding them (edges and corners). */
    CHECK_EQ_U64(shared_sample_mismatches(flat, values, sizeof(float), level, &compared), 0);
    CHECK_EQ_U64(compared, 8 * 9); /* 8 interior edges of 9 points each */
    CHECK_EQ_U64(shared_sample_mismatches(flat, mask, 1, level, &compared), 0);

    /* Rebuild: the same vertices as the image rebuild, on the height field. */
    CHECK_OK(lm_displacement_rebuild_faces(flat, values, n, level, &from_faces));
    CHECK_OK(lm_displacement_rebuild(flat, gen, gen_image, GEN, GEN, level, &from_image));
    CHECK_EQ_U64(lm_mesh_vertex_count(from_faces), 289);
    CHECK_EQ_U64(lm_mesh_triangle_count(from_faces), 512);
    CHECK(mesh_height_error(from_faces, 0.0) < 1e-6);
    {
        double d = max_vertex_distance(from_faces, from_image);
        printf("per-face vs image rebuild: max vertex distance %.3g\n", d);
        CHECK(d < 0.2 * texel_size(gen, flat, GEN));
    }

    /* Threads and progress change nothing; cancel writes nothing. */
    o.num_threads = 1;
    o.progress = record_progress;
    o.progress_user = &rec;
    recorder_init(&rec);
    CHECK_OK(lm_displacement_bake_faces(flat_param, flat, flat_detail, level, &o, again, NULL, n, NULL));
    CHECK(memcmp(again, values, n * sizeof(float)) == 0);
    CHECK(recorder_monotone_ending_at_one(&rec));
    recorder_init(&rec);
    rec.cancel_above = 0.3f;
    memset(again, 0xCD, n * sizeof(float));
    FILL_REPORT(r);
    CHECK_STATUS(lm_displacement_bake_faces(flat_param, flat, flat_detail, level, &o, again, NULL, n, &r),
                 LM_STATUS_CANCELLED, "lm_displacement_bake_faces: cancel");
    CHECK(all_bytes(again, n * sizeof(float), 0xCD));
    CHECK(REPORT_UNTOUCHED(r));
    CHECK_EQ_U64(rec.calls_after_cancel, 0);

    /* Level 0: the control's corners. */
    CHECK_OK(lm_displacement_bake_faces(flat_param, flat, flat_detail, 0, NULL, again, NULL, 24, NULL));
    CHECK(faces_height_error(flat, again, 0) < 1e-6);

    /* Errors: capacity, level, NULLs, counts, NaN; nothing written. */
    memset(again, 0xCD, n * sizeof(float));
    FILL_REPORT(r);
    CHECK_STATUS(lm_displacement_bake_faces(flat_param, flat, flat_detail, level, NULL, again, NULL, n - 1, &r),
                 LM_STATUS_BUFFER_TOO_SMALL, "out_values capacity is 359 values, 360 needed");
    CHECK_STATUS(lm_displacement_bake_faces(flat_param, flat, flat_detail, level, NULL, again, mask, n - 1, &r),
                 LM_STATUS_BUFFER_TOO_SMALL, "out_values and out_mask capacity");
    CHECK_STATUS(lm_displacement_bake_faces(flat_param, flat, flat_detail, 7, NULL, again, NULL, n, &r),
                 LM_STATUS_INVALID_ARGUMENT, "lm_displacement_bake_faces: level 7 is out of range");
    CHECK_STATUS(lm_displacement_bake_faces(flat_param, flat, flat_detail, level, NULL, NULL, NULL, n, &r),
                 LM_STATUS_NULL_ARGUMENT, "out_values is NULL");
    CHECK_STATUS(lm_displacement_bake_faces(NULL, flat, flat_detail, level, NULL, again, NULL, n, &r),
                 LM_STATUS_NULL_ARGUMENT, "param is NULL");
    CHECK_STATUS(lm_displacement_bake_faces(flat_param, flat_moved, flat_detail, level, NULL, again, NULL, n, &r),
                 LM_STATUS_INVALID_ARGUMENT, "not the one the parameterisation was built on");
    CHECK(all_bytes(again, n * sizeof(float), 0xCD));
    CHECK(REPORT_UNTOUCHED(r));
    CHECK_STATUS(lm_displacement_rebuild_faces(flat, values, n - 1, level, &out), LM_STATUS_INVALID_ARGUMENT,
                 "lm_displacement_rebuild_faces: count is 359, but 8 control triangles at level 3 need 360 values (45 per face)");
    CHECK_STATUS(lm_displacement_rebuild_faces(flat, values, n, 2, &out), LM_STATUS_INVALID_ARGUMENT,
                 "count is 360, but 8 control triangles at level 2 need 120");
    CHECK_STATUS(lm_displacement_rebuild_faces(flat, values, n, 7, &out), LM_STATUS_INVALID_ARGUMENT, "level 7");
    CHECK_STATUS(lm_displacement_rebuild_faces(flat_bigger, values, n, level, &out), LM_STATUS_INVALID_ARGUMENT,
                 "18 control triangles");
    CHECK_STATUS(lm_displacement_rebuild_faces(flat, NULL, n, level, &out), LM_STATUS_NULL_ARGUMENT, "values is NULL");
    CHECK_STATUS(lm_displacement_rebuild_faces(NULL, values, n, level, &out), LM_STATUS_NULL_ARGUMENT, "control is NULL");
    CHECK_STATUS(lm_displacement_rebuild_faces(flat, values, n, level, NULL), LM_STATUS_NULL_ARGUMENT, "out_mesh is NULL");
    values[50] = (float)NAN;
    CHECK_STATUS(lm_displacement_rebuild_faces(flat, values, n, level, &out), LM_STATUS_INVALID_ARGUMENT,
                 "per-face value 50 (face 1, sample 5) is not finite");
    CHECK(out == LM_SENTINEL_MESH);
    for (i = 0; i < n; i++) values[i] = 0.0f;
done:
    lm_mesh_destroy(from_faces);
    lm_mesh_destroy(from_image);
    free(values);
    free(again);
    free(mask);
}

/* ---------------------------------------------------------------------------------------- */
/* A closed surface: the bumpy sphere                                                       */

static void test_sphere(void) {
    size_t n = (size_t)SPH * SPH, per = lm_displacement_face_samples(3), nf = 32 * per, compared = 0;
    float *img = (float *)malloc(n * sizeof(float)), *faces = (float *)malloc(nf * sizeof(float));
    uint8_t *mask = (uint8_t *)malloc(n);
    LmBakeReport r = fresh_bake_report();
    LmMesh *a = NULL, *b = NULL;
    CHECK(img && faces && mask);
    if (!(img && faces && mask && sph_atlas)) goto done;

    CHECK_OK(lm_displacement_bake(sph_param, sph, sph_detail, sph_atlas, SPH, SPH, NULL, img, mask, n, &r));
    check_bake_report(&r, mask, n, n);
    CHECK(r.coverage_fraction > 0.9);
    CHECK(r.gutter > 0 && r.empty > 0);
    /* The control's flat faces lie inside the unit sphere: d from about 0 (at its vertices,
     * less the bumps) up to the faces' depth. */
    CHECK(r.min_d > -0.06 && r.min_d < 0.0 && r.max_d > 0.1 && r.max_d < 0.3);
    printf("sphere bake: coverage %.4f, %llu filled, %llu folds, d in [%.3f, %.3f]\n", r.coverage_fraction,
           (unsigned long long)r.filled, (unsigned long long)r.fold, r.min_d, r.max_d);
    CHECK_OK(lm_displacement_rebuild(sph, sph_atlas, img, SPH, SPH, 3, &a));
    CHECK_EQ_U64(lm_mesh_vertex_count(a), 18 + 48 * 7 + 32 * 21);
    {
        /* The detail is itself faceted (sphere(16): chord sagitta about 1e-3 of the radius,
         * more where bumps curve), so its rebuilt points miss the analytic surface by that. */
        double e = mesh_radius_error(a);
        printf("sphere rebuild level 3 from the image: max radius error %.3g\n", e);
        CHECK(e < 5e-3);
    }
    {
        LmTopologyReport t;
        FILL_REPORT(t);
        CHECK_OK(lm_mesh_topology(a, &t));
        CHECK_EQ_U64(t.boundary_edges, 0);
        CHECK_EQ_I64(t.genus, 0);
    }

    r = fresh_bake_report();
    CHECK_OK(lm_displacement_bake_faces(sph_param, sph, sph_detail, 3, NULL, faces, NULL, nf, &r));
    check_bake_report(&r, NULL, 0, 1026);
    CHECK_EQ_U64(shared_sample_mismatches(sph, faces, sizeof(float), 3, &compared), 0);
    CHECK_EQ_U64(compared, 48 * 9); /* every edge is shared */
    CHECK_OK(lm_displacement_rebuild_faces(sph, faces, nf, 3, &b));
    {
        double e = mesh_radius_error(b), d = max_vertex_distance(a, b), texel = texel_size(sph_atlas, sph, SPH);
        printf("sphere rebuild level 3 from faces: max radius error %.3g; vs image %.3g (texel %.3g)\n", e, d, texel);
        CHECK(e < 5e-3);
        CHECK(texel > 0.0 && d < 0.25 * texel);
    }
done:
    lm_mesh_destroy(a);
    lm_mesh_destroy(b);
    free(img);
    free(faces);
    free(mask);
}

/* ---------------------------------------------------------------------------------------- */
/* Files                                                                                    */

static void remove_pair(const char *path) {
    char side[512];
    snprintf(side, sizeof side, "%s.json", path);
    remove(path);
    remove(side);
}

static void test_files(void) {
    char dir[] = "/tmp/lm_c_displacement_XXXXXX", png[512], exr[512], tif[512], missing[512], planar_png[512];
    size_t n = (size_t)GEN * GEN, i, bad = 0;
    float *back = (float *)malloc((n + 1) * sizeof(float)), *uv_a = (float *)malloc(48 * sizeof(float)),
          *uv_b = (float *)malloc(48 * sizeof(float)), *with_nan = (float *)malloc(n * sizeof(float));
    double step = -1.0, worst = 0.0;
    uint32_t w = 0, h = 0;
    LmAtlas *read_atlas = NULL, *out = LM_SENTINEL_ATLAS;
    LmMesh *m1 = NULL, *m2 = NULL;
    float lo = INFINITY, hi = -INFINITY;
    CHECK(back && uv_a && uv_b && with_nan);
    CHECK(mkdtemp(dir) != NULL);
    if (!(back && uv_a && uv_b && with_nan && gen_image)) goto done;
    snprintf(png, sizeof png, "%s/disp.png", dir);
    snprintf(exr, sizeof exr, "%s/disp.EXR", dir);
    snprintf(tif, sizeof tif, "%s/disp.tif", dir);
    snprintf(missing, sizeof missing, "%s/no/such/dir/disp.png", dir);
    snprintf(planar_png, sizeof planar_png, "%s/planar.png", dir);

    /* PNG: the step is the masked range / 65535; values come back within half a step. */
    CHECK_OK(lm_displacement_write(png, gen_image, GEN, GEN, gen_mask, gen, &step));
    for (i = 0; i < n; i++) {
        if (gen_mask[i] == 0) continue;
        if (gen_image[i] < lo) lo = gen_image[i];
        if (gen_image[i] > hi) hi = gen_image[i];
    }
    CHECK_NEAR(step, ((double)hi - lo) / 65535.0, 1e-12);
    CHECK(step > 0.0);
    CHECK_OK(lm_displacement_read_size(png, &w, &h));
    CHECK_EQ_U64(w, GEN);
    CHECK_EQ_U64(h, GEN);
    memset(back, 0xCD, (n + 1) * sizeof(float));
    CHECK_OK(lm_displacement_read(png, flat, back, n, &read_atlas));
    CHECK(all_bytes(&back[n], sizeof(float), 0xCD));
    for (i = 0; i < n; i++) {
        double e = fabs((double)back[i] - gen_image[i]);
        if (gen_mask[i] != 0 && e > worst) worst = e;
    }
    printf("PNG round trip: step %.3g, max error %.3g\n", step, worst);
    CHECK(worst <= 0.5 * step + 1e-7);
    /* The atlas comes back exactly. */
    CHECK(read_atlas != NULL);
    CHECK_OK(lm_atlas_copy_uvs(gen, uv_a, 48));
    CHECK_OK(lm_atlas_copy_uvs(read_atlas, uv_b, 48));
    CHECK(memcmp(uv_a, uv_b, 48 * sizeof(float)) == 0);
    CHECK_EQ_U64(lm_atlas_chart_count(read_atlas), lm_atlas_chart_count(gen));
    {
        LmAtlasReport ra = fresh_atlas_report(), rb = fresh_atlas_report();
        CHECK_OK(lm_atlas_report(gen, flat, GEN, GEN, &ra));
        CHECK_OK(lm_atlas_report(read_atlas, flat, GEN, GEN, &rb));
        CHECK(memcmp(&ra, &rb, sizeof ra) == 0);
    }
    /* Rebuilding from what was read: within the step of the original. */
    CHECK_OK(lm_displacement_rebuild(flat, read_atlas, back, GEN, GEN, 3, &m1));
    CHECK_OK(lm_displacement_rebuild(flat, gen, gen_image, GEN, GEN, 3, &m2));
    CHECK(max_vertex_distance(m1, m2) <= step + 1e-6);
    lm_mesh_destroy(m1);
    lm_mesh_destroy(m2);
    lm_atlas_destroy(read_atlas);
    read_atlas = NULL;
    /* The atlas is optional. */
    CHECK_OK(lm_displacement_read(png, flat, back, n, NULL));

    /* EXR (any case of the extension): exact, step 0. */
    step = -1.0;
    CHECK_OK(lm_displacement_write(exr, gen_image, GEN, GEN, NULL, gen, &step));
    CHECK(step == 0.0);
    memset(back, 0xCD, (n + 1) * sizeof(float));
    CHECK_OK(lm_displacement_read(exr, flat_moved, back, n + 1, &read_atlas));
    CHECK(memcmp(back, gen_image, n * sizeof(float)) == 0);
    CHECK(all_bytes(&back[n], sizeof(float), 0xCD));
    CHECK(read_atlas != NULL);
    lm_atlas_destroy(read_atlas);
    read_atlas = NULL;
    CHECK_OK(lm_displacement_write(exr, gen_image, GEN, GEN, gen_mask, gen, NULL));

    /* Reading: a buffer too small, meshes that do not fit, missing files; nothing written. */
    memset(back, 0xCD, (n + 1) * sizeof(float));
    CHECK_STATUS(lm_displacement_read(png, flat, back, n - 1, &out), LM_STATUS_BUFFER_TOO_SMALL,
                 "lm_displacement_read: out_image (the image is 128 x 128) capacity is 16383 texels, 16384 needed");
    CHECK_STATUS(lm_displacement_read(exr, flat, back, 100, &out), LM_STATUS_BUFFER_TOO_SMALL, "16384 needed");
    /* A mesh of the same counts but another topology: the planar atlas's one chart does not
     * survive it (its stored chart ids, or the layout, disagree). */
    {
        float small[4] = {0.0f, 0.1f, 0.2f, 0.3f};
        double small_step = 0.0;
        CHECK_OK(lm_displacement_write(planar_png, small, 2, 2, NULL, planar, &small_step));
        CHECK_OK(lm_displacement_read(planar_png, flat, back, n, NULL));
        for (i = 0; i < 4; i++) CHECK_NEAR(back[i], small[i], 0.5 * small_step + 1e-7);
        memset(back, 0xCD, (n + 1) * sizeof(float));
        CHECK_STATUS(lm_displacement_read(planar_png, flat_other, back, n, &out), LM_STATUS_INVALID_ATLAS, NULL);
        printf("read with another topology: %s\n", lm_last_error_message());
    }
    CHECK_STATUS(lm_displacement_read(png, flat_bigger, back, n, &out), LM_STATUS_INVALID_ATLAS,
                 "8 triangle UV entries for a control mesh of 18 triangles");
    CHECK_STATUS(lm_displacement_read(png, sph, back, n, &out), LM_STATUS_INVALID_ATLAS, "32 triangles");
    CHECK_STATUS(lm_displacement_read(missing, flat, back, n, &out), LM_STATUS_IO, "sidecar");
    CHECK_STATUS(lm_displacement_read(NULL, flat, back, n, &out), LM_STATUS_NULL_ARGUMENT, "path is NULL");
    CHECK_STATUS(lm_displacement_read("", flat, back, n, &out), LM_STATUS_INVALID_ARGUMENT, "path is empty");
    CHECK_STATUS(lm_displacement_read(png, NULL, back, n, &out), LM_STATUS_NULL_ARGUMENT, "control is NULL");
    CHECK_STATUS(lm_displacement_read(png, flat, NULL, n, &out), LM_STATUS_NULL_ARGUMENT, "out_image is NULL");
    CHECK_STATUS(lm_displacement_read(png, flat, (float *)(void *)((char *)back + 1), n, &out),
                 LM_STATUS_INVALID_ARGUMENT, "out_image is not 4-byte aligned");
    CHECK(all_bytes(back, (n + 1) * sizeof(float), 0xCD));
    CHECK(out == LM_SENTINEL_ATLAS);
    w = h = 7;
    CHECK_STATUS(lm_displacement_read_size(missing, &w, &h), LM_STATUS_IO, "lm_displacement_read_size");
    CHECK_STATUS(lm_displacement_read_size(tif, &w, &h), LM_STATUS_UNSUPPORTED, NULL);
    CHECK_STATUS(lm_displacement_read_size(png, NULL, &h), LM_STATUS_NULL_ARGUMENT, "out_width is NULL");
    CHECK_STATUS(lm_displacement_read_size(png, &w, NULL), LM_STATUS_NULL_ARGUMENT, "out_height is NULL");
    CHECK(w == 7 && h == 7);

    /* Writing: bad extension, NULLs, sizes, NaN where it matters, an unwritable path. */
    step = -1.0;
    CHECK_STATUS(lm_displacement_write(tif, gen_image, GEN, GEN, NULL, gen, &step), LM_STATUS_UNSUPPORTED, NULL);
    CHECK_STATUS(lm_displacement_write(NULL, gen_image, GEN, GEN, NULL, gen, &step), LM_STATUS_NULL_ARGUMENT,
                 "lm_displacement_write: path is NULL");
    CHECK_STATUS(lm_displacement_write(png, NULL, GEN, GEN, NULL, gen, &step), LM_STATUS_NULL_ARGUMENT, "image is NULL");
    CHECK_STATUS(lm_displacement_write(png, gen_image, GEN, GEN, NULL, NULL, &step), LM_STATUS_NULL_ARGUMENT,
                 "atlas is NULL");
    CHECK_STATUS(lm_displacement_write(png, gen_image, 0, GEN, NULL, gen, &step), LM_STATUS_INVALID_ARGUMENT,
                 "image size 0 x 128");
    CHECK_STATUS(lm_displacement_write(png, gen_image, GEN, GEN, NULL, gen, (double *)(void *)((char *)&worst + 4)),
                 LM_STATUS_INVALID_ARGUMENT, "out_quantisation_step is not 8-byte aligned");
    memcpy(with_nan, gen_image, n * sizeof(float));
    for (i = 0; i < n && gen_mask[i] != 0; i++) {
    }
    CHECK(i < n); /* an empty texel */
    if (i < n) {
        with_nan[i] = (float)NAN; /* empty texels may hold anything */
        CHECK_OK(lm_displacement_write(png, with_nan, GEN, GEN, gen_mask, gen, NULL));
        CHECK_STATUS(lm_displacement_write(png, with_nan, GEN, GEN, NULL, gen, &step), LM_STATUS_INVALID_ARGUMENT,
                     "values must be finite");
    }
    CHECK_STATUS(lm_displacement_write(missing, gen_image, GEN, GEN, NULL, gen, &step), LM_STATUS_IO, NULL);
    CHECK(step == -1.0);
    /* The failed write removed nothing it should not have: the last good PNG still reads. */
    CHECK_OK(lm_displacement_read(png, flat, back, n, NULL));
    for (i = 0, bad = 0; i < n; i++) bad += gen_mask[i] != 0 && fabs((double)back[i] - gen_image[i]) > 0.5 * (hi - lo) / 65535.0 + 1e-7;
    CHECK_EQ_U64(bad, 0);
done:
    remove_pair(png);
    remove_pair(exr);
    remove_pair(planar_png);
    CHECK(rmdir(dir) == 0);
    free(back);
    free(uv_a);
    free(uv_b);
    free(with_nan);
}

/* The atlas is independent of the mesh handles it came from. */
static void test_lifetimes(void) {
    LmMesh *c = make_grid(2, NULL, 0.0);
    LmAtlas *a = NULL;
    LmAtlasOptions o = lm_atlas_options_default();
    LmAtlasReport r = fresh_atlas_report();
    o.width = 32;
    o.height = 32;
    CHECK(c != NULL);
    CHECK_OK(lm_atlas_generate(c, &o, &a, NULL));
    lm_mesh_destroy(c);
    CHECK_EQ_U64(lm_atlas_triangle_count(a), 8);
    CHECK_OK(lm_atlas_report(a, flat, 32, 32, &r));
    CHECK_EQ_U64(r.charts, lm_atlas_chart_count(a));
    lm_atlas_destroy(a);
}

int main(void) {
    test_constants_and_defaults();
    if (make_fixtures()) {
        test_atlas_from_uvs();
        test_atlas_generate();
        if (gen != NULL && sph_atlas != NULL) {
            test_bake_planar();
            test_bake_generated_and_rebuild();
            test_bake_errors();
            test_rebuild_errors();
            test_faces();
            test_sphere();
            test_files();
            test_lifetimes();
        }
    }
    free(gen_image);
    free(gen_mask);
    lm_atlas_destroy(planar);
    lm_atlas_destroy(gen);
    lm_atlas_destroy(sph_atlas);
    lm_param_destroy(flat_param);
    lm_param_destroy(sph_param);
    lm_mesh_destroy(flat);
    lm_mesh_destroy(flat_detail);
    lm_mesh_destroy(flat_other);
    lm_mesh_destroy(flat_moved);
    lm_mesh_destroy(flat_bigger);
    lm_mesh_destroy(sph);
    lm_mesh_destroy(sph_detail);
    return test_summary();
}
