#include "gpu/exclusive_scan.h"

#include <gtest/gtest.h>

#include <numeric>

#include "gpu_test_support.h"
#include "random_inputs.h"

using namespace castforge;
using namespace castforge::gpu;

namespace {
std::vector<uint32_t> sequentialScan(const std::vector<uint32_t>& in) {
  std::vector<uint32_t> out(in.size());
  std::exclusive_scan(in.begin(), in.end(), out.begin(), 0u);
  return out;
}
}  // namespace

TEST(ExclusiveScanCpu, matches_sequential_scan_and_returns_the_total) {
  for (std::size_t n : {0u, 1u, 5u, 16385u, 1000003u}) {
    auto in = test::randomUints(n, 1000, n);
    std::vector<uint32_t> out(n);
    uint32_t total = ExclusiveScan::cpu(in, out);
    EXPECT_EQ(out, sequentialScan(in)) << n;
    EXPECT_EQ(total, std::accumulate(in.begin(), in.end(), 0u)) << n;
  }
}

TEST(ExclusiveScanCpu, works_in_place) {
  auto in = test::randomUints(300000, 50, 3);
  auto expected = sequentialScan(in);
  ExclusiveScan::cpu(in, in);
  EXPECT_EQ(in, expected);
}

// Conformance: the Vulkan kernel gives the native reference's result bit for bit, on sizes around
// the block boundaries (1024), across recursion levels, and with wrapping sums.
TEST(ExclusiveScanConformance, vulkan_equals_native_bit_for_bit) {
  CASTFORGE_REQUIRE_VULKAN(context);
  ExclusiveScan scan(*context);
  for (std::size_t n : {1u, 2u, 1023u, 1024u, 1025u, 4096u, 1048575u, 1048577u, 3000017u}) {
    auto in = test::randomUints(n, 1u << 12, 100 + n);
    std::vector<uint32_t> expected(n);
    uint32_t expected_total = ExclusiveScan::cpu(in, expected);
    DeviceArray<uint32_t> data(*context, n, "data");
    data.upload(in);
    uint32_t total = scan.run(data, n);
    EXPECT_EQ(total, expected_total) << n;
    EXPECT_EQ(data.download(), expected) << n;
  }
}

TEST(ExclusiveScanConformance, edge_values_wrap_identically) {
  CASTFORGE_REQUIRE_VULKAN(context);
  ExclusiveScan scan(*context);
  for (uint32_t fill : {0u, 1u, 0xFFFFFFFFu}) {
    std::vector<uint32_t> in(70001, fill);
    std::vector<uint32_t> expected(in.size());
    uint32_t expected_total = ExclusiveScan::cpu(in, expected);
    DeviceArray<uint32_t> data(*context, in.size(), "data");
    data.upload(in);
    EXPECT_EQ(scan.run(data, in.size()), expected_total);
    EXPECT_EQ(data.download(), expected);
  }
  auto in = test::randomUints(50000, 0, 9);  // full 32-bit range: every sum wraps
  std::vector<uint32_t> expected(in.size());
  ExclusiveScan::cpu(in, expected);
  DeviceArray<uint32_t> data(*context, in.size(), "data");
  data.upload(in);
  scan.run(data, in.size());
  EXPECT_EQ(data.download(), expected);
}

TEST(ExclusiveScanConformance, ten_million_elements) {
  CASTFORGE_REQUIRE_VULKAN(context);
  const std::size_t n = 10'000'000;
  auto in = test::randomUints(n, 16, 42);
  std::vector<uint32_t> expected(n);
  uint32_t expected_total = ExclusiveScan::cpu(in, expected);
  DeviceArray<uint32_t> data(*context, n, "data");
  data.upload(in);
  ExclusiveScan scan(*context);
  EXPECT_EQ(scan.run(data, n), expected_total);
  EXPECT_TRUE(data.download() == expected);
  // Only the first `count` elements are touched.
  data.upload(in);
  scan.run(data, 1000);
  auto back = data.download(0, 1001);
  EXPECT_EQ(back[1000], in[1000]);
  EXPECT_EQ(back[999], expected[999]);
}
