/*
 * Test meshes shared by the C ABI tests: octahedra whose faces are subdivided into n^2
 * triangles each, welded, and pushed onto a sphere of radius r(direction); packed copies of
 * a mesh's arrays; and exact copies of a parameterisation's arrays.
 */
#ifndef LAYERMESH_TEST_SHAPES_H
#define LAYERMESH_TEST_SHAPES_H

#include "common.h"

static const int AXES[6][3] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
/* Outward-facing octahedron faces (corners into AXES). */
static const unsigned FACES[8][3] = {{0, 2, 4}, {2, 1, 4}, {1, 3, 4}, {3, 0, 4},
                                     {2, 0, 5}, {1, 2, 5}, {3, 1, 5}, {0, 3, 5}};

typedef double (*radius_fn)(double x, double y, double z);

static inline double bumpy(double x, double y, double z) {
    return 1.0 + 0.03 * sin(3.0 * x + 1.0) * cos(2.0 * y) + 0.02 * sin(4.0 * z);
}

/* Index of lattice point (i, j) (weights n-i-j, i, j on corners c0, c1, c2) within a face: the
 * documented per-face order, row j = 0..n, then i = 0..n-j. */
static inline size_t grid_index(unsigned n, unsigned i, unsigned j) {
    return (size_t)j * (n + 1) - (size_t)j * ((size_t)j - 1) / 2 + i; /* rows 0..j-1 have n+1, n, ... */
}

/* An octahedron with every face split into n^2 triangles, on the sphere of radius r(direction)
 * (NULL = 1): 4 n^2 + 2 vertices, 8 n^2 triangles, outward-facing. NULL on failure. */
static inline LmMesh *sphere(unsigned n, radius_fn radius) {
    size_t per = (size_t)(n + 1) * (n + 2) / 2, nv = 8 * per, nt = (size_t)8 * n * n, v = 0, k = 0, f;
    float *p = (float *)malloc(nv * 3 * sizeof(float));
    uint32_t *t = (uint32_t *)malloc(nt * 3 * sizeof(uint32_t));
    LmMesh *raw = NULL, *welded = NULL;
    if (p == NULL || t == NULL) goto done;
    for (f = 0; f < 8; f++) {
        const int *A = AXES[FACES[f][0]], *B = AXES[FACES[f][1]], *C = AXES[FACES[f][2]];
        uint32_t base = (uint32_t)v;
        unsigned i, j;
        for (j = 0; j <= n; j++) {
            for (i = 0; i + j <= n; i++) {
                double q[3], len, r;
                int c;
                /* One non-zero term per component: exact, so shared vertices are bit-identical
                 * across faces (+ 0.0 turns -0.0 into 0.0) and weld with tolerance 0. */
                for (c = 0; c < 3; c++) q[c] = ((double)(n - i - j) * A[c] + (double)i * B[c] + (double)j * C[c]) / n + 0.0;
                len = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
                for (c = 0; c < 3; c++) q[c] /= len;
                r = radius ? radius(q[0], q[1], q[2]) : 1.0;
                for (c = 0; c < 3; c++) p[3 * v + c] = (float)(q[c] * r);
                v++;
            }
        }
        for (j = 0; j < n; j++) {
            for (i = 0; i + j < n; i++) {
                uint32_t a = base + (uint32_t)grid_index(n, i, j), b = base + (uint32_t)grid_index(n, i + 1, j),
                         c = base + (uint32_t)grid_index(n, i, j + 1);
                t[k++] = a; t[k++] = b; t[k++] = c;
                if (i + j + 2 <= n) {
                    uint32_t d = base + (uint32_t)grid_index(n, i + 1, j + 1);
                    t[k++] = b; t[k++] = d; t[k++] = c;
                }
            }
        }
    }
    if (v != nv || k != nt * 3) goto done;
    if (lm_mesh_create(p, nv, 0, t, nt, &raw) != LM_STATUS_OK) goto done;
    if (lm_mesh_weld(raw, 0.0, &welded, NULL, 0, NULL) != LM_STATUS_OK) welded = NULL;
done:
    lm_mesh_destroy(raw);
    free(p);
    free(t);
    return welded;
}

/* Packed positions / triangles of a mesh (malloc'ed; free them). NULL on failure. */
static inline float *positions_of(const LmMesh *m) {
    size_t n = 3 * lm_mesh_vertex_count(m);
    float *p = (float *)malloc((n ? n : 1) * sizeof(float));
    if (p != NULL && lm_mesh_copy_positions(m, p, n) != LM_STATUS_OK) {
        free(p);
        p = NULL;
    }
    return p;
}

static inline uint32_t *triangles_of(const LmMesh *m) {
    size_t n = 3 * lm_mesh_triangle_count(m);
    uint32_t *t = (uint32_t *)malloc((n ? n : 1) * sizeof(uint32_t));
    if (t != NULL && lm_mesh_copy_triangles(m, t, n) != LM_STATUS_OK) {
        free(t);
        t = NULL;
    }
    return t;
}

/* 1 if two meshes have bit-identical positions and triangles. */
static inline int same_geometry(const LmMesh *a, const LmMesh *b) {
    size_t nv = lm_mesh_vertex_count(a), nt = lm_mesh_triangle_count(a);
    float *pa, *pb;
    uint32_t *ta, *tb;
    int same;
    if (a == NULL || b == NULL || nv != lm_mesh_vertex_count(b) || nt != lm_mesh_triangle_count(b) || nv == 0) return 0;
    pa = positions_of(a);
    pb = positions_of(b);
    ta = triangles_of(a);
    tb = triangles_of(b);
    same = pa && pb && ta && tb && memcmp(pa, pb, nv * 3 * sizeof(float)) == 0 &&
           memcmp(ta, tb, nt * 3 * sizeof(uint32_t)) == 0;
    free(pa);
    free(pb);
    free(ta);
    free(tb);
    return same;
}

/* Exact copies of a parameterisation's arrays (arrays_of: n = 0 and NULL arrays on failure), for
 * comparing two parameterisations bit for bit (param.c, simplify.c). */
typedef struct Arrays {
    size_t n;
    uint32_t *triangle;
    double *alpha, *beta, *d;
    uint8_t *status;
} Arrays;

static inline void arrays_free(Arrays *a) {
    free(a->triangle);
    free(a->alpha);
    free(a->beta);
    free(a->d);
    free(a->status);
    memset(a, 0, sizeof *a);
}

static inline Arrays arrays_of(const LmParam *p) {
    Arrays a;
    size_t n = lm_param_point_count(p), m = n ? n : 1;
    a.n = n;
    a.triangle = (uint32_t *)malloc(m * sizeof(uint32_t));
    a.alpha = (double *)malloc(m * sizeof(double));
    a.beta = (double *)malloc(m * sizeof(double));
    a.d = (double *)malloc(m * sizeof(double));
    a.status = (uint8_t *)malloc(m);
    if (!a.triangle || !a.alpha || !a.beta || !a.d || !a.status ||
        lm_param_copy_f64(p, a.triangle, a.alpha, a.beta, a.d, a.status, n) != LM_STATUS_OK) {
        arrays_free(&a);
    }
    return a;
}

static inline int arrays_equal(const Arrays *a, const Arrays *b) {
    size_t n = a->n;
    return a->triangle && b->triangle && a->n == b->n && memcmp(a->triangle, b->triangle, n * 4) == 0 &&
           memcmp(a->alpha, b->alpha, n * 8) == 0 && memcmp(a->beta, b->beta, n * 8) == 0 &&
           memcmp(a->d, b->d, n * 8) == 0 && memcmp(a->status, b->status, n) == 0;
}


#endif
