#include "gpu/buffer.h"

#include <gtest/gtest.h>

#include <numeric>

#include "core/error.h"
#include "gpu/kernel.h"
#include "gpu_test_support.h"
#include "shaders/stream_compact_spv.h"

using namespace castforge;
using namespace castforge::gpu;

TEST(DeviceArray, round_trips_directly_mapped_memory) {
  CASTFORGE_REQUIRE_VULKAN(context);
  std::vector<uint32_t> values(100000);
  std::iota(values.begin(), values.end(), 7u);
  DeviceArray<uint32_t> array(*context, values.size(), "values");
  array.upload(values);
  EXPECT_EQ(array.download(), values);
  EXPECT_EQ(array.download(10, 3), (std::vector<uint32_t>{17, 18, 19}));
  EXPECT_THROW(array.download(99999, 2), Error);
}

TEST(DeviceArray, round_trips_through_staging_in_pieces) {
  CASTFORGE_REQUIRE_VULKAN(shared);
  auto context = Context::create({.device = std::to_string(shared->device().index), .force_staging = true});
  // 80 MiB: larger than one 64 MiB staging piece.
  std::vector<uint32_t> values(20u << 20);
  for (std::size_t i = 0; i < values.size(); ++i) values[i] = uint32_t(i * 2654435761u);
  DeviceArray<uint32_t> array(*context, values.size(), "big");
  array.upload(values);
  EXPECT_EQ(array.download(), values);
  std::vector<uint32_t> part{1, 2, 3};
  array.upload(part, 1000);
  EXPECT_EQ(array.download(999, 5), (std::vector<uint32_t>{values[999], 1, 2, 3, values[1003]}));
}

TEST(CommandRecorder, rejects_a_binding_larger_than_max_storage_buffer_range) {
  CASTFORGE_REQUIRE_VULKAN(context);
  const std::size_t limit = context->device().max_storage_buffer_range;
  if (limit > (std::size_t(1) << 30)) GTEST_SKIP() << "device range " << limit << " too large to test cheaply";
  ComputeKernel kernel(*context, {.name = "stream_compact/mark", .spirv = stream_compact_spv, .bindings = 4,
                                  .push_constant_bytes = 4, .specialization = {128, 0, 0}});
  Buffer big(*context, limit + 1024, "too_big");
  Buffer small(*context, 1024, "small");
  CommandRecorder recorder(*context);
  uint32_t push = 1;
  try {
    recorder.dispatch(kernel, {{&big}, {&small}, {&small}, {&small}}, push, 1, "mark");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    std::string what = e.what();
    EXPECT_NE(what.find("maxStorageBufferRange"), std::string::npos) << what;
    EXPECT_NE(what.find("too_big"), std::string::npos) << what;
  }
  // The same buffer bound in ranges within the limit is accepted.
  recorder.dispatch(kernel, {{&big, 0, limit}, {&small}, {&small}, {&small}}, push, 1, "mark");
  recorder.submitAndWait();
}

TEST(CommandRecorder, reports_gpu_time_of_each_dispatch) {
  CASTFORGE_REQUIRE_VULKAN(context);
  if (!context->device().timestamps) GTEST_SKIP() << "device has no timestamp queries";
  ComputeKernel kernel(*context, {.name = "stream_compact/mark", .spirv = stream_compact_spv, .bindings = 4,
                                  .push_constant_bytes = 4, .specialization = {128, 0, 0}});
  const uint32_t n = 1u << 20;
  DeviceArray<uint32_t> flags(*context, n, "flags"), positions(*context, n, "positions");
  flags.upload(std::vector<uint32_t>(n, 5));
  CommandRecorder recorder(*context);
  recorder.dispatchThreads(kernel, {{&flags.buffer()}, {&positions.buffer()}, {&flags.buffer()}, {&positions.buffer()}}, n, n, "first");
  recorder.dispatchThreads(kernel, {{&flags.buffer()}, {&positions.buffer()}, {&flags.buffer()}, {&positions.buffer()}}, n, n, "second");
  SubmitResult result = recorder.submitAndWait();
  ASSERT_EQ(result.dispatches.size(), 2u);
  EXPECT_EQ(result.dispatches[0].label, "first");
  EXPECT_GT(result.dispatches[0].milliseconds, 0.0);
  EXPECT_GT(result.dispatches[1].milliseconds, 0.0);
  EXPECT_GE(result.total_gpu_ms, result.dispatches[0].milliseconds);
  EXPECT_EQ(positions.download(n - 1, 1)[0], 1u);
}

TEST(ComputeKernel, rejects_bad_descriptions_with_the_kernel_name) {
  CASTFORGE_REQUIRE_VULKAN(context);
  try {
    ComputeKernel k(*context, {.name = "demo", .spirv = stream_compact_spv, .bindings = 4, .push_constant_bytes = 6, .specialization = {}});
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("demo"), std::string::npos);
  }
  EXPECT_THROW(ComputeKernel(*context, {.name = "wide", .spirv = stream_compact_spv, .bindings = 4, .push_constant_bytes = 4,
                                        .specialization = {1u << 20, 0, 0}}),
               Error);
}
