/*
 * Helpers of the displacement C test (tests/c/displacement.c): its meshes, report checks
 * and error measures against the analytic height field. Included by that one program.
 */
#ifndef LAYERMESH_TEST_DISPLACEMENT_HELPERS_H
#define LAYERMESH_TEST_DISPLACEMENT_HELPERS_H

#include "shapes.h"

/* ---------------------------------------------------------------------------------------- */
/* Meshes                                                                                   */

static double height(double x, double y) { return 0.05 * sin(2.0 * x) * cos(3.0 * y) + 0.02 * x * y; }

/* A copy of `m` moved by dz along z and, if `swap_quad` is set, with the first two triangles
 * (one quad of make_grid: (a,b,c), (a,c,d)) re-split along the other diagonal: the same counts,
 * another topology. */
static LmMesh *variant(const LmMesh *m, float dz, int swap_quad) {
    size_t nv = lm_mesh_vertex_count(m), nt = lm_mesh_triangle_count(m), i;
    float *p = positions_of(m);
    uint32_t *t = triangles_of(m);
    LmMesh *out = NULL;
    if (p != NULL && t != NULL && nt >= 2) {
        for (i = 0; i < nv; i++) p[3 * i + 2] += dz;
        if (swap_quad) {
            uint32_t a = t[0], b = t[1], c = t[2], d = t[5];
            t[0] = a; t[1] = b; t[2] = d;
            t[3] = b; t[4] = c; t[5] = d;
        }
        if (lm_mesh_create(p, nv, 0, t, nt, &out) != LM_STATUS_OK) out = NULL;
    }
    free(p);
    free(t);
    return out;
}

/* ---------------------------------------------------------------------------------------- */
/* Progress                                                                                 */

#include "recorder.h"

/* ---------------------------------------------------------------------------------------- */
/* Helpers                                                                                  */

static char atlas_sentinel_byte;
#define LM_SENTINEL_ATLAS ((LmAtlas *)(void *)&atlas_sentinel_byte)

static LmBakeReport fresh_bake_report(void) {
    LmBakeReport r;
    memset(&r, 0, sizeof r);
    r.size = (uint32_t)sizeof r;
    return r;
}

static LmAtlasReport fresh_atlas_report(void) {
    LmAtlasReport r;
    memset(&r, 0, sizeof r);
    r.size = (uint32_t)sizeof r;
    return r;
}

/* Texels whose mask has `bit`. */
static uint64_t count_bit(const uint8_t *mask, size_t n, uint8_t bit) {
    uint64_t c = 0;
    size_t i;
    for (i = 0; i < n; i++) c += (mask[i] & bit) != 0;
    return c;
}

/* The report identities every bake satisfies, and the mask agreeing with the counts. */
static void check_bake_report(const LmBakeReport *r, const uint8_t *mask, size_t n, uint64_t expected_total) {
    CHECK_EQ_U64(r->size, sizeof *r);
    CHECK_EQ_U64(r->reserved0, 0);
    CHECK_EQ_U64(r->samples + r->empty, expected_total);
    CHECK_EQ_U64(r->covered + r->filled + r->unfilled, r->samples);
    CHECK_EQ_U64(r->filled, r->ray_filled + r->diffused);
    CHECK(r->fold <= r->covered);
    CHECK_NEAR(r->coverage_fraction, (double)r->covered / (double)r->samples, 1e-15);
    CHECK(r->min_d <= r->max_d);
    CHECK(r->pairs > 0 && r->pairs_skipped + r->pairs_distorted <= r->pairs);
    if (mask != NULL) {
        CHECK_EQ_U64(count_bit(mask, n, LM_BAKE_COVERED), r->covered);
        CHECK_EQ_U64(count_bit(mask, n, LM_BAKE_GUTTER), r->gutter);
        CHECK_EQ_U64(count_bit(mask, n, LM_BAKE_FOLD), r->fold);
        CHECK_EQ_U64(count_bit(mask, n, LM_BAKE_RAY_FILLED), r->ray_filled);
        CHECK_EQ_U64(count_bit(mask, n, LM_BAKE_DIFFUSED), r->diffused);
    }
}

/* The value of face t's lattice point k steps (of n) from its corner holding vertex a towards
 * its corner holding vertex b. */
static float edge_value(const float *values, size_t per_face, unsigned n, const uint32_t *tris, size_t t, uint32_t a,
                        uint32_t b, unsigned k) {
    unsigned w[3] = {0, 0, 0}, c;
    for (c = 0; c < 3; c++) {
        if (tris[3 * t + c] == a) w[c] = n - k;
        if (tris[3 * t + c] == b) w[c] = k;
    }
    return values[t * per_face + grid_index(n, w[1], w[2])];
}

/* Compares every lattice point on every edge shared by two faces (corners included) in both
 * faces' arrays, bit for bit. Returns the number of mismatches; *compared counts the pairs. */
static size_t shared_sample_mismatches(const LmMesh *control, const void *values, size_t elem, unsigned level,
                                       size_t *compared) {
    size_t nt = lm_mesh_triangle_count(control), per = lm_displacement_face_samples(level), bad = 0, t, u;
    unsigned n = 1u << level, e, f, k;
    uint32_t *tris = triangles_of(control);
    *compared = 0;
    if (tris == NULL) return 1;
    for (t = 0; t < nt; t++) {
        for (u = t + 1; u < nt; u++) {
            for (e = 0; e < 3; e++) {
                uint32_t a = tris[3 * t + e], b = tris[3 * t + (e + 1) % 3];
                for (f = 0; f < 3; f++) {
                    uint32_t c = tris[3 * u + f], d = tris[3 * u + (f + 1) % 3];
                    if (!((c == a && d == b) || (c == b && d == a))) continue;
                    for (k = 0; k <= n; k++) {
                        if (elem == sizeof(float)) {
                            float x = edge_value((const float *)values, per, n, tris, t, a, b, k);
                            float y = edge_value((const float *)values, per, n, tris, u, a, b, k);
                            bad += memcmp(&x, &y, sizeof x) != 0;
                        } else {
                            /* Masks: same layout, one byte each (read through a float-sized index). */
                            const uint8_t *m = (const uint8_t *)values;
                            unsigned w1[3] = {0, 0, 0}, w2[3] = {0, 0, 0}, c2;
                            for (c2 = 0; c2 < 3; c2++) {
                                if (tris[3 * t + c2] == a) w1[c2] = n - k;
                                if (tris[3 * t + c2] == b) w1[c2] = k;
                                if (tris[3 * u + c2] == a) w2[c2] = n - k;
                                if (tris[3 * u + c2] == b) w2[c2] = k;
                            }
                            bad += m[t * per + grid_index(n, w1[1], w1[2])] != m[u * per + grid_index(n, w2[1], w2[2])];
                        }
                        (*compared)++;
                    }
                }
            }
        }
    }
    free(tris);
    return bad;
}

/* Largest |value - height| over a flat control's per-face lattice points. */
static double faces_height_error(const LmMesh *control, const float *values, unsigned level) {
    size_t nt = lm_mesh_triangle_count(control), per = lm_displacement_face_samples(level), t;
    unsigned n = 1u << level, i, j;
    float *p = positions_of(control);
    uint32_t *tris = triangles_of(control);
    double worst = 0.0;
    if (p == NULL || tris == NULL) worst = 1e9;
    for (t = 0; p && tris && t < nt; t++) {
        const float *c0 = &p[3 * tris[3 * t]], *c1 = &p[3 * tris[3 * t + 1]], *c2 = &p[3 * tris[3 * t + 2]];
        for (j = 0; j <= n; j++) {
            for (i = 0; i + j <= n; i++) {
                double w0 = (double)(n - i - j) / n, w1 = (double)i / n, w2 = (double)j / n;
                double x = w0 * c0[0] + w1 * c1[0] + w2 * c2[0], y = w0 * c0[1] + w1 * c1[1] + w2 * c2[1];
                double e = fabs((double)values[t * per + grid_index(n, i, j)] - height(x, y));
                if (!(e <= worst)) worst = e;
            }
        }
    }
    free(p);
    free(tris);
    return worst;
}

/* Largest |z - dz - height(x, y)| over a mesh's vertices (a rebuilt flat surface). */
static double mesh_height_error(const LmMesh *m, double dz) {
    size_t nv = lm_mesh_vertex_count(m), i;
    float *p = positions_of(m);
    double worst = 0.0;
    if (p == NULL) return 1e9;
    for (i = 0; i < nv; i++) {
        double e = fabs((double)p[3 * i + 2] - dz - height(p[3 * i], p[3 * i + 1]));
        if (!(e <= worst)) worst = e;
    }
    free(p);
    return worst;
}

/* Largest | |x| - bumpy(x / |x|) | over a mesh's vertices (a rebuilt bumpy sphere). */
static double mesh_radius_error(const LmMesh *m) {
    size_t nv = lm_mesh_vertex_count(m), i;
    float *p = positions_of(m);
    double worst = 0.0;
    if (p == NULL) return 1e9;
    for (i = 0; i < nv; i++) {
        double x = p[3 * i], y = p[3 * i + 1], z = p[3 * i + 2], r = sqrt(x * x + y * y + z * z);
        double e = fabs(r - bumpy(x / r, y / r, z / r));
        if (!(e <= worst)) worst = e;
    }
    free(p);
    return worst;
}

/* Largest distance between corresponding vertices of two meshes (same vertex count). */
static double max_vertex_distance(const LmMesh *a, const LmMesh *b) {
    size_t nv = lm_mesh_vertex_count(a), i;
    float *pa = positions_of(a), *pb = positions_of(b);
    double worst = 0.0;
    if (pa == NULL || pb == NULL || nv != lm_mesh_vertex_count(b)) worst = 1e9;
    for (i = 0; pa && pb && worst < 1e9 && i < nv; i++) {
        double dx = pa[3 * i] - pb[3 * i], dy = pa[3 * i + 1] - pb[3 * i + 1], dz = pa[3 * i + 2] - pb[3 * i + 2];
        double d = sqrt(dx * dx + dy * dy + dz * dz);
        if (!(d <= worst)) worst = d;
    }
    free(pa);
    free(pb);
    return worst;
}

/* The edge of a texel in mesh units: sqrt(surface area / texels the charts cover). Error
 * bounds of image rebuilds scale with it. */
static double texel_size(const LmAtlas *atlas, const LmMesh *control, uint32_t side) {
    LmAtlasReport r;
    LmTopologyReport t;
    memset(&r, 0, sizeof r);
    r.size = (uint32_t)sizeof r;
    memset(&t, 0, sizeof t);
    t.size = (uint32_t)sizeof t;
    if (lm_atlas_report(atlas, control, side, side, &r) != LM_STATUS_OK || lm_mesh_topology(control, &t) != LM_STATUS_OK)
        return 0.0;
    return sqrt(t.area / (r.utilisation * side * side));
}

#endif
