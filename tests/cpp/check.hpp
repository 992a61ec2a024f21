// The checks of the C++ wrapper tests (wrapper_test.cpp, wrapper_noexcept_test.cpp): CHECK(cond)
// reports a failed condition on stderr with its place and counts it in `failures`; main returns
// non-zero when any failed.
#ifndef LAYERMESH_TEST_CHECK_HPP
#define LAYERMESH_TEST_CHECK_HPP

#include <cstdio>

namespace {
int failures = 0;
}  // namespace

#define CHECK(cond)                                                                 \
  do {                                                                              \
    if (!(cond)) {                                                                  \
      std::fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
      ++failures;                                                                   \
    }                                                                               \
  } while (0)

#endif
