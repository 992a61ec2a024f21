// metro_overhead: does the C++ wrapper add measurable time? lm::metro (include/layermesh.hpp)
// against the C call lm_metro on the same meshes and options, alternated, medians (a benchmark
// that prints its figures; not a timed test: CTest only runs it once to see that it works).
//
//   metro_overhead [--runs N] [--threads N]
//
// The pair is procedural (no data needed): a bumpy sphere of 8,192 triangles against a
// 2,048-triangle sphere, Metro's default sampling (every vertex, 10 face and 10 edge samples per
// triangle of the larger mesh, both ways).
#include <layermesh.hpp>

#include "shapes.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <string>
#include <vector>

namespace {
double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}
// This process's CPU time (all its threads), in ms: on a shared machine it does not count the
// time other processes take the cores away.
double cpu_ms() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return 1e3 * double(t.tv_sec) + 1e-6 * double(t.tv_nsec);
}
}  // namespace

int main(int argc, char** argv) {
  int runs = 101;
  unsigned threads = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--runs" && i + 1 < argc) runs = std::max(1, std::stoi(argv[++i]));
    else if (a == "--threads" && i + 1 < argc) threads = static_cast<unsigned>(std::stoul(argv[++i]));
    else {
      std::fprintf(stderr, "usage: metro_overhead [--runs N] [--threads N]\n");
      return 2;
    }
  }
  try {
    const shapes::Soup fine = shapes::sphere(32, [](double x, double y, double z) {
      return 1.0 + 0.02 * std::sin(9 * x) * std::cos(7 * y) + 0.01 * std::sin(13 * z);
    });
    const shapes::Soup coarse = shapes::sphere(16);
    const lm::Mesh a = lm::Mesh::create(fine.xyz, fine.indices);
    const lm::Mesh b = lm::Mesh::create(coarse.xyz, coarse.indices);
    lm::MetroOptions options;
    options.num_threads = threads;
    std::vector<double> c_ms, cpp_ms, c_cpu, cpp_cpu;
    LmMetroReport c_report{}, cpp_report{};
    for (int run = 0; run < runs; ++run) {
      // Alternate the order so that neither side always runs on a warmer cache.
      for (int k = 0; k < 2; ++k) {
        const bool c_first = (run % 2 == 0);
        const bool do_c = (k == 0) == c_first;
        const auto t0 = std::chrono::steady_clock::now();
        const double c0 = cpu_ms();
        if (do_c) {
          c_report = LmMetroReport{};
          c_report.size = sizeof c_report;
          if (lm_metro(a.get(), b.get(), &options, &c_report) != LM_STATUS_OK) {
            std::fprintf(stderr, "lm_metro: %s\n", lm_last_error_message());
            return 1;
          }
        } else {
          cpp_report = lm::metro(a, b, options);
        }
        const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        (do_c ? c_ms : cpp_ms).push_back(ms);
        (do_c ? c_cpu : cpp_cpu).push_back(cpu_ms() - c0);
      }
    }
    const bool same = std::memcmp(&c_report, &cpp_report, sizeof c_report) == 0;
    std::printf("metro_overhead: %zu vs %zu triangles, %llu + %llu samples, %u thread(s) (0 = all), %d runs each\n",
                a.triangle_count(), b.triangle_count(), (unsigned long long)c_report.forward.samples,
                (unsigned long long)c_report.backward.samples, threads, runs);
    std::printf("  lm_metro (C):      median %.2f ms (min %.2f, max %.2f)\n", median(c_ms),
                *std::min_element(c_ms.begin(), c_ms.end()), *std::max_element(c_ms.begin(), c_ms.end()));
    std::printf("  lm::metro (C++):   median %.2f ms (min %.2f, max %.2f)\n", median(cpp_ms),
                *std::min_element(cpp_ms.begin(), cpp_ms.end()), *std::max_element(cpp_ms.begin(), cpp_ms.end()));
    std::printf("  CPU time (process): C median %.2f ms, C++ median %.2f ms\n", median(c_cpu), median(cpp_cpu));
    // Paired: each run's C++ time over the C time measured next to it (drift in the machine's
    // load cancels), then the median of those ratios.
    std::vector<double> paired_wall, paired_cpu;
    for (std::size_t i = 0; i < c_ms.size(); ++i) {
      paired_wall.push_back(cpp_ms[i] / c_ms[i]);
      paired_cpu.push_back(cpp_cpu[i] / c_cpu[i]);
    }
    std::printf("  ratio C++ / C: %.4f wall, %.4f CPU (ratio of medians); %.4f wall, %.4f CPU (median of paired "
                "ratios); reports bit-identical: %s\n",
                median(cpp_ms) / median(c_ms), median(cpp_cpu) / median(c_cpu), median(paired_wall),
                median(paired_cpu), same ? "yes" : "NO");
    return same ? 0 : 1;
  } catch (const lm::Error& e) {
    std::fprintf(stderr, "metro_overhead: %s\n", e.what());
    return 1;
  }
}
