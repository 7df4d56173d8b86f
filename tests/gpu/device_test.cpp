#include "gpu/device.h"

#include <gtest/gtest.h>

#include <cstdlib>

#include "core/error.h"
#include "gpu/backend.h"
#include "gpu_test_support.h"

using namespace castforge;
using namespace castforge::gpu;

namespace {
DeviceInfo fakeDevice(uint32_t index, std::string name, DeviceType type, bool usable = true) {
  DeviceInfo d;
  d.index = index;
  d.name = std::move(name);
  d.type = type;
  d.usable = usable;
  if (!usable) d.unusable_reason = "no compute queue";
  return d;
}
}  // namespace

TEST(DeviceSelection, prefers_discrete_then_integrated_then_cpu) {
  std::vector<DeviceInfo> devices{fakeDevice(0, "llvmpipe", DeviceType::Cpu), fakeDevice(1, "Intel UHD", DeviceType::Integrated),
                                  fakeDevice(2, "NVIDIA H100", DeviceType::Discrete)};
  EXPECT_EQ(selectDevice(devices, std::nullopt).name, "NVIDIA H100");
  devices.pop_back();
  EXPECT_EQ(selectDevice(devices, std::nullopt).name, "Intel UHD");
  devices.pop_back();
  EXPECT_EQ(selectDevice(devices, std::nullopt).name, "llvmpipe");
}

TEST(DeviceSelection, skips_unusable_devices_and_explains_when_none_is_left) {
  std::vector<DeviceInfo> devices{fakeDevice(0, "Broken GPU", DeviceType::Discrete, false), fakeDevice(1, "llvmpipe", DeviceType::Cpu)};
  EXPECT_EQ(selectDevice(devices, std::nullopt).name, "llvmpipe");
  devices.pop_back();
  try {
    selectDevice(devices, std::nullopt);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("Broken GPU"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("no compute queue"), std::string::npos) << e.what();
  }
}

TEST(DeviceSelection, override_by_index_or_case_insensitive_name) {
  std::vector<DeviceInfo> devices{fakeDevice(0, "llvmpipe (LLVM 15)", DeviceType::Cpu), fakeDevice(1, "NVIDIA H100", DeviceType::Discrete)};
  EXPECT_EQ(selectDevice(devices, std::string("0")).name, "llvmpipe (LLVM 15)");
  EXPECT_EQ(selectDevice(devices, std::string("LLVMPIPE")).name, "llvmpipe (LLVM 15)");
  EXPECT_THROW(selectDevice(devices, std::string("7")), InputError);
  try {
    selectDevice(devices, std::string("radeon"));
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("CASTFORGE_DEVICE=radeon"), std::string::npos) << e.what();
  }
}

TEST(DeviceSelection, no_device_message_says_how_to_install_lavapipe) {
  try {
    selectDevice({}, std::nullopt);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("mesa-vulkan-drivers"), std::string::npos);
  }
}

TEST(Backend, auto_uses_native_code_on_a_cpu_driver_and_vulkan_on_a_gpu) {
  unsetenv("CASTFORGE_BACKEND");
  DeviceInfo cpu = fakeDevice(0, "llvmpipe", DeviceType::Cpu), gpu = fakeDevice(1, "H100", DeviceType::Discrete);
  EXPECT_EQ(resolveBackend(Backend::Auto, &cpu), Backend::Cpu);
  EXPECT_EQ(resolveBackend(Backend::Auto, &gpu), Backend::Gpu);
  EXPECT_EQ(resolveBackend(Backend::Auto, nullptr), Backend::Cpu);
  EXPECT_EQ(resolveBackend(Backend::Gpu, &cpu), Backend::Gpu);
  EXPECT_THROW(resolveBackend(Backend::Gpu, nullptr), Error);
  setenv("CASTFORGE_BACKEND", "gpu", 1);
  EXPECT_EQ(resolveBackend(Backend::Auto, &cpu), Backend::Gpu);
  EXPECT_EQ(resolveBackend(Backend::Cpu, &cpu), Backend::Cpu);  // an explicit choice beats the variable
  setenv("CASTFORGE_BACKEND", "fast", 1);
  EXPECT_THROW(resolveBackend(Backend::Auto, &cpu), InputError);
  unsetenv("CASTFORGE_BACKEND");
  EXPECT_THROW(parseBackend("metal"), InputError);
}

TEST(VulkanDevices, lavapipe_or_a_gpu_is_present_and_reports_its_limits) {
  CASTFORGE_REQUIRE_VULKAN(context);
  const DeviceInfo& d = context->device();
  EXPECT_TRUE(d.usable);
  EXPECT_FALSE(d.name.empty());
  EXPECT_GE(d.max_storage_buffer_range, uint64_t(1) << 27);  // lavapipe: 128 MiB
  EXPECT_GE(d.max_compute_work_group_size[0], 256u);
  EXPECT_GT(d.subgroup_size, 0u);
  EXPECT_TRUE(d.shader_int64);
  auto all = enumerateDevices();
  ASSERT_FALSE(all.empty());
  EXPECT_EQ(all[d.index].name, d.name);
}
