#include "gpu/segmented_reduction.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "gpu_test_support.h"
#include "random_inputs.h"

using namespace castforge;
using namespace castforge::gpu;

namespace {
struct Case {
  std::vector<uint32_t> labels;
  std::vector<Float4> values;
};

// Labels in runs, as Voronoi cells of spatially ordered faces are, plus some invalid labels.
Case randomCase(std::size_t n, uint32_t segments, float range, uint64_t seed) {
  std::mt19937_64 rng(seed);
  Case c;
  c.labels.resize(n);
  c.values.resize(n);
  uint32_t label = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (rng() % 8 == 0) label = uint32_t(rng() % (segments + segments / 10 + 1));  // ~9% beyond the segments
    c.labels[i] = label;
    c.values[i] = {test::randomFloat(rng, range), test::randomFloat(rng, range), test::randomFloat(rng, range),
                   test::randomFloat(rng, range) + range};
  }
  return c;
}

std::vector<Double4> naiveDoubleSums(const Case& c, std::size_t segments) {
  std::vector<Double4> s(segments);
  for (std::size_t i = 0; i < c.labels.size(); ++i) {
    if (c.labels[i] >= segments) continue;
    s[c.labels[i]].x += c.values[i].x;
    s[c.labels[i]].y += c.values[i].y;
    s[c.labels[i]].z += c.values[i].z;
    s[c.labels[i]].w += c.values[i].w;
  }
  return s;
}

void expectSameBits(const std::vector<Double4>& a, const std::vector<Double4>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t s = 0; s < a.size(); ++s) {
    ASSERT_EQ(a[s].x, b[s].x) << s;
    ASSERT_EQ(a[s].y, b[s].y) << s;
    ASSERT_EQ(a[s].z, b[s].z) << s;
    ASSERT_EQ(a[s].w, b[s].w) << s;
  }
}

std::vector<Double4> runGpu(Context& context, SegmentedReduction& reduce, const Case& c, std::size_t segments) {
  DeviceArray<uint32_t> labels(context, c.labels.size(), "labels");
  DeviceArray<Float4> values(context, c.values.size(), "values");
  labels.upload(c.labels);
  values.upload(c.values);
  return reduce.run(labels, values, c.labels.size(), segments);
}
}  // namespace

TEST(SegmentedReductionCpu, integers_sum_exactly) {
  Case c;
  for (uint32_t i = 0; i < 100000; ++i) {
    c.labels.push_back(i % 7);
    c.values.push_back({float(i % 13), -float(i % 5), 1.0f, 0.5f});
  }
  auto sums = SegmentedReduction::cpu(c.labels, c.values, 7);
  auto exact = naiveDoubleSums(c, 7);
  for (int s = 0; s < 7; ++s) {
    EXPECT_EQ(sums[s].x, exact[s].x);
    EXPECT_EQ(sums[s].y, exact[s].y);
    EXPECT_EQ(sums[s].z, exact[s].z);
    EXPECT_EQ(sums[s].w, exact[s].w);
  }
}

TEST(SegmentedReductionCpu, matches_double_precision_sums_within_fixed_point_quantum) {
  auto c = randomCase(1'000'000, 1000, 250.0f, 5);
  auto sums = SegmentedReduction::cpu(c.labels, c.values, 1000);
  auto exact = naiveDoubleSums(c, 1000);
  // Quantum 2^-k with k from n = 1M, max 500: each of at most n values loses < 2^-k.
  double bound = 1e6 * std::ldexp(1.0, -SegmentedReduction::fixedPointExponent(1'000'000, 500.0f));
  for (int s = 0; s < 1000; ++s) {
    EXPECT_NEAR(sums[s].x, exact[s].x, bound);
    EXPECT_NEAR(sums[s].w, exact[s].w, bound);
  }
  EXPECT_LT(bound, 2e-4);  // for coordinates of a few hundred mm: far below float precision of the sums
}

TEST(SegmentedReductionCpu, rejects_nan_and_inf) {
  std::vector<uint32_t> labels{0, 0};
  std::vector<Float4> values{{1, 2, 3, 4}, {std::nanf(""), 0, 0, 0}};
  EXPECT_THROW(SegmentedReduction::cpu(labels, values, 1), Error);
  values[1].x = INFINITY;
  EXPECT_THROW(SegmentedReduction::cpu(labels, values, 1), Error);
}

TEST(SegmentedReductionConformance, vulkan_equals_native_bit_for_bit) {
  CASTFORGE_REQUIRE_VULKAN(context);
  SegmentedReduction reduce(*context);
  for (auto [n, segments, range] : {std::tuple{1ul, 1ul, 1.0f}, std::tuple{1000ul, 3ul, 1e-20f}, std::tuple{100000ul, 1000ul, 250.0f},
                                    std::tuple{1'000'000ul, 50000ul, 3e30f}}) {
    auto c = randomCase(n, uint32_t(segments), range, n + segments);
    expectSameBits(runGpu(*context, reduce, c, segments), SegmentedReduction::cpu(c.labels, c.values, segments));
  }
}

TEST(SegmentedReductionConformance, all_zero_and_subnormal_values) {
  CASTFORGE_REQUIRE_VULKAN(context);
  SegmentedReduction reduce(*context);
  Case c;
  for (int i = 0; i < 5000; ++i) {
    c.labels.push_back(i % 4);
    c.values.push_back({0.0f, 1e-40f, -0.0f, i % 2 ? 1e-39f : 0.0f});
  }
  auto gpu = runGpu(*context, reduce, c, 4);
  expectSameBits(gpu, SegmentedReduction::cpu(c.labels, c.values, 4));
  for (const auto& s : gpu) EXPECT_EQ(s.y, 0.0);
}

TEST(SegmentedReductionConformance, ten_million_values_exceed_one_binding_and_are_split) {
  CASTFORGE_REQUIRE_VULKAN(context);
  SegmentedReduction reduce(*context);
  const std::size_t n = 10'000'000;  // 160 MB of float4: more than lavapipe's 128 MiB binding range
  auto c = randomCase(n, 1000, 250.0f, 99);
  auto gpu = runGpu(*context, reduce, c, 1000);
  expectSameBits(gpu, SegmentedReduction::cpu(c.labels, c.values, 1000));
  auto exact = naiveDoubleSums(c, 1000);
  for (int s = 0; s < 1000; s += 37) EXPECT_NEAR(gpu[s].w, exact[s].w, 1e-3 * std::abs(exact[s].w) + 1e-3);
}

TEST(SegmentedReductionConformance, rejects_nan_on_the_gpu_too) {
  CASTFORGE_REQUIRE_VULKAN(context);
  SegmentedReduction reduce(*context);
  Case c{{0, 1}, {{1, 2, 3, 4}, {0, std::nanf(""), 0, 0}}};
  EXPECT_THROW(runGpu(*context, reduce, c, 2), Error);
}
