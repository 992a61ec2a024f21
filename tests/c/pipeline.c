/*
 * C ABI tests of lm_pipeline_run, lm_pipeline_options_default and lm_pipeline_report_json on a
 * small generated scan (a bumpy subdivided octahedron, 1,152 triangles, written as OBJ): the
 * report's figures against independent definitions (Euler's formula, the scan's bounding box,
 * the files on disk, lm_metro of the written level against the scan), progress, cancellation
 * (the output directory untouched), errors naming the stage, determinism across thread counts.
 */
#include "common.h"
#include "shapes.h"

#include <dirent.h>
#include <sys/stat.h>
#include <sys/types.h>

#include "recorder.h"

static char tmp[64];
static char scan_path[256];

static void path_in(char *out, size_t cap, const char *name) { snprintf(out, cap, "%s/%s", tmp, name); }

/* The small options every run here uses (seconds natively, tens of seconds under valgrind). */
static LmPipelineOptions small_options(void) {
    LmPipelineOptions o = lm_pipeline_options_default();
    o.faces = 100;
    o.map_size = 64;
    o.level = 1;
    o.metro_samples = 2000;
    o.fold_samples = 2000;
    o.picture_size = 64;
    o.animation_pictures = 1;
    return o;
}

/* Regular files under `dir`, recursively; -1 if it cannot be read. */
static int count_files(const char *dir) {
    DIR *d = opendir(dir);
    struct dirent *e;
    int n = 0;
    if (d == NULL) return -1;
    while ((e = readdir(d)) != NULL) {
        char p[512];
        struct stat st;
        if (strcmp(e->d_name, ".") == 0 || strcmp(e->d_name, "..") == 0) continue;
        snprintf(p, sizeof p, "%s/%s", dir, e->d_name);
        if (stat(p, &st) != 0) continue;
        if (S_ISDIR(st.st_mode)) {
            int k = count_files(p);
            n += k < 0 ? 0 : k;
        } else if (S_ISREG(st.st_mode)) {
            n++;
        }
    }
    closedir(d);
    return n;
}

/* Entries directly in `dir` (files and directories); -1 if it cannot be read. */
static int count_entries(const char *dir) {
    DIR *d = opendir(dir);
    struct dirent *e;
    int n = 0;
    if (d == NULL) return -1;
    while ((e = readdir(d)) != NULL) {
        if (strcmp(e->d_name, ".") != 0 && strcmp(e->d_name, "..") != 0) n++;
    }
    closedir(d);
    return n;
}

/* The whole file (malloc'ed, NUL-terminated) and its length; NULL on failure. */
static char *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    char *buf;
    long n;
    if (f == NULL) return NULL;
    if (fseek(f, 0, SEEK_END) != 0 || (n = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        fclose(f);
        return NULL;
    }
    buf = (char *)malloc((size_t)n + 1);
    if (buf != NULL && fread(buf, 1, (size_t)n, f) != (size_t)n) {
        free(buf);
        buf = NULL;
    }
    fclose(f);
    if (buf != NULL) {
        buf[n] = '\0';
        if (len) *len = (size_t)n;
    }
    return buf;
}

static int same_file(const char *a, const char *b) {
    size_t la = 0, lb = 0;
    char *x = read_file(a, &la), *y = read_file(b, &lb);
    int same = x != NULL && y != NULL && la == lb && memcmp(x, y, la) == 0;
    free(x);
    free(y);
    return same;
}

/* The number after `"key": ` at or after `from` in pretty-printed JSON; NAN if absent. The
 * report prints the shortest round-trip form, so the value is the report's double exactly. */
static double json_number(const char *from, const char *key) {
    char pat[64];
    const char *at;
    if (from == NULL) return NAN;
    snprintf(pat, sizeof pat, "\"%s\": ", key);
    at = strstr(from, pat);
    return at == NULL ? NAN : strtod(at + strlen(pat), NULL);
}

static void write_text(const char *path, const char *text) {
    FILE *f = fopen(path, "wb");
    if (f != NULL) {
        fputs(text, f);
        fclose(f);
    }
}

static LmPipelineReport fresh_report(void) {
    LmPipelineReport r;
    memset(&r, 0, sizeof r);
    r.size = (uint32_t)sizeof r;
    return r;
}

static void test_options_default(void) {
    LmPipelineOptions o = lm_pipeline_options_default();
    CHECK_EQ_U64(o.size, sizeof(LmPipelineOptions));
    CHECK_EQ_U64(o.faces, 1500);
    CHECK_EQ_U64(o.map_size, 0);
    CHECK_EQ_U64(o.level, 3);
    CHECK_EQ_U64(o.metro_samples, 200000);
    CHECK_EQ_U64(o.fold_samples, 100000);
    CHECK_EQ_U64(o.chain_joints, 6);
    CHECK_EQ_U64(o.picture_size, 640);
    CHECK_EQ_U64(o.animation_pictures, 4);
    CHECK_EQ_U64(o.num_threads, 0);
    CHECK(o.up[0] == 0.0 && o.up[1] == 1.0 && o.up[2] == 0.0);
    CHECK(o.cycle_seconds == 2.0 && o.cycle_degrees == 15.0);
    CHECK(o.fold_guard == 1.0); /* the fold guard is on by default */
    CHECK(o.map_step == LM_MAP_STEP_AUTO);
    CHECK(o.template_path == NULL && o.motion_path == NULL);
    CHECK(LM_PIPELINE_PATH_NO_TEMPLATE == 0 && LM_PIPELINE_PATH_TEMPLATE == 1);
}

/* A full run with 1 thread and one with 2: figures, progress, files, JSON, determinism. */
static void test_run(const LmMesh *scan) {
    char out1[256], out2[256], a[512], b[512];
    LmPipelineOptions o = small_options();
    LmPipelineReport r = fresh_report(), r2 = fresh_report();
    static Recorder rec;
    float *p = positions_of(scan);
    size_t nv = lm_mesh_vertex_count(scan), i;
    double lo[3] = {1e30, 1e30, 1e30}, hi[3] = {-1e30, -1e30, -1e30}, diag;
    int k, on_disk;
    struct stat st;

    path_in(out1, sizeof out1, "out1");
    path_in(out2, sizeof out2, "out2");
    recorder_init(&rec);
    o.num_threads = 1;
    CHECK_OK(lm_pipeline_run(scan_path, out1, &o, record_progress, &rec, &r));
    CHECK_EQ_U64(r.size, sizeof r);
    CHECK_EQ_U64(r.path, LM_PIPELINE_PATH_NO_TEMPLATE);
    CHECK(r.seconds > 0.0);
    /* The injective simplification reaches the target on a sphere; a closed genus-0 mesh has
     * V = F/2 + 2 (Euler). */
    CHECK_EQ_U64(r.control_triangles, 100);
    CHECK_EQ_U64(r.control_vertices, r.control_triangles / 2 + 2);
    CHECK_EQ_U64(r.map_size, 64);
    CHECK_EQ_U64(r.level, 1);
    CHECK(r.forward.samples >= 2000 && r.backward.samples >= 2000);
    CHECK(r.forward.max >= r.forward.rms && r.forward.rms >= r.forward.mean && r.forward.mean > 0.0);
    CHECK(r.hausdorff == (r.forward.max > r.backward.max ? r.forward.max : r.backward.max));
    /* The diagonal is the scan's bounding-box diagonal. */
    CHECK(p != NULL);
    if (p != NULL) {
        for (i = 0; i < nv; i++) {
            for (k = 0; k < 3; k++) {
                if (p[3 * i + k] < lo[k]) lo[k] = p[3 * i + k];
                if (p[3 * i + k] > hi[k]) hi[k] = p[3 * i + k];
            }
        }
    }
    free(p);
    diag = sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                (hi[2] - lo[2]) * (hi[2] - lo[2]));
    CHECK_NEAR(r.diagonal, diag, 1e-6 * diag);
    /* Level 1 of a 100-triangle control on a bumpy unit sphere: within 1 % of the diagonal. */
    CHECK(r.forward.mean / r.diagonal < 0.01 && r.backward.mean / r.diagonal < 0.01);

    /* Sizes and files against the disk: the report lists every file but report.json and
     * report.md (which hold the list). */
    path_in(a, sizeof a, "scan.obj");
    CHECK(stat(a, &st) == 0 && (uint64_t)st.st_size == r.scan_file_bytes);
    snprintf(a, sizeof a, "%s/control.obj", out1);
    CHECK(stat(a, &st) == 0 && (uint64_t)st.st_size == r.control_obj_bytes);
    snprintf(a, sizeof a, "%s/displacement.png", out1);
    CHECK(stat(a, &st) == 0 && (uint64_t)st.st_size == r.displacement_png_bytes);
    snprintf(a, sizeof a, "%s/layered.glb", out1);
    CHECK(stat(a, &st) == 0 && (uint64_t)st.st_size == r.layered_glb_bytes);
    snprintf(a, sizeof a, "%s/model.glb", out1);
    CHECK(stat(a, &st) == 0 && (uint64_t)st.st_size == r.model_glb_bytes);
    CHECK(r.model_glb_bytes > r.layered_glb_bytes);
    snprintf(a, sizeof a, "%s/report.json", out1);
    CHECK(stat(a, &st) == 0 && (uint64_t)st.st_size + 1 == r.report_json_bytes);
    on_disk = count_files(out1);
    CHECK_EQ_I64(on_disk, (int64_t)r.file_count + 2);
    CHECK(r.scan_binary_ply_bytes > 0);

    /* The control mesh on disk is the one the report describes; lm_metro of the written level
     * against the scan agrees with the report's figures (other samples: within 25 %). */
    {
        LmMesh *control = NULL, *level = NULL;
        LmMetroOptions mo = lm_metro_options_default();
        LmMetroReport mr;
        memset(&mr, 0, sizeof mr);
        mr.size = (uint32_t)sizeof mr;
        snprintf(a, sizeof a, "%s/control.obj", out1);
        CHECK_OK(lm_mesh_load(a, &control));
        if (control != NULL) {
            CHECK_EQ_U64(lm_mesh_triangle_count(control), r.control_triangles);
            CHECK_EQ_U64(lm_mesh_vertex_count(control), r.control_vertices);
        }
        snprintf(a, sizeof a, "%s/level1.obj", out1);
        CHECK_OK(lm_mesh_load(a, &level));
        if (level != NULL) {
            CHECK_EQ_U64(lm_mesh_triangle_count(level), 4 * r.control_triangles);
            mo.face_samples = 20000;
            CHECK_OK(lm_metro(scan, level, &mo, &mr));
            CHECK_NEAR(mr.forward.mean, r.forward.mean, 0.25 * r.forward.mean);
            CHECK_NEAR(mr.backward.mean, r.backward.mean, 0.25 * r.backward.mean);
            CHECK_NEAR(mr.diagonal, r.diagonal, 1e-6 * r.diagonal);
        }
        lm_mesh_destroy(control);
        lm_mesh_destroy(level);
    }

    /* Progress: one monotone fraction over the whole run, ending at exactly 1.0. */
    CHECK(rec.calls >= 5 && rec.calls <= MAX_CALLS);
    CHECK_EQ_I64(rec.wrong_user, 0);
    CHECK(recorder_monotone_ending_at_one(&rec));
    CHECK(rec.calls > 0 && rec.fractions[0] >= 0.0f && rec.fractions[0] < 0.1f);

    /* The full report as JSON: size query, too small, exact fit, equal to report.json. */
    {
        size_t need = 0, len = 0, flen = 0;
        char *buf, *file;
        CHECK_OK(lm_pipeline_report_json(out1, NULL, 0, &need));
        CHECK_EQ_U64(need, r.report_json_bytes);
        buf = (char *)malloc(need);
        CHECK(buf != NULL);
        if (buf != NULL) {
            memset(buf, 'x', need);
            CHECK_STATUS(lm_pipeline_report_json(out1, buf, need - 1, &len), LM_STATUS_BUFFER_TOO_SMALL, "needed");
            CHECK(buf[0] == 'x');
            CHECK_OK(lm_pipeline_report_json(out1, buf, need, &len));
            CHECK_EQ_U64(len, need);
            CHECK_EQ_U64(strlen(buf), need - 1);
            snprintf(a, sizeof a, "%s/report.json", out1);
            file = read_file(a, &flen);
            CHECK(file != NULL && flen + 1 == need && strcmp(file, buf) == 0);
            CHECK(strstr(buf, "\"generator\":\"layermesh pipeline") != NULL || strstr(buf, "\"generator\": \"layermesh pipeline") != NULL);
            CHECK(strstr(buf, "\"stages\"") != NULL && strstr(buf, "\"levels\"") != NULL);
            /* The struct's figures are the JSON's: sizes, and the top level's Metro. */
            {
                const char *sizes = strstr(buf, "\"sizes\": {"), *levels = strstr(buf, "\"levels\": [");
                const char *top = levels == NULL ? NULL : strstr(levels, "\"level\": 1,");
                const char *fwd = top == NULL ? NULL : strstr(top, "\"forward\": {");
                const char *bwd = top == NULL ? NULL : strstr(top, "\"backward\": {");
                CHECK(sizes != NULL && top != NULL && fwd != NULL && bwd != NULL);
                CHECK(json_number(sizes, "control_obj") == (double)r.control_obj_bytes);
                CHECK(json_number(sizes, "displacement_png") == (double)r.displacement_png_bytes);
                CHECK(json_number(sizes, "layered_glb") == (double)r.layered_glb_bytes);
                CHECK(json_number(sizes, "model_glb") == (double)r.model_glb_bytes);
                CHECK(json_number(sizes, "scan_binary_ply") == (double)r.scan_binary_ply_bytes);
                CHECK(json_number(sizes, "scan_file") == (double)r.scan_file_bytes);
                CHECK(json_number(top, "hausdorff") == r.hausdorff);
                CHECK(json_number(top, "diagonal") == r.diagonal);
                CHECK(json_number(fwd, "mean") == r.forward.mean && json_number(fwd, "max") == r.forward.max);
                CHECK(json_number(fwd, "rms") == r.forward.rms);
                CHECK(json_number(fwd, "samples") == (double)r.forward.samples);
                CHECK(json_number(bwd, "mean") == r.backward.mean && json_number(bwd, "max") == r.backward.max);
                CHECK(json_number(bwd, "samples") == (double)r.backward.samples);
                CHECK(strstr(buf, "\"path\": \"no template\"") != NULL);
            }
            free(file);
            free(buf);
        }
    }

    /* Another thread count, no progress: the same files, bit for bit. */
    o.num_threads = 2;
    CHECK_OK(lm_pipeline_run(scan_path, out2, &o, NULL, NULL, &r2));
    CHECK_EQ_U64(r2.control_triangles, r.control_triangles);
    CHECK(r2.forward.mean == r.forward.mean && r2.backward.max == r.backward.max && r2.hausdorff == r.hausdorff);
    {
        const char *names[] = {"control.obj", "param.lmp", "displacement.png", "displacement.exr", "level1.obj",
                               "layered.glb", "model.glb"};
        for (k = 0; k < (int)(sizeof names / sizeof names[0]); k++) {
            snprintf(a, sizeof a, "%s/%s", out1, names[k]);
            snprintf(b, sizeof b, "%s/%s", out2, names[k]);
            if (!CHECK(same_file(a, b))) fprintf(stderr, "    %s differs between 1 and 2 threads\n", names[k]);
        }
    }
}

/* Cancelling: CANCELLED naming the stage, no calls after, nothing written, an earlier result
 * in the directory kept as it was. */
static void test_cancel(void) {
    char out1[256], fresh[256], before[512];
    LmPipelineOptions o = small_options();
    LmPipelineReport r;
    static Recorder rec;
    size_t blen = 0, alen = 0;
    char *json_before, *json_after;
    int files_before, tmp_entries;

    path_in(out1, sizeof out1, "out1");
    path_in(fresh, sizeof fresh, "cancelled");
    tmp_entries = count_entries(tmp);

    recorder_init(&rec);
    rec.cancel_above = 0.3f;
    FILL_REPORT(r);
    CHECK_STATUS(lm_pipeline_run(scan_path, fresh, &o, record_progress, &rec, &r), LM_STATUS_CANCELLED, "stage '");
    CHECK(rec.cancelled);
    CHECK_EQ_I64(rec.calls_after_cancel, 0);
    CHECK(REPORT_UNTOUCHED(r));
    CHECK_EQ_I64(count_entries(fresh), -1); /* not created */
    CHECK_EQ_I64(count_entries(tmp), tmp_entries);

    snprintf(before, sizeof before, "%s/report.json", out1);
    json_before = read_file(before, &blen);
    files_before = count_files(out1);
    recorder_init(&rec);
    rec.cancel_above = 0.5f;
    FILL_REPORT(r);
    CHECK_STATUS(lm_pipeline_run(scan_path, out1, &o, record_progress, &rec, &r), LM_STATUS_CANCELLED, "nothing was written");
    CHECK(REPORT_UNTOUCHED(r));
    json_after = read_file(before, &alen);
    CHECK(json_before != NULL && json_after != NULL && blen == alen && memcmp(json_before, json_after, blen) == 0);
    CHECK_EQ_I64(count_files(out1), files_before);
    CHECK_EQ_I64(count_entries(tmp), tmp_entries);
    free(json_before);
    free(json_after);
}

/* Errors: the status, a message naming the stage where there is one, no output. */
static void test_errors(void) {
    char out[256], p[256], bad[256], text[256], notdir[256];
    LmPipelineOptions o = small_options(), big;
    LmPipelineReport r;
    size_t len = 0;
    char buf[16];

    path_in(out, sizeof out, "errors");
    FILL_REPORT(r);
    CHECK_STATUS(lm_pipeline_run(NULL, out, &o, NULL, NULL, &r), LM_STATUS_NULL_ARGUMENT, "scan_path");
    CHECK_STATUS(lm_pipeline_run(scan_path, NULL, &o, NULL, NULL, &r), LM_STATUS_NULL_ARGUMENT, "out_dir");
    path_in(p, sizeof p, "missing.obj");
    CHECK_STATUS(lm_pipeline_run(p, out, &o, NULL, NULL, &r), LM_STATUS_IO, "stage 'load'");
    path_in(bad, sizeof bad, "bad.obj");
    write_text(bad, "v 0 0 0\nv 1 0 0\nf 1 2 x\n");
    CHECK_STATUS(lm_pipeline_run(bad, out, &o, NULL, NULL, &r), LM_STATUS_PARSE, "stage 'load'");
    path_in(bad, sizeof bad, "empty.obj");
    write_text(bad, "# nothing\n");
    /* A file without triangles is malformed, as for lm_mesh_load. */
    CHECK_STATUS(lm_pipeline_run(bad, out, &o, NULL, NULL, &r), LM_STATUS_PARSE, "no usable triangles");
    o.faces = 2;
    CHECK_STATUS(lm_pipeline_run(scan_path, out, &o, NULL, NULL, &r), LM_STATUS_INVALID_ARGUMENT, "stage 'options'");
    o = small_options();
    o.fold_guard = -1.0;
    CHECK_STATUS(lm_pipeline_run(scan_path, out, &o, NULL, NULL, &r), LM_STATUS_INVALID_ARGUMENT, "fold_guard");
    o = small_options();
    o.map_step = 0.01;
    CHECK_STATUS(lm_pipeline_run(scan_path, out, &o, NULL, NULL, &r), LM_STATUS_INVALID_ARGUMENT, "options->map_step is 0.01");
    o = small_options();
    o.size = 4;
    CHECK_STATUS(lm_pipeline_run(scan_path, out, &o, NULL, NULL, &r), LM_STATUS_INVALID_ARGUMENT, "options->size");
    o = small_options();
    path_in(p, sizeof p, "missing.glb");
    o.template_path = p;
    CHECK_STATUS(lm_pipeline_run(scan_path, out, &o, NULL, NULL, &r), LM_STATUS_IO, "missing.glb");
    o.template_path = scan_path; /* an OBJ is not a skinned glTF */
    CHECK_STATUS(lm_pipeline_run(scan_path, out, &o, NULL, NULL, &r), LM_STATUS_PARSE, "stage 'load'");
    o = small_options();
    path_in(p, sizeof p, "missing.bvh");
    o.motion_path = p;
    CHECK_STATUS(lm_pipeline_run(scan_path, out, &o, NULL, NULL, &r), LM_STATUS_IO, "stage 'load'");
    /* A struct from a newer header (larger size). */
    {
        unsigned char raw[sizeof(LmPipelineOptions) + 8];
        memset(raw, 0, sizeof raw);
        big = small_options();
        big.size = (uint32_t)sizeof raw;
        memcpy(raw, &big, sizeof big);
        CHECK_STATUS(lm_pipeline_run(scan_path, out, (const LmPipelineOptions *)(const void *)raw, NULL, NULL, &r),
                     LM_STATUS_UNSUPPORTED, "newer");
    }
    /* out_dir is a regular file. */
    path_in(notdir, sizeof notdir, "a_file");
    write_text(notdir, "x");
    o = small_options();
    CHECK_STATUS(lm_pipeline_run(scan_path, notdir, &o, NULL, NULL, &r), LM_STATUS_INVALID_ARGUMENT, "stage 'output'");
    {
        LmPipelineReport tiny = fresh_report();
        tiny.size = 2;
        CHECK_STATUS(lm_pipeline_run(scan_path, out, &o, NULL, NULL, &tiny), LM_STATUS_INVALID_ARGUMENT, "out_report->size");
    }
    CHECK(REPORT_UNTOUCHED(r));
    CHECK_EQ_I64(count_entries(out), -1);

    /* lm_pipeline_report_json. */
    CHECK_STATUS(lm_pipeline_report_json(NULL, NULL, 0, &len), LM_STATUS_NULL_ARGUMENT, "out_dir");
    CHECK_STATUS(lm_pipeline_report_json(tmp, NULL, 0, NULL), LM_STATUS_NULL_ARGUMENT, "out_length");
    CHECK_STATUS(lm_pipeline_report_json(tmp, NULL, 8, &len), LM_STATUS_INVALID_ARGUMENT, "capacity");
    CHECK_STATUS(lm_pipeline_report_json(tmp, buf, sizeof buf, &len), LM_STATUS_IO, "report.json");
    path_in(text, sizeof text, "report.json");
    write_text(text, "{\"generator\": \"someone else\"}");
    CHECK_STATUS(lm_pipeline_report_json(tmp, buf, sizeof buf, &len), LM_STATUS_PARSE, "not a layermesh pipeline report");
    write_text(text, "not json");
    CHECK_STATUS(lm_pipeline_report_json(tmp, buf, sizeof buf, &len), LM_STATUS_PARSE, "not a layermesh pipeline report");
    remove(text);
}

int main(void) {
    LmMesh *scan = sphere(12, bumpy);
    strcpy(tmp, "/tmp/lm_c_pipeline_XXXXXX");
    CHECK(mkdtemp(tmp) != NULL);
    CHECK(scan != NULL);
    if (scan == NULL) return test_summary();
    CHECK_EQ_U64(lm_mesh_triangle_count(scan), 8 * 12 * 12);
    path_in(scan_path, sizeof scan_path, "scan.obj");
    CHECK_OK(lm_mesh_save(scan, scan_path));
    test_options_default();
    test_errors();
    test_run(scan);
    test_cancel();
    lm_mesh_destroy(scan);
    {
        char cmd[128];
        snprintf(cmd, sizeof cmd, "rm -rf '%s'", tmp);
        CHECK(system(cmd) == 0);
    }
    return test_summary();
}
