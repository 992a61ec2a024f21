/*
 * Status coverage (issue 20): provokes, through the C ABI, the status codes that the header's
 * doc comments list for each function, and prints one "PRODUCED <function> <status>" line per
 * call. tests/c_abi.rs (c_statuses) parses the header and requires every listed code to be
 * produced, except LM_STATUS_INTERNAL (a contained panic, i.e. a bug: the guard's unit test
 * covers it) and the pairs its KNOWN_GAPS list names with a reason.
 */
#include "common.h"
#include "shapes.h"

#include <sys/resource.h>
#include <sys/wait.h>

static void produced(const char *fn, LmStatus s) {
    printf("PRODUCED %s %s\n", fn, lm_status_name(s));
    fflush(stdout);
}
/* P(lm_fn, args...): calls lm_fn(args...) and records its status. */
#define P(fn, ...) produced(#fn, fn(__VA_ARGS__))

static int cancel_now(void *user, float fraction) {
    (void)user;
    (void)fraction;
    return 1;
}

static void write_text(const char *path, const char *text) {
    FILE *f = fopen(path, "wb");
    if (f != NULL) {
        fputs(text, f);
        fclose(f);
    }
}

static const char *BVH = "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
                         "  JOINT Chest\n  {\n    OFFSET 0 1 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    End Site\n    {\n      OFFSET 0 1 0\n    }\n  }\n}\n"
                         "MOTION\nFrames: 2\nFrame Time: 0.033333\n0 0 0 0 0 0 0 0 0\n0 0.1 0 10 0 0 5 0 0\n";

/* Runs `call` in a child limited to 1 GiB of address space, on an endless file. */
#define IN_SMALL_ADDRESS_SPACE(call)                                          \
    do {                                                                      \
        pid_t pid_;                                                           \
        fflush(stdout);                                                       \
        pid_ = fork();                                                        \
        if (pid_ == 0) {                                                      \
            struct rlimit lim_;                                               \
            lim_.rlim_cur = lim_.rlim_max = (rlim_t)1 << 30;                  \
            alarm(60); /* a hang (e.g. a pool forked mid-use) ends the child */ \
            if (setrlimit(RLIMIT_AS, &lim_) == 0) { call; }                   \
            fflush(stdout);                                                   \
            _exit(0);                                                         \
        }                                                                     \
        if (pid_ > 0) waitpid(pid_, NULL, 0);                                 \
    } while (0)

int main(void) {
    LmMesh *control = sphere(2, NULL), *detail = sphere(6, bumpy), *m = NULL, *grid = make_grid(3, NULL, 0.0);
    LmParam *param = NULL, *pout = NULL;
    LmAtlas *atlas = NULL, *aout = NULL;
    LmSkeleton *sk = NULL, *skout = NULL;
    LmMotion *motion = NULL, *mout = NULL;
    LmSkin *skin = NULL, *sout = NULL;
    LmDetail *det = NULL, *dout = NULL;
    LmMetroOptions mo = lm_metro_options_default(), mo_new = mo;
    LmParamOptions po = lm_param_options_default(), po_new = po;
    LmParamCheckOptions co = lm_param_check_options_default(), co_new = co;
    LmSimplifyOptions so = lm_simplify_options_default(), so_new;
    LmAtlasOptions ao = lm_atlas_options_default(), ao_new;
    LmBakeOptions bo = lm_bake_options_default(), bo_new;
    LmFitOptions fo = lm_fit_options_default(), fo_new;
    LmMetroReport mr;
    LmParamReport pr;
    LmParamCheckReport cr;
    LmTopologyReport tr;
    LmAtlasReport ar;
    LmBakeReport br;
    LmFitReport fr;
    LmSimplifyReport sr;
    static float big[1 << 20];
    static uint32_t bigu[1 << 18];
    static double bigd[1 << 16];
    static uint8_t flags[1 << 18];
    size_t nv = 0, nt = 0, np = 0;
    int32_t parents[2] = {-1, 0};
    double rot[8] = {0, 0, 0, 1, 0, 0, 0, 1}, trn[6] = {0, 0, 0, 0, 1, 0}, zero_q[8] = {0};
    uint32_t *joints = NULL;
    float *weights = NULL;
    const float tri_p[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0}, nan_p[9] = {0, 0, 0, 1, 0, 0, 0, NAN, 0};
    const uint32_t tri_t[3] = {0, 1, 2}, bad_t[3] = {0, 1, 7};
    size_t v;
    uint32_t w = 0, h = 0;

    memset(&mr, 0, sizeof mr);
    mr.size = sizeof mr;
    memset(&pr, 0, sizeof pr);
    pr.size = sizeof pr;
    memset(&cr, 0, sizeof cr);
    cr.size = sizeof cr;
    memset(&tr, 0, sizeof tr);
    tr.size = sizeof tr;
    memset(&ar, 0, sizeof ar);
    ar.size = sizeof ar;
    memset(&br, 0, sizeof br);
    br.size = sizeof br;
    memset(&fr, 0, sizeof fr);
    fr.size = sizeof fr;
    memset(&sr, 0, sizeof sr);
    sr.size = sizeof sr;
    /* Options "from a newer header": a larger size with non-zero bytes beyond ours is
     * UNSUPPORTED; reading past the struct is avoided by embedding it in a larger buffer. */
    mo_new.size = sizeof mo + 8;
    po_new.size = sizeof po + 8;
    co_new.size = sizeof co + 8;
    CHECK(control != NULL && detail != NULL && grid != NULL);
    nv = lm_mesh_vertex_count(detail);
    nt = lm_mesh_triangle_count(detail);

    /* --- lm_mesh_* --- */
    P(lm_mesh_create, tri_p, 3, 0, tri_t, 1, &m);
    lm_mesh_destroy(m);
    P(lm_mesh_create, NULL, 3, 0, tri_t, 1, &m);
    P(lm_mesh_create, nan_p, 3, 0, tri_t, 1, &m);
    P(lm_mesh_create, tri_p, 3, 0, bad_t, 1, &m);
    P(lm_mesh_create, tri_p, (size_t)UINT32_MAX, 0, tri_t, 1, &m); /* allocation refused before reading */
    P(lm_mesh_create_with_attributes, tri_p, 3, 0, NULL, 0, NULL, 0, tri_t, 1, &m);
    lm_mesh_destroy(m);
    P(lm_mesh_create_with_attributes, tri_p, 3, 0, tri_p, 5, NULL, 0, tri_t, 1, &m);
    P(lm_mesh_create_with_attributes, NULL, 3, 0, NULL, 0, NULL, 0, tri_t, 1, &m);
    P(lm_mesh_create_with_attributes, tri_p, 3, 0, NULL, 0, NULL, 0, bad_t, 1, &m);
    P(lm_mesh_create_with_attributes, tri_p, (size_t)UINT32_MAX, 0, NULL, 0, NULL, 0, tri_t, 1, &m);
    P(lm_mesh_create_typed, tri_p, LM_POSITIONS_F32, 3, 0, tri_t, LM_INDICES_U32, 1, 0, &m);
    lm_mesh_destroy(m);
    P(lm_mesh_create_typed, NULL, LM_POSITIONS_F32, 3, 0, tri_t, LM_INDICES_U32, 1, 0, &m);
    P(lm_mesh_create_typed, nan_p, LM_POSITIONS_F32, 3, 0, tri_t, LM_INDICES_U32, 1, 0, &m);
    P(lm_mesh_create_typed, tri_p, LM_POSITIONS_F32, 3, 0, bad_t, LM_INDICES_U32, 1, 0, &m);
    P(lm_mesh_create_typed, tri_p, LM_POSITIONS_F32, (size_t)UINT32_MAX, 0, tri_t, LM_INDICES_U32, 1, 0, &m);
    P(lm_mesh_copy_positions, detail, big, 3 * nv);
    P(lm_mesh_copy_positions, NULL, big, 3 * nv);
    P(lm_mesh_copy_positions, detail, (float *)(void *)((char *)big + 1), 3 * nv);
    P(lm_mesh_copy_positions, detail, big, 2);
    P(lm_mesh_copy_triangles, detail, bigu, 3 * nt);
    P(lm_mesh_copy_triangles, NULL, bigu, 3 * nt);
    P(lm_mesh_copy_triangles, detail, (uint32_t *)(void *)((char *)bigu + 1), 3 * nt);
    P(lm_mesh_copy_triangles, detail, bigu, 2);
    {
        float uv[6] = {0, 0, 1, 0, 0, 1}, nrm[9] = {0, 0, 1, 0, 0, 1, 0, 0, 1};
        LmMesh *a = NULL;
        CHECK_OK(lm_mesh_create_with_attributes(tri_p, 3, 0, uv, 0, nrm, 0, tri_t, 1, &a));
        P(lm_mesh_copy_uvs, a, big, 6);
        P(lm_mesh_copy_uvs, NULL, big, 6);
        P(lm_mesh_copy_uvs, detail, big, 6); /* no uvs */
        P(lm_mesh_copy_uvs, a, big, 2);
        P(lm_mesh_copy_normals, a, big, 9);
        P(lm_mesh_copy_normals, NULL, big, 9);
        P(lm_mesh_copy_normals, detail, big, 9);
        P(lm_mesh_copy_normals, a, big, 2);
        P(lm_mesh_copy_vertex_normals, a, big, 9);
        P(lm_mesh_copy_vertex_normals, NULL, big, 9);
        P(lm_mesh_copy_vertex_normals, a, (float *)(void *)((char *)big + 2), 9);
        P(lm_mesh_copy_vertex_normals, a, big, 2);
        lm_mesh_destroy(a);
    }
    P(lm_mesh_save, detail, "st_mesh.obj");
    P(lm_mesh_save, NULL, "st_mesh.obj");
    P(lm_mesh_save, detail, "");
    P(lm_mesh_save, detail, "st_mesh.xyz");
    P(lm_mesh_save, detail, "no-such-dir/st_mesh.obj");
    P(lm_mesh_load, "st_mesh.obj", &m);
    lm_mesh_destroy(m);
    P(lm_mesh_load, NULL, &m);
    P(lm_mesh_load, "", &m);
    P(lm_mesh_load, "st_mesh.xyz", &m);
    P(lm_mesh_load, "missing.obj", &m);
    write_text("st_bad.obj", "v 0 0 0\nf 1 2 3\n");
    P(lm_mesh_load, "st_bad.obj", &m);
    {
        LmLoadReport lr;
        memset(&lr, 0, sizeof lr);
        lr.size = sizeof lr;
        P(lm_mesh_load_with_report, "st_mesh.obj", &m, &lr);
        lm_mesh_destroy(m);
        P(lm_mesh_load_with_report, NULL, &m, &lr);
        P(lm_mesh_load_with_report, "", &m, &lr);
        P(lm_mesh_load_with_report, "st_mesh.xyz", &m, &lr);
        P(lm_mesh_load_with_report, "missing.obj", &m, &lr);
        P(lm_mesh_load_with_report, "st_bad.obj", &m, &lr);
    }
    if (getenv("LM_UNDER_VALGRIND") == NULL && getenv("LM_UNDER_ASAN") == NULL && symlink("/dev/zero", "st_endless.obj") == 0) {
        symlink("/dev/zero", "st_endless.lmp");
        symlink("/dev/zero", "st_endless.bvh");
        symlink("/dev/zero", "st_endless.glb");
        symlink("/dev/zero", "st_endless.png");
        symlink("/dev/zero", "st_endless.png.json");
        IN_SMALL_ADDRESS_SPACE(P(lm_mesh_load, "st_endless.obj", &m));
        IN_SMALL_ADDRESS_SPACE({
            LmLoadReport lr;
            lr.size = sizeof lr;
            P(lm_mesh_load_with_report, "st_endless.obj", &m, &lr);
        });
        IN_SMALL_ADDRESS_SPACE(P(lm_param_load, "st_endless.lmp", &pout));
        IN_SMALL_ADDRESS_SPACE(P(lm_skeleton_load, "st_endless.bvh", &skout));
        IN_SMALL_ADDRESS_SPACE(P(lm_motion_load, "st_endless.bvh", 0, &mout));
        IN_SMALL_ADDRESS_SPACE(P(lm_skin_load, "st_endless.glb", 0, &sout, NULL));
        IN_SMALL_ADDRESS_SPACE(P(lm_displacement_read_size, "st_endless.png", &w, &h));
        IN_SMALL_ADDRESS_SPACE(P(lm_displacement_read, "st_endless.png", control, big, 4, &aout));
        IN_SMALL_ADDRESS_SPACE(P(lm_pipeline_run, "st_endless.obj", "st_pipe_oom", NULL, NULL, NULL, NULL));
        remove("st_endless.obj");
        remove("st_endless.lmp");
        remove("st_endless.bvh");
        remove("st_endless.glb");
        remove("st_endless.png");
        remove("st_endless.png.json");
    }
    P(lm_mesh_topology, detail, &tr);
    P(lm_mesh_topology, NULL, &tr);
    tr.size = 3;
    P(lm_mesh_topology, detail, &tr);
    tr.size = sizeof tr;
    {
        LmWeldReport wr;
        memset(&wr, 0, sizeof wr);
        wr.size = sizeof wr;
        P(lm_mesh_weld, detail, 0.0, &m, NULL, 0, &wr);
        lm_mesh_destroy(m);
        P(lm_mesh_weld, NULL, 0.0, &m, NULL, 0, &wr);
        P(lm_mesh_weld, detail, -1.0, &m, NULL, 0, &wr);
        P(lm_mesh_weld, detail, 0.0, &m, bigu, 2, &wr);
        P(lm_mesh_weld, detail, 10.0, &m, NULL, 0, &wr); /* everything merges: no triangle left */
    }

    /* --- lm_metro --- */
    mo.face_samples = 1000;
    P(lm_metro, control, detail, &mo, &mr);
    P(lm_metro, NULL, detail, &mo, &mr);
    mo.flags = 0;
    P(lm_metro, control, detail, &mo, &mr);
    mo = lm_metro_options_default();
    mo.progress = cancel_now;
    P(lm_metro, control, detail, &mo, &mr);
    {
        unsigned char buf[sizeof(LmMetroOptions) + 16];
        memset(buf, 1, sizeof buf);
        memcpy(buf, &mo_new, sizeof mo_new);
        P(lm_metro, control, detail, (const LmMetroOptions *)(void *)buf, &mr);
    }

    /* --- lm_param_* --- */
    P(lm_param_build, control, detail, &po, &param, &pr);
    P(lm_param_build, NULL, detail, &po, &pout, &pr);
    po.max_abs_d = -1.0;
    P(lm_param_build, control, detail, &po, &pout, &pr);
    po = lm_param_options_default();
    po.progress = cancel_now;
    P(lm_param_build, control, detail, &po, &pout, &pr);
    po = lm_param_options_default();
    {
        unsigned char buf[sizeof(LmParamOptions) + 16];
        memset(buf, 1, sizeof buf);
        memcpy(buf, &po_new, sizeof po_new);
        P(lm_param_build, control, detail, (const LmParamOptions *)(void *)buf, &pout, &pr);
        P(lm_param_build_points, control, tri_p, 3, 0, (const LmParamOptions *)(void *)buf, &pout, &pr);
        P(lm_param_build_points, control, (const float *)(void *)((const char *)tri_p + 1), 3, 0, (const LmParamOptions *)(void *)buf, &pout, &pr);
    }
    P(lm_param_build_points, control, tri_p, 3, 0, &po, &pout, &pr);
    lm_param_destroy(pout);
    P(lm_param_build_points, NULL, tri_p, 3, 0, &po, &pout, &pr);
    P(lm_param_build_points, control, nan_p, 3, 0, &po, &pout, &pr);
    P(lm_param_build_points, control, tri_p, (size_t)UINT32_MAX, 0, &po, &pout, &pr);
    po.progress = cancel_now;
    P(lm_param_build_points, control, big, 20000, 0, &po, &pout, &pr);
    po = lm_param_options_default();
    np = lm_param_point_count(param);
    P(lm_param_copy, param, bigu, big, big + np, big + 2 * np, flags, np);
    P(lm_param_copy, NULL, bigu, big, big + np, big + 2 * np, flags, np);
    P(lm_param_copy, param, (uint32_t *)(void *)((char *)bigu + 1), big, big + np, big + 2 * np, flags, np);
    P(lm_param_copy, param, bigu, big, big + np, big + 2 * np, flags, 1);
    P(lm_param_copy_f64, param, bigu, bigd, bigd + np, bigd + 2 * np, flags, np);
    P(lm_param_copy_f64, NULL, bigu, bigd, bigd + np, bigd + 2 * np, flags, np);
    P(lm_param_copy_f64, param, bigu, (double *)(void *)((char *)bigd + 4), bigd + np, bigd + 2 * np, flags, np);
    P(lm_param_copy_f64, param, bigu, bigd, bigd + np, bigd + 2 * np, flags, 1);
    P(lm_param_report, param, &pr);
    P(lm_param_report, NULL, &pr);
    pr.size = 3;
    P(lm_param_report, param, &pr);
    pr.size = sizeof pr;
    P(lm_param_control, param, &m);
    lm_mesh_destroy(m);
    P(lm_param_control, NULL, &m);
    P(lm_param_rebuild, param, control, big, 3 * np);
    P(lm_param_rebuild, NULL, control, big, 3 * np);
    P(lm_param_rebuild, param, detail, big, 3 * np);
    P(lm_param_rebuild, param, control, big, 2);
    co.fold_samples = 1000;
    P(lm_param_check, param, detail, &co, &cr);
    P(lm_param_check, NULL, detail, &co, &cr);
    P(lm_param_check, param, control, &co, &cr);
    co.progress = cancel_now;
    P(lm_param_check, param, detail, &co, &cr);
    P(lm_param_check_triangles, param, detail, &co, flags, nt);
    co = lm_param_check_options_default();
    P(lm_param_check_triangles, param, detail, &co, flags, nt);
    P(lm_param_check_triangles, NULL, detail, &co, flags, nt);
    P(lm_param_check_triangles, param, control, &co, flags, nt);
    P(lm_param_check_triangles, param, detail, &co, flags, 1);
    {
        unsigned char buf[sizeof(LmParamCheckOptions) + 16];
        memset(buf, 1, sizeof buf);
        memcpy(buf, &co_new, sizeof co_new);
        P(lm_param_check, param, detail, (const LmParamCheckOptions *)(void *)buf, &cr);
        P(lm_param_check_triangles, param, detail, (const LmParamCheckOptions *)(void *)buf, flags, nt);
    }
    P(lm_param_save, param, "st.lmp");
    P(lm_param_save, NULL, "st.lmp");
    P(lm_param_save, param, "");
    P(lm_param_save, param, "no-such-dir/st.lmp");
    P(lm_param_load, "st.lmp", &pout);
    lm_param_destroy(pout);
    P(lm_param_load, NULL, &pout);
    P(lm_param_load, "", &pout);
    P(lm_param_load, "missing.lmp", &pout);
    P(lm_param_load, "st_bad.obj", &pout);

    /* --- lm_simplify_injective --- */
    so.target_triangles = 40;
    so.flags = LM_SIMPLIFY_NO_METRO;
    so.fold_samples = 100;
    so_new = so;
    P(lm_simplify_injective, detail, &so, NULL, NULL, &m, &pout, &sr);
    lm_mesh_destroy(m);
    lm_param_destroy(pout);
    P(lm_simplify_injective, NULL, &so, NULL, NULL, &m, &pout, &sr);
    P(lm_simplify_injective, detail, NULL, NULL, NULL, &m, &pout, &sr); /* no stopping criterion */
    P(lm_simplify_injective, detail, &so, cancel_now, NULL, &m, &pout, &sr);
    {
        /* Two triangles sharing an edge the wrong way round (inconsistent orientation) are an
         * invalid mesh? No: a non-manifold one is NOT_MANIFOLD; the fin of hostile.c. */
        float p[7][3] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}, {1, 1, 0}};
        uint32_t t[9][3];
        LmMesh *fin = NULL;
        memcpy(t, FACES, sizeof FACES);
        t[8][0] = 0, t[8][1] = 2, t[8][2] = 6;
        CHECK_OK(lm_mesh_create(&p[0][0], 7, 0, &t[0][0], 9, &fin));
        P(lm_simplify_injective, fin, &so, NULL, NULL, &m, &pout, &sr);
        lm_mesh_destroy(fin);
    }
    {
        unsigned char buf[sizeof(LmSimplifyOptions) + 16];
        memset(buf, 1, sizeof buf);
        so_new.size = sizeof so + 8;
        memcpy(buf, &so_new, sizeof so_new);
        P(lm_simplify_injective, detail, (const LmSimplifyOptions *)(void *)buf, NULL, NULL, &m, &pout, &sr);
    }

    /* --- lm_visual_hull: a 16 x 16 square seen from +z and from +x --- */
    {
        static unsigned char sq[32 * 32];
        LmCamera hc[2];
        LmImage hi[2];
        LmHullOptions ho = lm_hull_options_default(), ho_new;
        LmHullReport hr;
        int i, y;
        memset(hc, 0, sizeof hc);
        memset(hi, 0, sizeof hi);
        for (y = 8; y < 24; y++) memset(&sq[32 * y + 8], 255, 16);
        for (i = 0; i < 2; i++) {
            hc[i].size = (uint32_t)sizeof hc[i];
            hc[i].k[0] = 40.0, hc[i].k[2] = 15.5, hc[i].k[4] = 40.0, hc[i].k[5] = 15.5, hc[i].k[8] = 1.0;
            hc[i].t[2] = 3.0;
            hi[i].size = (uint32_t)sizeof hi[i];
            hi[i].width = hi[i].height = 32;
            hi[i].pixels = sq;
        }
        hc[0].r[0] = 1.0, hc[0].r[4] = -1.0, hc[0].r[8] = -1.0; /* at (0, 0, 3) looking down -z */
        hc[1].r[2] = -1.0, hc[1].r[4] = -1.0, hc[1].r[6] = -1.0; /* at (3, 0, 0) looking down -x */
        hr.size = (uint32_t)sizeof hr;
        ho.resolution = 16;
        P(lm_visual_hull, hc, hi, 2, &ho, NULL, NULL, &m, &hr);
        lm_mesh_destroy(m);
        m = NULL;
        P(lm_visual_hull, NULL, hi, 2, &ho, NULL, NULL, &m, &hr);
        P(lm_visual_hull, hc, hi, 1, &ho, NULL, NULL, &m, &hr);
        P(lm_visual_hull, hc, hi, 2, &ho, cancel_now, NULL, &m, &hr);
        ho_new = ho;
        {
            unsigned char buf[sizeof(LmHullOptions) + 16];
            memset(buf, 1, sizeof buf);
            ho_new.size = sizeof ho + 8;
            memcpy(buf, &ho_new, sizeof ho_new);
            P(lm_visual_hull, hc, hi, 2, (const LmHullOptions *)(void *)buf, NULL, NULL, &m, &hr);
        }
        if (getenv("LM_UNDER_VALGRIND") == NULL && getenv("LM_UNDER_ASAN") == NULL) {
            /* 2048 cells along each side of a cube: 8.6 GB of labels in 1 GiB of address space.
             * A thread count not used before (its pool is made in the child). */
            ho.resolution = 2048;
            ho.use_bounds = 1;
            ho.bounds[0] = ho.bounds[1] = ho.bounds[2] = -1.0;
            ho.bounds[3] = ho.bounds[4] = ho.bounds[5] = 1.0;
            ho.num_threads = 5;
            IN_SMALL_ADDRESS_SPACE(P(lm_visual_hull, hc, hi, 2, &ho, NULL, NULL, &m, &hr));
        }
    }

    /* --- atlas and displacement --- */
    ao.width = 64;
    ao.height = 64;
    P(lm_atlas_generate, control, &ao, &atlas, &ar);
    P(lm_atlas_generate, NULL, &ao, &aout, &ar);
    ao.gutter_texels = 1e20;
    P(lm_atlas_generate, control, &ao, &aout, &ar);
    ao.gutter_texels = 2.0;
    ao_new = ao;
    {
        unsigned char buf[sizeof(LmAtlasOptions) + 16];
        memset(buf, 1, sizeof buf);
        ao_new.size = sizeof ao + 8;
        memcpy(buf, &ao_new, sizeof ao_new);
        P(lm_atlas_generate, control, (const LmAtlasOptions *)(void *)buf, &aout, &ar);
    }
    P(lm_atlas_from_mesh_uvs, control, &aout); /* no uvs */
    P(lm_atlas_from_mesh_uvs, NULL, &aout);
    {
        float uv[6] = {0, 0, 1, 0, 0, 1};
        float flat[6] = {0, 0, 1, 0, 2, 0};
        LmMesh *a = NULL;
        CHECK_OK(lm_mesh_create_with_attributes(tri_p, 3, 0, uv, 0, NULL, 0, tri_t, 1, &a));
        P(lm_atlas_from_mesh_uvs, a, &aout);
        lm_atlas_destroy(aout);
        P(lm_atlas_from_corner_uvs, a, uv, 1, &aout);
        lm_atlas_destroy(aout);
        P(lm_atlas_from_corner_uvs, NULL, uv, 1, &aout);
        P(lm_atlas_from_corner_uvs, a, uv, 2, &aout);
        P(lm_atlas_from_corner_uvs, a, flat, 1, &aout);
        flat[0] = NAN;
        P(lm_atlas_from_corner_uvs, a, flat, 1, &aout);
        P(lm_atlas_from_corner_uvs, a, (const float *)(void *)((const char *)uv + 2), 1, &aout);
        lm_mesh_destroy(a);
    }
    P(lm_atlas_report, atlas, control, 64, 64, &ar);
    P(lm_atlas_report, NULL, control, 64, 64, &ar);
    P(lm_atlas_report, atlas, control, 0, 64, &ar);
    P(lm_atlas_report, atlas, detail, 64, 64, &ar);
    P(lm_atlas_copy_uvs, atlas, big, 6 * lm_mesh_triangle_count(control));
    P(lm_atlas_copy_uvs, NULL, big, 6);
    P(lm_atlas_copy_uvs, atlas, (float *)(void *)((char *)big + 1), 6 * lm_mesh_triangle_count(control));
    P(lm_atlas_copy_uvs, atlas, big, 1);
    P(lm_atlas_copy_charts, atlas, bigu, lm_mesh_triangle_count(control));
    P(lm_atlas_copy_charts, NULL, bigu, 4);
    P(lm_atlas_copy_charts, atlas, (uint32_t *)(void *)((char *)bigu + 1), lm_mesh_triangle_count(control));
    P(lm_atlas_copy_charts, atlas, bigu, 1);
    {
        LmParam *cp = NULL;
        CHECK_OK(lm_param_build(control, detail, NULL, &cp, NULL));
        P(lm_displacement_bake, cp, control, detail, atlas, 64, 64, &bo, big, flags, 64 * 64, &br);
        P(lm_displacement_bake, NULL, control, detail, atlas, 64, 64, &bo, big, flags, 64 * 64, &br);
        P(lm_displacement_bake, cp, control, detail, atlas, 0, 64, &bo, big, flags, 64 * 64, &br);
        P(lm_displacement_bake, cp, control, detail, atlas, 64, 64, &bo, big, flags, 10, &br);
        P(lm_displacement_bake, cp, control, detail, atlas, 1u << 20, 1u << 20, &bo, big, flags, (size_t)1 << 40, &br);
        P(lm_displacement_bake, cp, grid, detail, atlas, 64, 64, &bo, big, flags, 64 * 64, &br); /* atlas for another mesh */
        if (getenv("LM_UNDER_VALGRIND") == NULL && getenv("LM_UNDER_ASAN") == NULL) {
            /* The largest image, in 1 GiB of address space: its buffers cannot be allocated.
             * A thread count not used before: its pool is made in the child (forked pools have
             * no threads). */
            bo.num_threads = 3;
            IN_SMALL_ADDRESS_SPACE(P(lm_displacement_bake, cp, control, detail, atlas, LM_ATLAS_MAX_SIZE, LM_ATLAS_MAX_SIZE,
                                     &bo, big, flags, (size_t)LM_ATLAS_MAX_SIZE * LM_ATLAS_MAX_SIZE, &br));
            bo.num_threads = 0;
        }
        bo.progress = cancel_now;
        P(lm_displacement_bake, cp, control, detail, atlas, 64, 64, &bo, big, flags, 64 * 64, &br);
        bo = lm_bake_options_default();
        bo_new = bo;
        {
            unsigned char buf[sizeof(LmBakeOptions) + 16];
            memset(buf, 1, sizeof buf);
            bo_new.size = sizeof bo + 8;
            memcpy(buf, &bo_new, sizeof bo_new);
            P(lm_displacement_bake, cp, control, detail, atlas, 64, 64, (const LmBakeOptions *)(void *)buf, big, flags, 64 * 64, &br);
            P(lm_displacement_bake_faces, cp, control, detail, 1, (const LmBakeOptions *)(void *)buf, big, flags, 1 << 18, &br);
        }
        P(lm_displacement_bake_faces, cp, control, detail, 1, &bo, big, flags, 1 << 18, &br);
        P(lm_displacement_bake_faces, NULL, control, detail, 1, &bo, big, flags, 1 << 18, &br);
        P(lm_displacement_bake_faces, cp, control, detail, 99, &bo, big, flags, 1 << 18, &br);
        P(lm_displacement_bake_faces, cp, control, detail, 1, &bo, big, flags, 1, &br);
        bo.progress = cancel_now;
        P(lm_displacement_bake_faces, cp, control, detail, 1, &bo, big, flags, 1 << 18, &br);
        bo = lm_bake_options_default();
        lm_param_destroy(cp);
    }
    for (v = 0; v < 64 * 64; v++) big[v] = 0.01f;
    P(lm_displacement_rebuild, control, atlas, big, 64, 64, 1, &m);
    lm_mesh_destroy(m);
    P(lm_displacement_rebuild, NULL, atlas, big, 64, 64, 1, &m);
    P(lm_displacement_rebuild, control, atlas, big, 64, 64, 99, &m);
    P(lm_displacement_rebuild, grid, atlas, big, 64, 64, 1, &m);
    P(lm_displacement_rebuild_faces, control, big, lm_displacement_face_samples(1) * lm_mesh_triangle_count(control), 1, &m);
    lm_mesh_destroy(m);
    P(lm_displacement_rebuild_faces, NULL, big, 10, 1, &m);
    P(lm_displacement_rebuild_faces, control, big, 10, 1, &m);
    P(lm_displacement_write, "st_map.png", big, 64, 64, NULL, atlas, NULL);
    P(lm_displacement_write, NULL, big, 64, 64, NULL, atlas, NULL);
    P(lm_displacement_write, "st_map.png", big, 0, 64, NULL, atlas, NULL);
    P(lm_displacement_write, "st_map.bmp", big, 64, 64, NULL, atlas, NULL);
    P(lm_displacement_write, "no-such-dir/st_map.png", big, 64, 64, NULL, atlas, NULL);
    P(lm_displacement_read_size, "st_map.png", &w, &h);
    P(lm_displacement_read_size, NULL, &w, &h);
    P(lm_displacement_read_size, "", &w, &h);
    P(lm_displacement_read_size, "st_map.bmp", &w, &h);
    P(lm_displacement_read_size, "missing.png", &w, &h);
    write_text("st_badmap.png", "not a png");
    write_text("st_badmap.png.json", "{}");
    P(lm_displacement_read_size, "st_badmap.png", &w, &h);
    P(lm_displacement_read, "st_map.png", control, big, 64 * 64, &aout);
    lm_atlas_destroy(aout);
    P(lm_displacement_read, NULL, control, big, 64 * 64, &aout);
    P(lm_displacement_read, "", control, big, 64 * 64, &aout);
    P(lm_displacement_read, "st_map.bmp", control, big, 64 * 64, &aout);
    P(lm_displacement_read, "missing.png", control, big, 64 * 64, &aout);
    P(lm_displacement_read, "st_badmap.png", control, big, 64 * 64, &aout);
    P(lm_displacement_read, "st_map.png", control, big, 10, &aout);
    P(lm_displacement_read, "st_map.png", grid, big, 64 * 64, &aout);

    /* --- lm_fit --- */
    fo.flags = LM_FIT_NO_METRO;
    fo.matching = LM_FIT_MATCHING_CLOSEST_POINT;
    CHECK_OK(lm_mesh_copy_positions(detail, big, 3 * nv));
    P(lm_fit, control, big, nv, 0, &fo, NULL, NULL, &m, &fr);
    lm_mesh_destroy(m);
    P(lm_fit, NULL, big, nv, 0, &fo, NULL, NULL, &m, &fr);
    P(lm_fit, control, nan_p, 3, 0, &fo, NULL, NULL, &m, &fr);
    P(lm_fit, control, big, nv, 0, &fo, cancel_now, NULL, &m, &fr);
    P(lm_fit, control, tri_p, (size_t)UINT32_MAX, 0, &fo, NULL, NULL, &m, &fr);
    fo.final_iterations = 1;
    fo.iterations_per_level = 1;
    fo.tolerance = 0.0;
    m = NULL;
    P(lm_fit, control, big, nv, 0, &fo, NULL, NULL, &m, &fr);
    lm_mesh_destroy(m);
    m = NULL;
    P(lm_fit_mesh, control, detail, &fo, NULL, NULL, &m, &fr);
    lm_mesh_destroy(m);
    fo = lm_fit_options_default();
    fo.flags = LM_FIT_NO_METRO;
    fo.matching = LM_FIT_MATCHING_CLOSEST_POINT;
    fo_new = fo;
    {
        unsigned char buf[sizeof(LmFitOptions) + 16];
        memset(buf, 1, sizeof buf);
        fo_new.size = sizeof fo + 8;
        memcpy(buf, &fo_new, sizeof fo_new);
        P(lm_fit, control, big, nv, 0, (const LmFitOptions *)(void *)buf, NULL, NULL, &m, &fr);
        P(lm_fit_mesh, control, detail, (const LmFitOptions *)(void *)buf, NULL, NULL, &m, &fr);
    }
    P(lm_fit_mesh, control, detail, &fo, NULL, NULL, &m, &fr);
    lm_mesh_destroy(m);
    P(lm_fit_mesh, NULL, detail, &fo, NULL, NULL, &m, &fr);
    P(lm_fit_mesh, control, detail, &fo, cancel_now, NULL, &m, &fr);
    fo.shape_weight = -1.0;
    P(lm_fit_mesh, control, detail, &fo, NULL, NULL, &m, &fr);
    fo = lm_fit_options_default();

    /* --- skeleton, motion, skin, detail, export --- */
    P(lm_skeleton_create, 2, parents, NULL, rot, trn, &sk);
    P(lm_skeleton_create, 2, NULL, NULL, rot, trn, &skout);
    P(lm_skeleton_create, 2, parents, NULL, zero_q, trn, &skout);
    P(lm_skeleton_create, (size_t)1 << 40, parents, NULL, rot, trn, &skout);
    write_text("st.bvh", BVH);
    write_text("st_bad.bvh", "HIERARCHY\nROOT\n");
    P(lm_skeleton_load, "st.bvh", &skout);
    lm_skeleton_destroy(skout);
    P(lm_skeleton_load, NULL, &skout);
    write_text("st.xyz", "x");
    P(lm_skeleton_load, "st.xyz", &skout);
    P(lm_skeleton_load, "missing.bvh", &skout);
    P(lm_skeleton_load, "st_bad.bvh", &skout);
    P(lm_skeleton_world, sk, NULL, NULL, bigd, bigd + 8);
    P(lm_skeleton_world, NULL, NULL, NULL, bigd, bigd + 8);
    P(lm_skeleton_world, sk, zero_q, NULL, bigd, bigd + 8);
    P(lm_motion_load, "st.bvh", 0, &motion);
    P(lm_motion_load, NULL, 0, &mout);
    P(lm_motion_load, "st.bvh", 3, &mout);
    P(lm_motion_load, "st.xyz", 0, &mout);
    P(lm_motion_load, "missing.bvh", 0, &mout);
    P(lm_motion_load, "st_bad.bvh", 0, &mout);
    P(lm_motion_skeleton, motion, &skout);
    lm_skeleton_destroy(skout);
    P(lm_motion_skeleton, NULL, &skout);
    P(lm_motion_pose, motion, 1, bigd, bigd + 8);
    P(lm_motion_pose, NULL, 1, bigd, bigd + 8);
    P(lm_motion_pose, motion, 9, bigd, bigd + 8);
    {
        LmSkeleton *ms = NULL;
        const char *src[1] = {"Hips"}, *dst[1] = {"nobody"}, *same[2] = {"Hips", "Chest"};
        CHECK_OK(lm_motion_skeleton(motion, &ms));
        P(lm_motion_retarget, motion, ms, NULL, NULL, 0, 1.0, &mout);
        lm_motion_destroy(mout);
        mout = NULL;
        P(lm_motion_retarget, motion, ms, same, same, 2, 1.0, &mout);
        lm_motion_destroy(mout);
        P(lm_motion_retarget, NULL, ms, NULL, NULL, 0, 1.0, &mout);
        P(lm_motion_retarget, motion, ms, src, dst, 1, 1.0, &mout);
        P(lm_motion_retarget, motion, ms, NULL, NULL, (size_t)1 << 40, 1.0, &mout);
        lm_skeleton_destroy(ms);
    }
    nv = lm_mesh_vertex_count(control);
    /* Room for the grid's 25 vertices too. */
    joints = (uint32_t *)calloc(4 * (nv + 25), sizeof *joints);
    weights = (float *)calloc(4 * (nv + 25), sizeof *weights);
    for (v = 0; v < nv + 25 && weights != NULL; v++) weights[4 * v] = 1.0f;
    P(lm_skin_create, sk, control, joints, weights, &skin, NULL);
    P(lm_skin_create, NULL, control, joints, weights, &sout, NULL);
    if (weights != NULL) weights[0] = -1.0f;
    P(lm_skin_create, sk, control, joints, weights, &sout, NULL);
    if (weights != NULL) weights[0] = 1.0f;
    P(lm_skin_create_automatic, sk, control, &sout);
    lm_skin_destroy(sout);
    P(lm_skin_create_automatic, NULL, control, &sout);
    {
        int32_t one[1] = {-1};
        double r1[4] = {0, 0, 0, 1}, t1[3] = {0, 0, 0};
        LmSkeleton *point = NULL;
        CHECK_OK(lm_skeleton_create(1, one, NULL, r1, t1, &point));
        P(lm_skin_create_automatic, point, control, &sout); /* no bone of positive length */
        lm_skeleton_destroy(point);
    }
    P(lm_export_gltf, "st.glb", skin, NULL, NULL, NULL, NULL, 0, 0);
    P(lm_export_gltf, NULL, skin, NULL, NULL, NULL, NULL, 0, 0);
    P(lm_export_gltf, "st.glb", skin, NULL, NULL, atlas, NULL, 0, 0);
    P(lm_export_gltf, "no-such-dir/st.glb", skin, NULL, NULL, NULL, NULL, 0, 0);
    {
        LmSkin *gs = NULL;
        LmMesh *gm = NULL;
        P(lm_export_gltf, "st.glb", skin, NULL, NULL, atlas, big, 64, 64);
        CHECK_OK(lm_skin_create(sk, grid, joints, weights, &gs, NULL)); /* 25 vertices: weights suffice */
        P(lm_export_gltf, "st.glb", gs, NULL, NULL, atlas, big, 64, 64);  /* atlas of another mesh */
        lm_skin_destroy(gs);
        lm_mesh_destroy(gm);
    }
    {
        /* The pipeline on the bumpy sphere (288 triangles) with small settings. */
        LmPipelineOptions plo = lm_pipeline_options_default(), plo_bad;
        LmPipelineReport plr;
        unsigned char raw[sizeof(LmPipelineOptions) + 8];
        char jbuf[8];
        size_t jlen = 0;
        memset(&plr, 0, sizeof plr);
        plr.size = sizeof plr;
        plo.faces = 100;
        plo.map_size = 64;
        plo.level = 1;
        plo.metro_samples = 1000;
        plo.fold_samples = 500;
        plo.picture_size = 64;
        plo.animation_pictures = 1;
        CHECK_OK(lm_mesh_save(detail, "st_pipe_scan.obj"));
        P(lm_pipeline_run, "st_pipe_scan.obj", "st_pipe_out", &plo, NULL, NULL, &plr);
        P(lm_pipeline_run, NULL, "st_pipe_x", &plo, NULL, NULL, &plr);
        plo_bad = plo;
        plo_bad.size = 4;
        P(lm_pipeline_run, "st_pipe_scan.obj", "st_pipe_x", &plo_bad, NULL, NULL, &plr);
        memset(raw, 0, sizeof raw);
        plo_bad = plo;
        plo_bad.size = (uint32_t)sizeof raw;
        memcpy(raw, &plo_bad, sizeof plo_bad);
        P(lm_pipeline_run, "st_pipe_scan.obj", "st_pipe_x", (const LmPipelineOptions *)(const void *)raw, NULL, NULL, &plr);
        P(lm_pipeline_run, "missing.obj", "st_pipe_x", &plo, NULL, NULL, &plr);
        P(lm_pipeline_run, "st_bad.obj", "st_pipe_x", &plo, NULL, NULL, &plr);
        write_text("st_pipe_fin.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nv 0 -1 0\nf 1 2 3\nf 1 2 4\nf 1 2 5\n");
        P(lm_pipeline_run, "st_pipe_fin.obj", "st_pipe_x", &plo, NULL, NULL, &plr); /* an edge of 3 triangles */
        P(lm_pipeline_run, "st_pipe_scan.obj", "st_pipe_x", &plo, cancel_now, NULL, &plr);
        P(lm_pipeline_report_json, "st_pipe_out", NULL, 0, &jlen);
        P(lm_pipeline_report_json, NULL, NULL, 0, &jlen);
        P(lm_pipeline_report_json, "st_pipe_out", NULL, 8, &jlen);
        P(lm_pipeline_report_json, "st_pipe_none", jbuf, sizeof jbuf, &jlen);
        write_text("report.json", "{\"generator\": \"another tool\"}");
        P(lm_pipeline_report_json, ".", jbuf, sizeof jbuf, &jlen);
        remove("report.json");
        P(lm_pipeline_report_json, "st_pipe_out", jbuf, sizeof jbuf, &jlen);
        remove("st_pipe_fin.obj");
        remove("st_pipe_scan.obj");
        CHECK(system("rm -rf st_pipe_out") == 0);
    }
    P(lm_skin_load, "st.glb", 0, &sout, NULL);
    lm_skin_destroy(sout);
    P(lm_skin_load, NULL, 0, &sout, NULL);
    P(lm_skin_load, "st.xyz", 0, &sout, NULL);
    P(lm_skin_load, "missing.glb", 0, &sout, NULL);
    P(lm_skin_load, "st_bad.obj", 0, &sout, NULL);
    write_text("st_bad.glb", "glTF garbage");
    P(lm_skin_load, "st_bad.glb", 0, &sout, NULL);
    P(lm_skin_parts, skin, &skout, &m);
    lm_skeleton_destroy(skout);
    lm_mesh_destroy(m);
    P(lm_skin_parts, NULL, &skout, &m);
    P(lm_skin_copy_weights, skin, bigu, big, nv);
    P(lm_skin_copy_weights, NULL, bigu, big, nv);
    P(lm_skin_copy_weights, skin, (uint32_t *)(void *)((char *)bigu + 1), big, nv);
    P(lm_skin_copy_weights, skin, bigu, big, 1);
    P(lm_skin_pose, skin, rot, NULL, LM_SKINNING_LINEAR, big, 3 * nv);
    P(lm_skin_pose, NULL, rot, NULL, LM_SKINNING_LINEAR, big, 3 * nv);
    P(lm_skin_pose, skin, rot, NULL, 77, big, 3 * nv);
    P(lm_skin_pose, skin, rot, NULL, LM_SKINNING_LINEAR, big, 1);
    CHECK_OK(lm_param_build(control, detail, NULL, &pout, NULL));
    P(lm_detail_from_param, pout, detail, &det);
    P(lm_detail_from_param, NULL, detail, &dout);
    P(lm_detail_from_param, pout, control, &dout);
    lm_param_destroy(pout);
    P(lm_detail_from_image, control, atlas, big, 64, 64, 1, &dout);
    lm_detail_destroy(dout);
    P(lm_detail_from_image, NULL, atlas, big, 64, 64, 1, &dout);
    P(lm_detail_from_image, control, atlas, big, 64, 64, 99, &dout);
    P(lm_detail_from_image, grid, atlas, big, 64, 64, 1, &dout);
    P(lm_detail_copy_triangles, det, bigu, 3 * lm_detail_triangle_count(det));
    P(lm_detail_copy_triangles, NULL, bigu, 3);
    P(lm_detail_copy_triangles, det, (uint32_t *)(void *)((char *)bigu + 1), 3 * lm_detail_triangle_count(det));
    P(lm_detail_copy_triangles, det, bigu, 1);
    P(lm_animate_frame, skin, det, rot, NULL, LM_SKINNING_LINEAR, big, 3 * lm_detail_vertex_count(det));
    P(lm_animate_frame, NULL, det, rot, NULL, LM_SKINNING_LINEAR, big, 3 * lm_detail_vertex_count(det));
    P(lm_animate_frame, skin, det, rot, NULL, 77, big, 3 * lm_detail_vertex_count(det));
    P(lm_animate_frame, skin, det, rot, NULL, LM_SKINNING_LINEAR, big, 1);

    remove("st_mesh.obj");
    remove("st_bad.obj");
    remove("st.lmp");
    remove("st_map.png");
    remove("st_map.png.json");
    remove("st_badmap.png");
    remove("st_badmap.png.json");
    remove("st.bvh");
    remove("st_bad.bvh");
    remove("st.glb");
    remove("st.xyz");
    remove("st_bad.glb");
    free(joints);
    free(weights);
    lm_detail_destroy(det);
    lm_skin_destroy(skin);
    lm_motion_destroy(motion);
    lm_skeleton_destroy(sk);
    lm_atlas_destroy(atlas);
    lm_param_destroy(param);
    lm_mesh_destroy(grid);
    lm_mesh_destroy(control);
    lm_mesh_destroy(detail);
    return test_summary();
}
