/* Downstream consumer: two parallel unit squares 0.5 apart; metro must say 0.5 both ways. */
#include <layermesh.h>
#include <math.h>
#include <stdio.h>

int main(void) {
    const float pa[] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    const float pb[] = {0, 0, 0.5f, 1, 0, 0.5f, 1, 1, 0.5f, 0, 1, 0.5f};
    const uint32_t tri[] = {0, 1, 2, 0, 2, 3};
    LmMesh *a = NULL, *b = NULL;
    LmMetroReport r = {0};
    LmStatus s;
    if (lm_abi_version() != LM_ABI_VERSION) {
        fprintf(stderr, "ABI mismatch\n");
        return 1;
    }
    if (lm_mesh_create(pa, 4, 0, tri, 2, &a) != LM_STATUS_OK || lm_mesh_create(pb, 4, 0, tri, 2, &b) != LM_STATUS_OK) {
        fprintf(stderr, "create: %s\n", lm_last_error_message());
        return 1;
    }
    r.size = sizeof r;
    s = lm_metro(a, b, NULL, &r);
    lm_mesh_destroy(a);
    lm_mesh_destroy(b);
    if (s != LM_STATUS_OK || fabs(r.hausdorff - 0.5) > 1e-6 || fabs(r.forward.mean - 0.5) > 1e-6) {
        fprintf(stderr, "metro: %s (%s) hausdorff %g\n", lm_status_name(s), lm_last_error_message(), r.hausdorff);
        return 1;
    }
    printf("consumer ok: %s, hausdorff %.6f over %llu samples\n", lm_version(), r.hausdorff,
           (unsigned long long)r.forward.samples);
    return 0;
}
