/* A progress callback that records its calls and can cancel; shared by the C ABI tests. */
#ifndef LM_TEST_RECORDER_H
#define LM_TEST_RECORDER_H

#include <string.h>

#ifndef MAX_CALLS
#define MAX_CALLS 4096
#endif

typedef struct Recorder {
    float fractions[MAX_CALLS];
    int calls;
    float cancel_above; /* return non-zero once fraction > cancel_above (>= 2 = never) */
    int cancel_at_one;  /* return non-zero on the final 1.0 */
    int cancelled;
    int calls_after_cancel;
    void *self;
    int wrong_user;
} Recorder;

static inline void recorder_init(Recorder *r) {
    memset(r, 0, sizeof *r);
    r->cancel_above = 2.0f;
    r->self = r;
}

static inline int record_progress(void *user, float fraction) {
    Recorder *r = (Recorder *)user;
    if (r == NULL || r->self != r) {
        if (r) r->wrong_user++;
        return 0;
    }
    if (r->cancelled) r->calls_after_cancel++;
    if (r->calls < MAX_CALLS) r->fractions[r->calls] = fraction;
    r->calls++;
    if (fraction > r->cancel_above || (r->cancel_at_one && fraction == 1.0f)) {
        r->cancelled = 1;
        return 1;
    }
    return 0;
}

static inline int recorder_monotone_ending_at_one(const Recorder *r) {
    int i;
    if (r->calls < 1 || r->calls > MAX_CALLS) return 0;
    for (i = 0; i < r->calls; i++) {
        if (!(r->fractions[i] >= 0.0f && r->fractions[i] <= 1.0f)) return 0;
        if (i > 0 && r->fractions[i] < r->fractions[i - 1]) return 0;
    }
    return r->fractions[r->calls - 1] == 1.0f;
}

#endif
