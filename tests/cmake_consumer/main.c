/*
 * A downstream consumer of the installed layermesh: two parallel unit squares 0.5 apart, so
 * lm_metro must measure 0.5 both ways. Built by tests/cmake_consumer/CMakeLists.txt
 * (find_package) and directly with `cc main.c $(pkg-config --cflags --libs layermesh)`.
 * Exit code 0 on success.
 */
#include <stdio.h>
#include <string.h>

#include <layermesh.h>

static double absolute(double x) { return x < 0 ? -x : x; }

static int fail(const char *what, LmStatus status) {
    fprintf(stderr, "consumer: %s failed: %s: %s\n", what, lm_status_name(status), lm_last_error_message());
    return 1;
}

int main(void) {
    static const float lower[4 * 3] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    static const float upper[4 * 3] = {0, 0, 0.5f, 1, 0, 0.5f, 1, 1, 0.5f, 0, 1, 0.5f};
    static const uint32_t triangles[2 * 3] = {0, 1, 2, 0, 2, 3};
    LmMesh *a = NULL, *b = NULL;
    LmMetroOptions options;
    LmMetroReport report;
    LmStatus status;
    int ok;

    if (lm_abi_version() != LM_ABI_VERSION) {
        fprintf(stderr, "consumer: header ABI %d, library ABI %u\n", LM_ABI_VERSION, lm_abi_version());
        return 1;
    }
    status = lm_mesh_create(lower, 4, 0, triangles, 2, &a);
    if (status != LM_STATUS_OK) return fail("lm_mesh_create(lower)", status);
    status = lm_mesh_create(upper, 4, 0, triangles, 2, &b);
    if (status != LM_STATUS_OK) return fail("lm_mesh_create(upper)", status);

    options = lm_metro_options_default();
    options.face_samples = 1000;
    memset(&report, 0, sizeof report);
    report.size = (uint32_t)sizeof report;
    status = lm_metro(a, b, &options, &report);
    lm_mesh_destroy(a);
    lm_mesh_destroy(b);
    if (status != LM_STATUS_OK) return fail("lm_metro", status);

    ok = absolute(report.hausdorff - 0.5) < 1e-6 && absolute(report.forward.mean - 0.5) < 1e-6 &&
         absolute(report.backward.rms - 0.5) < 1e-6 && report.forward.samples > 1000;
    printf("consumer: %s (ABI %u): hausdorff %.6f, forward mean %.6f over %llu samples: %s\n", lm_version(),
           lm_abi_version(), report.hausdorff, report.forward.mean, (unsigned long long)report.forward.samples,
           ok ? "ok" : "WRONG (expected 0.5)");
    return ok ? 0 : 1;
}
