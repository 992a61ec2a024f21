/*
 * C ABI tests of lm_mesh_create_typed: double positions and int32/uint64/int64 indices, packed
 * and strided (records inside larger structs), against lm_mesh_create of the same values, and
 * every error it documents.
 */
#include "common.h"

/* A regular octahedron: vertices on the axes, 8 outward-facing triangles. */
static const float OCTA_P[6 * 3] = {
    1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1,
};
static const uint32_t OCTA_T[8 * 3] = {
    0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4, 2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5,
};

/* A vertex struct with other fields around the position (read with a stride). */
typedef struct {
    double weight;
    double p[3];
} Vertex;

typedef struct {
    int32_t v[3];
    int32_t material;
} Face;

/* 1 if the mesh has exactly the octahedron's positions and triangles. */
static int is_octahedron(const LmMesh *m) {
    float p[18];
    uint32_t t[24];
    if (m == NULL || lm_mesh_vertex_count(m) != 6 || lm_mesh_triangle_count(m) != 8) return 0;
    if (lm_mesh_copy_positions(m, p, 18) != LM_STATUS_OK || lm_mesh_copy_triangles(m, t, 24) != LM_STATUS_OK) return 0;
    return memcmp(p, OCTA_P, sizeof p) == 0 && memcmp(t, OCTA_T, sizeof t) == 0;
}

static void test_types_and_strides(void) {
    double p64[18];
    int64_t t64[24];
    uint64_t tu64[24];
    int32_t t32[24];
    Vertex verts[6];
    Face faces[8];
    LmMesh *m = NULL;
    int i;
    for (i = 0; i < 18; i++) p64[i] = OCTA_P[i];
    for (i = 0; i < 24; i++) {
        t64[i] = OCTA_T[i];
        tu64[i] = OCTA_T[i];
        t32[i] = (int32_t)OCTA_T[i];
    }
    for (i = 0; i < 6; i++) {
        verts[i].weight = 0.5;
        memcpy(verts[i].p, &p64[3 * i], sizeof verts[i].p);
    }
    for (i = 0; i < 8; i++) {
        memcpy(faces[i].v, &t32[3 * i], sizeof faces[i].v);
        faces[i].material = -7; /* never read */
    }

    CHECK_OK(lm_mesh_create_typed(OCTA_P, LM_POSITIONS_F32, 6, 0, OCTA_T, LM_INDICES_U32, 8, 0, &m));
    CHECK(is_octahedron(m));
    lm_mesh_destroy(m);
    m = NULL;
    CHECK_OK(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 0, t64, LM_INDICES_I64, 8, 0, &m));
    CHECK(is_octahedron(m));
    lm_mesh_destroy(m);
    m = NULL;
    CHECK_OK(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 24, tu64, LM_INDICES_U64, 8, 24, &m));
    CHECK(is_octahedron(m));
    lm_mesh_destroy(m);
    m = NULL;
    /* positions inside structs (stride 32, offset 8), faces with a 4th field (stride 16) */
    CHECK_OK(lm_mesh_create_typed(verts[0].p, LM_POSITIONS_F64, 6, sizeof(Vertex), faces[0].v, LM_INDICES_I32, 8,
                                  sizeof(Face), &m));
    CHECK(is_octahedron(m));
    lm_mesh_destroy(m);
}

static void test_errors(void) {
    double p64[18];
    int64_t t64[24];
    uint64_t tu64[24];
    LmMesh *m = NULL;
    int i;
    for (i = 0; i < 18; i++) p64[i] = OCTA_P[i];
    for (i = 0; i < 24; i++) {
        t64[i] = OCTA_T[i];
        tu64[i] = OCTA_T[i];
    }
    CHECK_STATUS(lm_mesh_create_typed(NULL, LM_POSITIONS_F64, 6, 0, t64, LM_INDICES_I64, 8, 0, &m),
                 LM_STATUS_NULL_ARGUMENT, "positions");
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 0, NULL, LM_INDICES_I64, 8, 0, &m),
                 LM_STATUS_NULL_ARGUMENT, "triangles");
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 0, t64, LM_INDICES_I64, 8, 0, NULL),
                 LM_STATUS_NULL_ARGUMENT, "out_mesh");
    CHECK_STATUS(lm_mesh_create_typed(p64, 2, 6, 0, t64, LM_INDICES_I64, 8, 0, &m), LM_STATUS_INVALID_ARGUMENT,
                 "position_type 2");
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 0, t64, 4, 8, 0, &m), LM_STATUS_INVALID_ARGUMENT,
                 "index_type 4");
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 12, t64, LM_INDICES_I64, 8, 0, &m),
                 LM_STATUS_INVALID_ARGUMENT, "stride_bytes 12");
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 28, t64, LM_INDICES_I64, 8, 0, &m),
                 LM_STATUS_INVALID_ARGUMENT, "stride_bytes 28");
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 0, t64, LM_INDICES_I64, 8, 20, &m),
                 LM_STATUS_INVALID_ARGUMENT, "triangles stride_bytes 20");
    CHECK_STATUS(lm_mesh_create_typed((const char *)p64 + 4, LM_POSITIONS_F64, 5, 0, t64, LM_INDICES_I64, 1, 0, &m),
                 LM_STATUS_INVALID_ARGUMENT, "8-byte aligned");
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, (size_t)UINT32_MAX + 1, 0, t64, LM_INDICES_I64, 8, 0, &m),
                 LM_STATUS_INVALID_ARGUMENT, "exceeds the limit");
    p64[7] = 1e300; /* finite, beyond float */
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 0, t64, LM_INDICES_I64, 8, 0, &m),
                 LM_STATUS_INVALID_ARGUMENT, "positions[2].y is not finite as a float");
    p64[7] = NAN;
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 0, t64, LM_INDICES_I64, 8, 0, &m),
                 LM_STATUS_INVALID_ARGUMENT, "positions[2].y is not finite");
    p64[7] = 1;
    t64[14] = -1;
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 0, t64, LM_INDICES_I64, 8, 0, &m),
                 LM_STATUS_INVALID_MESH, "triangles[4] corner 2 is -1: indices must be >= 0");
    t64[14] = 6;
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 0, t64, LM_INDICES_I64, 8, 0, &m),
                 LM_STATUS_INVALID_MESH, "references vertex 6");
    tu64[3] = (uint64_t)1 << 33;
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 6, 0, tu64, LM_INDICES_U64, 8, 0, &m),
                 LM_STATUS_INVALID_MESH, "triangles[1] corner 0 is 8589934592: above the largest");
    CHECK_STATUS(lm_mesh_create_typed(p64, LM_POSITIONS_F64, 0, 0, t64, LM_INDICES_I64, 0, 0, &m),
                 LM_STATUS_INVALID_MESH, NULL);
    CHECK(m == NULL); /* never written on failure */
}

int main(void) {
    test_types_and_strides();
    test_errors();
    return test_summary();
}
