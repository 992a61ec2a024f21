/*
 * C ABI tests of skeletons, motion, skins, the animated layered model and .glb export:
 * a skeleton from arrays with forward kinematics checked by hand; a skin on a sphere whose
 * bind pose gives the rest mesh exactly and whose posed vertices follow their joint; automatic
 * (bone-heat) weights; the real CesiumMan skin (weights renormalised and counted) with the CMU
 * BVH clip loaded, retargeted and played; a level-1 detail layer from a displacement image
 * animated; export to .glb and reading it back as a skin; every invalid argument with its
 * status and outputs untouched.
 */
#include "shapes.h"

#define PI 3.14159265358979323846

#ifndef LM_DATA_DIR
#define LM_DATA_DIR "../shared/data"
#endif

static const char *data_dir(void) {
    const char *d = getenv("LAYERMESH_DATA");
    return d ? d : LM_DATA_DIR;
}

static int file_exists(const char *path) {
    FILE *f = fopen(path, "rb");
    if (f) fclose(f);
    return f != NULL;
}

/* A 3-joint chain: root at (1,0,0) turned 90 degrees about z, child 1 along its parent's x
 * turned 90 more, tip 1 along the child's x: world positions (1,0,0), (1,1,0), (0,1,0). */
static LmSkeleton *chain(void) {
    const double s = sqrt(0.5);
    int32_t parents[3] = {-1, 0, 1};
    const char *names[3] = {"root", "child", "tip"};
    double rotations[12] = {0, 0, s, s, 0, 0, s, s, 0, 0, 0, 1};
    double translations[9] = {1, 0, 0, 1, 0, 0, 1, 0, 0};
    LmSkeleton *sk = NULL;
    CHECK_OK(lm_skeleton_create(3, parents, names, rotations, translations, &sk));
    return sk;
}

static void test_skeleton(void) {
    LmSkeleton *sk = chain();
    double r[12], t[9];
    CHECK_EQ_U64(lm_skeleton_joint_count(sk), 3);
    CHECK_EQ_I64(lm_skeleton_joint_parent(sk, 2), 1);
    CHECK_EQ_I64(lm_skeleton_joint_parent(sk, 0), -1);
    CHECK_EQ_I64(lm_skeleton_joint_parent(sk, 3), -2);
    CHECK_STREQ(lm_skeleton_joint_name(sk, 1), "child");
    CHECK(lm_skeleton_joint_name(sk, 9) == NULL);
    CHECK_OK(lm_skeleton_world(sk, NULL, NULL, r, t));
    CHECK_NEAR(t[3], 1.0, 1e-12);
    CHECK_NEAR(t[4], 1.0, 1e-12);
    CHECK_NEAR(t[6], 0.0, 1e-12);
    CHECK_NEAR(t[7], 1.0, 1e-12);
    /* Straighten the child and lift the root by 2: tip at (1, 4, 0). */
    {
        const double s = sqrt(0.5);
        double pr[12] = {0, 0, s, s, 0, 0, 0, 1, 0, 0, 0, 1};
        double pt[9] = {1, 2, 0, 1, 0, 0, 1, 0, 0};
        CHECK_OK(lm_skeleton_world(sk, pr, pt, r, t));
        CHECK_NEAR(t[6], 1.0, 1e-12);
        CHECK_NEAR(t[7], 4.0, 1e-12);
        pr[3] = NAN;
        t[0] = 42.0;
        CHECK_STATUS(lm_skeleton_world(sk, pr, pt, r, t), LM_STATUS_INVALID_ARGUMENT, "rotations[3] is not finite");
        CHECK(t[0] == 42.0);
    }
    /* Bad skeletons. */
    {
        int32_t cyc[2] = {1, 0};
        int32_t out_of_range[2] = {-1, 5};
        double rot[8] = {0, 0, 0, 1, 0, 0, 0, 1}, tr[6] = {0};
        const char *dup[2] = {"a", "a"};
        LmSkeleton *bad = NULL;
        CHECK_STATUS(lm_skeleton_create(2, cyc, NULL, rot, tr, &bad), LM_STATUS_INVALID_ARGUMENT, "cycle");
        CHECK_STATUS(lm_skeleton_create(2, out_of_range, NULL, rot, tr, &bad), LM_STATUS_INVALID_ARGUMENT, "parent 5");
        CHECK_STATUS(lm_skeleton_create(2, out_of_range + 0, dup, rot, tr, &bad), LM_STATUS_INVALID_ARGUMENT, NULL);
        CHECK_STATUS(lm_skeleton_create(0, cyc, NULL, rot, tr, &bad), LM_STATUS_INVALID_ARGUMENT, "joint_count");
        CHECK_STATUS(lm_skeleton_create(2, NULL, NULL, rot, tr, &bad), LM_STATUS_NULL_ARGUMENT, "parents");
        CHECK(bad == NULL);
    }
    lm_skeleton_destroy(sk);
    lm_skeleton_destroy(NULL);
}

/* A sphere of radius 1 at the origin with a 2-joint skeleton along y: vertices below y = 0 on
 * joint 0, above on joint 1, blended in between. */
static void test_skin_on_a_sphere(void) {
    LmMesh *mesh = sphere(12, NULL);
    size_t n = lm_mesh_vertex_count(mesh);
    float *p = positions_of(mesh);
    uint32_t *joints = calloc(4 * n, sizeof *joints);
    float *weights = calloc(4 * n, sizeof *weights);
    float *out = calloc(3 * n, sizeof *out);
    int32_t parents[2] = {-1, 0};
    double rot[8] = {0, 0, 0, 1, 0, 0, 0, 1}, tr[6] = {0, -0.5, 0, 0, 1, 0};
    LmSkeleton *sk = NULL;
    LmSkin *skin = NULL;
    LmWeightRepairs rep;
    size_t v;
    int exact = 1, follows = 1;
    CHECK_OK(lm_skeleton_create(2, parents, NULL, rot, tr, &sk));
    for (v = 0; v < n; v++) {
        double s = (p[3 * v + 1] + 0.5) / 1.0;
        s = s < 0 ? 0 : s > 1 ? 1 : s;
        joints[4 * v] = 0;
        joints[4 * v + 1] = 1;
        weights[4 * v] = (float)(2.0 * (1.0 - s)); /* sums of 2: renormalised */
        weights[4 * v + 1] = (float)(2.0 * s);
    }
    rep.size = sizeof rep;
    CHECK_OK(lm_skin_create(sk, mesh, joints, weights, &skin, &rep));
    CHECK_EQ_U64(rep.renormalized, n);
    CHECK_NEAR(rep.max_sum, 2.0, 1e-6);
    CHECK_EQ_U64(lm_skin_vertex_count(skin), n);
    /* Bind pose: the rest mesh bit for bit, both methods. */
    CHECK_OK(lm_skin_pose(skin, rot, NULL, LM_SKINNING_LINEAR, out, 3 * n));
    for (v = 0; v < 3 * n; v++) exact &= out[v] == p[v];
    CHECK_OK(lm_skin_pose(skin, rot, NULL, LM_SKINNING_DUAL_QUATERNION, out, 3 * n));
    for (v = 0; v < 3 * n; v++) exact &= out[v] == p[v];
    CHECK(exact);
    /* Move the root by (2, 0, 0): every vertex follows. */
    {
        double moved[6] = {2, -0.5, 0, 0, 1, 0};
        CHECK_OK(lm_skin_pose(skin, rot, moved, LM_SKINNING_DUAL_QUATERNION, out, 3 * n));
        for (v = 0; v < n; v++) follows &= fabs(out[3 * v] - (p[3 * v] + 2.0f)) < 1e-5;
        CHECK(follows);
    }
    /* Errors, outputs untouched. */
    out[0] = 42.0f;
    CHECK_STATUS(lm_skin_pose(skin, rot, NULL, 7, out, 3 * n), LM_STATUS_INVALID_ARGUMENT, "skinning method 7");
    CHECK_STATUS(lm_skin_pose(skin, rot, NULL, 0, out, 3 * n - 1), LM_STATUS_BUFFER_TOO_SMALL, NULL);
    CHECK_STATUS(lm_skin_pose(skin, NULL, NULL, 0, out, 3 * n), LM_STATUS_NULL_ARGUMENT, "rotations");
    CHECK(out[0] == 42.0f);
    joints[4] = 9;
    {
        LmSkin *bad = NULL;
        CHECK_STATUS(lm_skin_create(sk, mesh, joints, weights, &bad, NULL), LM_STATUS_INVALID_ARGUMENT, "out of range");
        weights[4] = -1.0f;
        joints[4] = 0;
        CHECK_STATUS(lm_skin_create(sk, mesh, joints, weights, &bad, NULL), LM_STATUS_INVALID_ARGUMENT, "negative");
        CHECK(bad == NULL);
    }
    /* Automatic weights: valid; joint 1 (the upper bone) takes about half of the top (heat
     * diffuses over the whole small cap) and almost none of the bottom. */
    {
        LmSkin *autos = NULL;
        uint32_t *j2 = calloc(4 * n, sizeof *j2);
        float *w2 = calloc(4 * n, sizeof *w2);
        int sums = 1, top = 1;
        CHECK_OK(lm_skin_create_automatic(sk, mesh, &autos));
        CHECK_OK(lm_skin_copy_weights(autos, j2, w2, n));
        for (v = 0; v < n; v++) {
            float s = w2[4 * v] + w2[4 * v + 1] + w2[4 * v + 2] + w2[4 * v + 3];
            sums &= fabsf(s - 1.0f) < 1e-5f && w2[4 * v + 3] >= 0.0f;
            /* Joint 1's share: slot order is largest first, so look it up. */
            {
                float w1 = j2[4 * v] == 1 ? w2[4 * v] : j2[4 * v + 1] == 1 ? w2[4 * v + 1] : 0.0f;
                if (p[3 * v + 1] > 0.999f) top &= w1 > 0.45f;
                if (p[3 * v + 1] < -0.9f) top &= w1 < 0.1f;
            }
        }
        CHECK(sums);
        CHECK(top);
        CHECK_STATUS(lm_skin_copy_weights(autos, j2, w2, n - 1), LM_STATUS_BUFFER_TOO_SMALL, NULL);
        lm_skin_destroy(autos);
        free(j2);
        free(w2);
    }
    lm_skin_destroy(skin);
    lm_skeleton_destroy(sk);
    lm_mesh_destroy(mesh);
    free(p);
    free(joints);
    free(weights);
    free(out);
}

/* CesiumMan + the CMU clip, a displacement detail, export and reload. */
static void test_real_model(void) {
    char glb[1024], bvh[1024];
    LmSkin *skin = NULL, *back = NULL;
    LmSkeleton *target = NULL;
    LmMesh *control = NULL;
    LmMotion *cmu = NULL, *played = NULL;
    LmAtlas *atlas = NULL;
    LmDetail *detail = NULL;
    LmWeightRepairs rep;
    LmAtlasOptions aopt = lm_atlas_options_default();
    float *image, *out;
    size_t i, n;
    double *r, *t;
    snprintf(glb, sizeof glb, "%s/CesiumMan.glb", data_dir());
    snprintf(bvh, sizeof bvh, "%s/cmu_01_01.bvh", data_dir());
    if (!file_exists(glb) || !file_exists(bvh)) {
        CHECK(getenv("CI") == NULL); /* the data must be there in CI */
        printf("note: %s not found; real-model tests skipped\n", glb);
        return;
    }
    rep.size = sizeof rep;
    CHECK_OK(lm_skin_load(glb, 1, &skin, &rep));
    CHECK_EQ_U64(rep.renormalized, 210);
    CHECK_EQ_U64(rep.welded_vertices, 3273 - 2338);
    CHECK_EQ_U64(lm_skin_vertex_count(skin), 2338);
    CHECK_OK(lm_skin_parts(skin, &target, &control));
    CHECK_EQ_U64(lm_skeleton_joint_count(target), 19);

    CHECK_OK(lm_motion_load(bvh, 0, &cmu));
    CHECK_EQ_U64(lm_motion_frame_count(cmu), 2752);
    CHECK_NEAR(lm_motion_frame_time(cmu), 0.0083333, 1e-7);
    CHECK_STATUS(lm_motion_load(bvh, 1, &played), LM_STATUS_INVALID_ARGUMENT, "clip_index 1");
    CHECK_OK(lm_motion_retarget(cmu, target, NULL, NULL, 0, 0.0, &played));
    CHECK_EQ_U64(lm_motion_frame_count(played), 2752);
    {
        const char *src[1] = {"NoSuchJoint"}, *dst[1] = {"joint_0"};
        LmMotion *bad = NULL;
        CHECK_STATUS(lm_motion_retarget(cmu, target, src, dst, 1, 0.0, &bad), LM_STATUS_INVALID_ARGUMENT, "NoSuchJoint");
        CHECK(bad == NULL);
    }

    /* A level-1 detail from a displacement image over a generated atlas. */
    aopt.width = 128;
    aopt.height = 128;
    CHECK_OK(lm_atlas_generate(control, &aopt, &atlas, NULL));
    image = malloc(128 * 128 * sizeof *image);
    for (i = 0; i < 128 * 128; i++) image[i] = 0.004f * (float)((int)(i % 9) - 4) / 4.0f;
    CHECK_OK(lm_detail_from_image(control, atlas, image, 128, 128, 1, &detail));
    n = lm_detail_vertex_count(detail);
    CHECK(n > 2338);
    CHECK_EQ_U64(lm_detail_triangle_count(detail), 4 * 4672);

    /* Frame 600 of the clip: the detail rides on the skinned control mesh. */
    r = malloc(19 * 4 * sizeof *r);
    t = malloc(19 * 3 * sizeof *t);
    out = malloc(3 * n * sizeof *out);
    CHECK_OK(lm_motion_pose(played, 600, r, t));
    CHECK_OK(lm_animate_frame(skin, detail, r, t, LM_SKINNING_DUAL_QUATERNION, out, 3 * n));
    {
        float lo = 1e9f, hi = -1e9f;
        for (i = 0; i < n; i++) {
            lo = out[3 * i + 1] < lo ? out[3 * i + 1] : lo;
            hi = out[3 * i + 1] > hi ? out[3 * i + 1] : hi;
        }
        CHECK(lo > -0.1f && lo < 0.7f);
        CHECK(hi - lo > 1.0f && hi - lo < 1.7f);
    }
    CHECK_STATUS(lm_motion_pose(played, 2752, r, t), LM_STATUS_INVALID_ARGUMENT, "out of range");

    /* Export with everything, then load it back as a skin. */
    CHECK_OK(lm_export_gltf("skin_test.glb", skin, detail, played, atlas, image, 128, 128));
    CHECK_OK(lm_skin_load("skin_test.glb", 0, &back, &rep));
    CHECK_EQ_U64(rep.renormalized, 0);
    CHECK(lm_skin_vertex_count(back) >= 2338 + n);
    CHECK_STATUS(lm_export_gltf("skin_test2.glb", skin, NULL, cmu, NULL, NULL, 0, 0), LM_STATUS_INVALID_ARGUMENT, "retarget it first");
    CHECK_STATUS(lm_export_gltf("skin_test2.glb", skin, NULL, NULL, atlas, NULL, 0, 0), LM_STATUS_INVALID_ARGUMENT, "both NULL");
    CHECK(!file_exists("skin_test2.glb"));
    remove("skin_test.glb");
    CHECK_STATUS(lm_skeleton_load("missing.bvh", &target), LM_STATUS_IO, "missing.bvh");
    {
        /* A malformed BVH: LM_STATUS_PARSE naming the line. */
        FILE *f = fopen("bad_skin_test.bvh", "wb");
        LmSkeleton *bad = NULL;
        CHECK(f != NULL);
        if (f) {
            fputs("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n", f);
            fclose(f);
        }
        CHECK_STATUS(lm_skeleton_load("bad_skin_test.bvh", &bad), LM_STATUS_PARSE, "line 4");
        CHECK(bad == NULL);
        remove("bad_skin_test.bvh");
    }

    free(r);
    free(t);
    free(out);
    free(image);
    lm_detail_destroy(detail);
    lm_atlas_destroy(atlas);
    lm_motion_destroy(played);
    lm_motion_destroy(cmu);
    lm_mesh_destroy(control);
    lm_skeleton_destroy(target);
    lm_skin_destroy(back);
    lm_skin_destroy(skin);
}

int main(void) {
    test_skeleton();
    test_skin_on_a_sphere();
    test_real_model();
    return test_summary();
}
