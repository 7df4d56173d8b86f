#include "gpu/stream_compaction.h"

#include <gtest/gtest.h>

#include "gpu_test_support.h"
#include "random_inputs.h"

using namespace castforge;
using namespace castforge::gpu;

namespace {
std::vector<uint32_t> sequentialCompaction(const std::vector<uint32_t>& flags, const std::vector<uint32_t>* values) {
  std::vector<uint32_t> out;
  for (std::size_t i = 0; i < flags.size(); ++i)
    if (flags[i]) out.push_back(values ? (*values)[i] : uint32_t(i));
  return out;
}

void expectConformance(Context& context, StreamCompaction& compact, const std::vector<uint32_t>& flags,
                       const std::vector<uint32_t>* values) {
  auto expected = StreamCompaction::cpu(flags, values ? std::span<const uint32_t>(*values) : std::span<const uint32_t>());
  ASSERT_EQ(expected, sequentialCompaction(flags, values));
  DeviceArray<uint32_t> f(context, flags.size(), "flags"), out(context, flags.size(), "out");
  f.upload(flags);
  std::unique_ptr<DeviceArray<uint32_t>> v;
  if (values) {
    v = std::make_unique<DeviceArray<uint32_t>>(context, values->size(), "values");
    v->upload(*values);
  }
  uint32_t kept = compact.run(f, flags.size(), out, v.get());
  ASSERT_EQ(kept, expected.size());
  EXPECT_EQ(out.download(0, kept), expected);
}
}  // namespace

TEST(StreamCompactionConformance, random_densities_indices_and_values) {
  CASTFORGE_REQUIRE_VULKAN(context);
  StreamCompaction compact(*context);
  for (std::size_t n : {1u, 1000u, 1025u, 262145u}) {
    for (uint32_t one_in : {1u, 2u, 17u}) {
      auto r = test::randomUints(n, one_in, n * 31 + one_in);
      std::vector<uint32_t> flags(n);
      for (std::size_t i = 0; i < n; ++i) flags[i] = r[i] == 0 ? (i % 3) + 1 : 0;  // any non-zero flag counts
      expectConformance(*context, compact, flags, nullptr);
      auto values = test::randomUints(n, 0, n + 5);
      expectConformance(*context, compact, flags, &values);
    }
  }
}

TEST(StreamCompactionConformance, none_and_all_flagged) {
  CASTFORGE_REQUIRE_VULKAN(context);
  StreamCompaction compact(*context);
  expectConformance(*context, compact, std::vector<uint32_t>(5000, 0), nullptr);
  expectConformance(*context, compact, std::vector<uint32_t>(5000, 1), nullptr);
}

TEST(StreamCompactionConformance, ten_million_elements) {
  CASTFORGE_REQUIRE_VULKAN(context);
  StreamCompaction compact(*context);
  auto flags = test::randomUints(10'000'000, 3, 77);
  for (auto& f : flags) f = f == 0;
  expectConformance(*context, compact, flags, nullptr);
}
