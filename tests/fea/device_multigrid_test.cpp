// The Vulkan backend of the multigrid-preconditioned CG (engine/fea/device_multigrid.h,
// fea_transfer.h, ElasticitySolverOptions::backend): the transfer kernel against its native twin and
// Multigrid's own transfers, one device cycle against Multigrid::vcycle, and full Vulkan solves against
// native ones, on lavapipe.
#include "fea/device_multigrid.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "../gpu/gpu_test_support.h"
#include "core/error.h"
#include "core/random.h"
#include "fea/elasticity_solver.h"
#include "fea/fea_transfer.h"
#include "fea/multigrid.h"
#include "fea_test_grids.h"

using namespace castforge;
using namespace castforge::fea;
namespace ft = castforge::fea::test;
using ft::nodesWhere;

namespace {

/// About 80% of an nx x ny x nz box (seeded): holes and thin parts, so coarse nodes have few to many
/// fine dependents.
VoxelGrid holeyGrid(uint64_t seed, int nx = 10, int ny = 8, int nz = 7) {
  std::mt19937_64 rng(seed);
  VoxelGrid out;
  out.voxel_size_mm = 1;
  for (const auto& v : ft::boxGrid(nx, ny, nz, 1).voxels)
    if (unitInterval(rng) < 0.8 || v[0] == 0)
      out.voxels.push_back(v), out.youngs_scale.push_back(float(0.5 + unitInterval(rng)));
  return out;
}

/// Nodes with x <= 2 fixed, plus random single DOFs elsewhere.
std::vector<uint8_t> someFixed(const HexLevel& level, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<uint8_t> mask(level.nodeCount(), 0);
  for (std::size_t n = 0; n < level.nodeCount(); ++n) {
    if (level.node_coords[n][0] <= 2)
      mask[n] = 7;
    else if (unitInterval(rng) < 0.05)
      mask[n] = uint8_t(1u << (rng() % 3));
  }
  return mask;
}

std::vector<float> randomVector(std::size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<float> v(n);
  for (float& x : v) x = float(2 * unitInterval(rng) - 1);
  return v;
}

/// ||a - b|| / ||b||.
double relativeDifference(const std::vector<float>& a, const std::vector<float>& b) {
  double d = 0, s = 0;
  for (std::size_t i = 0; i < a.size(); ++i) d += double(a[i] - b[i]) * (a[i] - b[i]), s += double(b[i]) * b[i];
  return std::sqrt(d / s);
}

double near(double a, double b, double h) { return std::abs(a - b) < 0.25 * h; }

/// A 3 mm-like shell: tube of inner radius 8, wall 2, 24 long (h = 1), clamped at x = 0, pushed
/// down on a top patch at the far end.
LoadCase shellLoad(const HexLevel& level) {
  LoadCase load = ft::emptyLoad(level);
  for (const uint32_t n : nodesWhere(level, [](const Eigen::Vector3d& p) { return p.x() < 0.5; }))
    load.fixed_mask[n] = 7;
  for (const uint32_t n : nodesWhere(level, [](const Eigen::Vector3d& p) { return p.x() > 20 && p.z() > 8; }))
    load.nodal_force_n[n] = Eigen::Vector3d(0, 0.2, -1);
  return load;
}

}  // namespace

TEST(FeaTransfer, vulkan_and_native_transfers_equal_the_multigrid_ones) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  MultigridOptions mo;
  mo.levels = 3;
  Multigrid mg(buildHexLevel(holeyGrid(3, 24, 12, 10)), Material{}, mo);
  mg.setConstraints(someFixed(mg.level(0).hex, 4));
  ASSERT_EQ(mg.levelCount(), 3u);
  for (std::size_t c = 1; c < mg.levelCount(); ++c) {
    const std::size_t nf = mg.level(c - 1).dofCount(), nc = mg.level(c).dofCount();
    const std::vector<float> r = randomVector(nf, 10 + c), xc = randomVector(nc, 20 + c),
                             xf0 = randomVector(nf, 30 + c);
    std::vector<float> b_ref(nc), d_ref(nf), x_ref = xf0;
    mg.restrictVector(c, r.data(), b_ref.data());
    mg.prolongVector(c, xc.data(), d_ref.data());
    for (std::size_t i = 0; i < nf; ++i) x_ref[i] += d_ref[i];
    // The whole-buffer binding and a 32 KiB limit that splits both directions of the finest pair into
    // node ranges.
    for (const std::size_t limit : {std::size_t(0), std::size_t(32768)}) {
      for (const gpu::Backend backend : {gpu::Backend::Cpu, gpu::Backend::Gpu}) {
        if (backend == gpu::Backend::Cpu && limit) continue;
        const FeaTransfer t =
            FeaTransfer::between(mg.level(c - 1), mg.level(c), {.backend = backend, .max_binding_bytes = limit});
        ASSERT_EQ(t.backend(), backend);
        if (limit && c == 1) {
          EXPECT_GE(t.dispatchRanges(), 5u);  // 2 + 3 or more
        }
        std::vector<float> b(nc), x = xf0;
        t.restrictResidual(r, b);
        t.prolongAdd(xc, x);
        const double eb = relativeDifference(b, b_ref), ex = relativeDifference(x, x_ref);
        std::printf("level %zu, %s, limit %zu (%zu ranges): restriction %.2e, prolongation-add %.2e\n", c,
                    gpu::backendName(backend), limit, t.dispatchRanges(), eb, ex);
        EXPECT_LE(eb, 1e-6);
        EXPECT_LE(ex, 1e-6);
        // Masked exactly: fixed coarse DOFs of b and fixed fine DOFs of x untouched.
        const auto& cm = mg.level(c).op->fixedMask();
        const auto& fm = mg.level(c - 1).op->fixedMask();
        for (std::size_t i = 0; i < nc; ++i)
          if (cm[i / 3] >> (i % 3) & 1) {
            ASSERT_EQ(b[i], 0.0f) << i;
          }
        for (std::size_t i = 0; i < nf; ++i)
          if (fm[i / 3] >> (i % 3) & 1) {
            ASSERT_EQ(x[i], xf0[i]) << i;
          }
      }
    }
  }
}

TEST(FeaTransfer, rejects_transfers_that_do_not_fit_the_levels) {
  const std::vector<uint32_t> offsets = {0, 1, 2}, nodes = {0, 1}, bad_nodes = {0, 5};
  const std::vector<float> weights = {1, 0.5f};
  TransferOperators ops;
  ops.fine_nodes = 2, ops.coarse_nodes = 2;
  ops.prolong_offsets = offsets, ops.prolong_nodes = nodes, ops.prolong_weights = weights;
  ops.restrict_offsets = offsets, ops.restrict_nodes = nodes, ops.restrict_weights = weights;
  EXPECT_NO_THROW(FeaTransfer::create(ops, {.backend = gpu::Backend::Cpu}));
  TransferOperators o = ops;
  o.prolong_nodes = bad_nodes;
  EXPECT_THROW(FeaTransfer::create(o, {.backend = gpu::Backend::Cpu}), InputError);
  o = ops;
  o.restrict_offsets = std::span(offsets).first(2);
  EXPECT_THROW(FeaTransfer::create(o, {.backend = gpu::Backend::Cpu}), InputError);
  const std::vector<uint8_t> mask = {0, 9};
  o = ops;
  o.fine_mask = mask;
  EXPECT_THROW(FeaTransfer::create(o, {.backend = gpu::Backend::Cpu}), InputError);
  const FeaTransfer t = FeaTransfer::create(ops, {.backend = gpu::Backend::Cpu});
  std::vector<float> short_vector(5), b(6);
  EXPECT_THROW(t.restrictResidual(short_vector, b), InputError);
}

TEST(DeviceMultigrid, one_device_cycle_equals_the_native_cycle) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  struct Case {
    const char* name;
    VoxelGrid grid;
    MultigridOptions options;
    std::size_t max_binding_bytes;
  };
  MultigridOptions w3;
  w3.levels = 3;  // W-cycle below the finest level: 2 visits of the coarsest per cycle
  MultigridOptions jacobi = w3;
  jacobi.smoother = Smoother::DampedJacobi;
  jacobi.smoothing_steps = 3;
  jacobi.cycle_index = 1;
  MultigridOptions direct;
  direct.levels = 1;  // one level: the cycle is the direct solve
  std::vector<Case> cases = {
      {"shell, Chebyshev, W", ft::cylinderShell(8, 2, 24, 1), w3, 0},
      {"holey block, damped Jacobi, V, 512 KiB bindings", holeyGrid(7, 24, 12, 10), jacobi, 512 << 10},
      {"holey block, one level", holeyGrid(9), direct, 0}};
  for (Case& c : cases) {
    Multigrid mg(buildHexLevel(c.grid), Material{}, c.options);
    const HexLevel& level = mg.level(0).hex;
    const LoadCase load = c.max_binding_bytes ? LoadCase{someFixed(level, 8), {}} : shellLoad(level);
    mg.setConstraints(load.fixed_mask);
    DeviceMultigrid dmg(mg, {.max_binding_bytes = c.max_binding_bytes});
    const std::vector<float> b = randomVector(mg.level(0).dofCount(), 5);
    std::vector<float> x_native(b.size()), x_device(b.size());
    mg.vcycle(b.data(), x_native.data());
    dmg.cycle(b.data(), x_device.data());
    const double e = relativeDifference(x_device, x_native);
    std::printf("%s: %zu levels, %zu DOFs, device cycle vs native %.2e (%zu submits)\n", c.name, mg.levelCount(),
                b.size(), e, dmg.submits());
    EXPECT_LE(e, 1e-5) << c.name;
    {
      // For scale: the native cycle's own response to float rounding of b (6e-8 relative, random): the
      // coarse solves amplify it on the thin shell to the order of the difference above.
      std::vector<float> bp = b, xp(b.size());
      std::mt19937_64 rng(99);
      for (float& v : bp) v *= float(1 + 6e-8 * (2 * unitInterval(rng) - 1));
      mg.vcycle(bp.data(), xp.data());
      std::printf("  native cycle with b perturbed by 6e-8 relative: %.2e\n", relativeDifference(xp, x_native));
    }
    // Twice: the work vectors are reused, the result must not depend on the previous cycle.
    std::vector<float> again(b.size());
    dmg.cycle(b.data(), again.data());
    EXPECT_LE(relativeDifference(again, x_device), 1e-7) << c.name;
  }
}

TEST(DeviceMultigrid, vulkan_solve_matches_the_native_solve) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  struct Case {
    const char* name;
    VoxelGrid grid;
    double tolerance;
    std::function<LoadCase(const HexLevel&)> load;
  };
  const double h = 1;
  const std::vector<Case> cases = {
      // Cantilever 40 x 4 x 4 mm, clamped at x = 0, 1 N down on the tip face.
      {"cantilever 40 x 4 x 4", ft::boxGrid(40, 4, 4, h), 1e-10,
       [&](const HexLevel& level) {
         LoadCase load = ft::emptyLoad(level);
         for (const uint32_t n : nodesWhere(level, [&](const Eigen::Vector3d& p) { return near(p.x(), 0, h); }))
           load.fixed_mask[n] = 7;
         ft::addFaceTraction(
             level, 0, +1, Eigen::Vector3d(0, 0, -1.0 / 16), [](const Eigen::Vector3d&) { return true; }, load);
         return load;
       }},
      // A thin tube (2 mm wall) clamped at one end, pushed on a patch at the other.
      {"tube shell", ft::cylinderShell(8, 2, 24, 1), 1e-8, shellLoad}};
  for (const Case& c : cases) {
    ElasticitySolverOptions options;
    options.tolerance = c.tolerance;
    options.multigrid.levels = 3;
    ElasticityResult results[2];
    for (int k = 0; k < 2; ++k) {
      options.backend = k == 0 ? gpu::Backend::Cpu : gpu::Backend::Gpu;
      ElasticitySolver solver(c.grid, Material{}, options);
      EXPECT_EQ(solver.backend(), options.backend);
      results[k] = solver.solve(c.load(solver.level()));
    }
    const ElasticityResult &native = results[0], &vulkan = results[1];
    EXPECT_EQ(native.backend, "native");
    EXPECT_EQ(vulkan.backend, "vulkan");
    ASSERT_TRUE(native.converged && vulkan.converged) << c.name;
    double d = 0, s = 0;
    for (std::size_t n = 0; n < native.displacement_mm.size(); ++n)
      d += (vulkan.displacement_mm[n] - native.displacement_mm[n]).squaredNorm(),
          s += native.displacement_mm[n].squaredNorm();
    const double e = std::sqrt(d / s);
    std::printf(
        "%s to %.0e: native %d iterations, Vulkan %d (%zu submits, %.1f GPU ms); peak %.6f / %.6f mm, "
        "displacement difference %.2e, final residuals %.2e / %.2e\n",
        c.name, c.tolerance, native.iterations, vulkan.iterations, vulkan.timings.gpu_submits, vulkan.timings.gpu_ms,
        native.peak_displacement_mm, vulkan.peak_displacement_mm, e, native.final_residual, vulkan.final_residual);
    EXPECT_LE(e, 1e-5) << c.name;
    EXPECT_LE(std::abs(vulkan.iterations - native.iterations), 2) << c.name;
    EXPECT_LE(vulkan.final_residual, c.tolerance) << c.name;
    EXPECT_EQ(vulkan.residual_history.size(), std::size_t(vulkan.iterations) + 1) << c.name;
    EXPECT_GT(vulkan.timings.gpu_submits, 0u) << c.name;
  }
}

TEST(DeviceMultigrid, vulkan_solve_throws_non_convergence_with_the_residual_history) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  ElasticitySolverOptions options;
  options.tolerance = 1e-12;
  options.max_iterations = 2;
  options.multigrid.coarsest_max_dofs = 100;
  options.backend = gpu::Backend::Gpu;
  ElasticitySolver solver(ft::boxGrid(20, 4, 4, 1), Material{}, options);
  LoadCase load = ft::emptyLoad(solver.level());
  for (const uint32_t n : nodesWhere(solver.level(), [](const Eigen::Vector3d& p) { return p.x() < 0.5; }))
    load.fixed_mask[n] = 7;
  for (const uint32_t n : nodesWhere(solver.level(), [](const Eigen::Vector3d& p) { return p.x() > 19.5; }))
    load.nodal_force_n[n].z() = -1;
  try {
    solver.solve(load);
    FAIL() << "no exception";
  } catch (const NonConvergence& e) {
    const std::string what = e.what();
    EXPECT_EQ(e.residual_history.size(), 3u);
    EXPECT_NE(what.find("did not reach the tolerance in 2 iterations"), std::string::npos) << what;
    EXPECT_NE(what.find("relative residual history: 1 "), std::string::npos) << what;
  }
  // Not throwing: the last iterate with its true residual, converged = false; the native backend's
  // two iterations give the same.
  ElasticitySolverOptions quiet = options;
  quiet.throw_if_not_converged = false;
  ElasticityResult r[2];
  for (int k = 0; k < 2; ++k) {
    quiet.backend = k == 0 ? gpu::Backend::Cpu : gpu::Backend::Gpu;
    ElasticitySolver s(ft::boxGrid(20, 4, 4, 1), Material{}, quiet);
    r[k] = s.solve(load);
  }
  EXPECT_FALSE(r[1].converged);
  EXPECT_EQ(r[1].iterations, 2);
  EXPECT_EQ(r[1].final_residual, r[1].residual_history.back());
  std::printf("after 2 iterations: relative residual native %.6g, Vulkan %.6g; peak %.6g / %.6g mm\n",
              r[0].final_residual, r[1].final_residual, r[0].peak_displacement_mm, r[1].peak_displacement_mm);
  // The same two iterations, up to the float cycle and vectors (measured: 5e-5 and 1e-7).
  EXPECT_NEAR(r[1].final_residual / r[0].final_residual, 1.0, 1e-3);
  EXPECT_NEAR(r[1].peak_displacement_mm / r[0].peak_displacement_mm, 1.0, 1e-3);
  // Zero load: zero displacement, no iteration.
  LoadCase zero = ft::emptyLoad(solver.level());
  zero.fixed_mask[0] = 7;
  const ElasticityResult z = solver.solve(zero);
  EXPECT_EQ(z.iterations, 0);
  EXPECT_EQ(z.peak_displacement_mm, 0);
  EXPECT_EQ(z.backend, "vulkan");
}

TEST(DeviceMultigrid, vulkan_solver_follows_changed_supports_and_auto_resolves_as_the_kernels_do) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  ElasticitySolverOptions options;
  options.tolerance = 1e-9;
  options.multigrid.coarsest_max_dofs = 200;
  options.backend = gpu::Backend::Gpu;
  const VoxelGrid grid = ft::boxGrid(20, 4, 4, 1);
  ElasticitySolver solver(grid, Material{}, options);
  LoadCase clamped = ft::emptyLoad(solver.level());
  for (const uint32_t n : nodesWhere(solver.level(), [](const Eigen::Vector3d& p) { return p.x() < 0.5; }))
    clamped.fixed_mask[n] = 7;
  for (const uint32_t n : nodesWhere(solver.level(), [](const Eigen::Vector3d& p) { return p.x() > 19.5; }))
    clamped.nodal_force_n[n].z() = -1;
  // Other supports: both ends clamped, the load at mid-span.
  LoadCase both = clamped;
  for (const uint32_t n : nodesWhere(solver.level(), [](const Eigen::Vector3d& p) { return p.x() > 19.5; }))
    both.fixed_mask[n] = 7, both.nodal_force_n[n].setZero();
  for (const uint32_t n :
       nodesWhere(solver.level(), [](const Eigen::Vector3d& p) { return std::abs(p.x() - 10) < 0.5; }))
    both.nodal_force_n[n].z() = -1;
  solver.solve(clamped);
  const ElasticityResult second = solver.solve(both);  // the device levels are rebuilt for these supports
  ElasticitySolver fresh(grid, Material{}, options);
  const ElasticityResult reference = fresh.solve(both);
  EXPECT_EQ(second.iterations, reference.iterations);
  EXPECT_NEAR(second.peak_displacement_mm / reference.peak_displacement_mm, 1.0, 1e-9);
  // Auto: what gpu::resolveBackend makes of this device (native on lavapipe).
  options.backend = gpu::Backend::Auto;
  ElasticitySolver automatic(grid, Material{}, options);
  EXPECT_EQ(automatic.backend(), gpu::resolveBackend(gpu::Backend::Auto, &ctx->device()));
  EXPECT_EQ(automatic.solve(both).backend, automatic.backend() == gpu::Backend::Gpu ? "vulkan" : "native");
}

TEST(DeviceMultigrid, vulkan_solve_of_bodies_joined_at_patches_matches_native) {
  // The bodies' coarse correction (ElasticitySolverOptions::element_body) rides on the CG loop that
  // both backends share; the Vulkan backend keeps it on the host around its device vectors.
  CASTFORGE_REQUIRE_VULKAN(ctx);
  std::vector<uint32_t> body;
  const VoxelGrid grid = ft::jointedPlates(body);
  ElasticityResult results[2];
  for (int k = 0; k < 2; ++k) {
    ElasticitySolverOptions options;
    options.max_iterations = 2000;
    options.element_body = body;
    options.backend = k == 0 ? gpu::Backend::Cpu : gpu::Backend::Gpu;
    ElasticitySolver solver(grid, Material{}, options);
    results[k] = solver.solve(ft::jointedPlatesLoad(solver.level()));
  }
  const ElasticityResult &native = results[0], &vulkan = results[1];
  EXPECT_EQ(vulkan.backend, "vulkan");
  ASSERT_TRUE(native.converged && vulkan.converged);
  double d = 0, s = 0;
  for (std::size_t n = 0; n < native.displacement_mm.size(); ++n)
    d += (vulkan.displacement_mm[n] - native.displacement_mm[n]).squaredNorm(), s += native.displacement_mm[n].squaredNorm();
  std::printf("jointed plates: native %d iterations, Vulkan %d; displacement difference %.2e\n", native.iterations, vulkan.iterations,
              std::sqrt(d / s));
  EXPECT_LE(std::sqrt(d / s), 1e-5);
  EXPECT_LE(std::abs(vulkan.iterations - native.iterations), 3);
}
