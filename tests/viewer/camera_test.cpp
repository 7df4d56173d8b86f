// The orbit camera's CPU projection: pixels and rays agree, presets look where they say.
#include "viewer/camera.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <numbers>

namespace castforge::viewer {
namespace {

SceneFrame limbFrame() {
  SceneFrame f;
  f.centre = {10, -5, 120};
  f.axis = Eigen::Vector3d::UnitZ();
  f.front = Eigen::Vector3d::UnitY();
  f.radius_mm = 130;
  return f;
}

TEST(Camera, a_point_on_the_ray_through_a_pixel_projects_back_to_it) {
  for (ViewPreset preset : {ViewPreset::Front, ViewPreset::Back, ViewPreset::Left, ViewPreset::Right, ViewPreset::Iso}) {
    Camera c = presetCamera(limbFrame(), preset, 640, 480);
    c.orbit(0.3, -0.2);
    c.pan(12, -7);
    for (const auto& [x, y] : {std::pair{0.5, 0.5}, std::pair{320.0, 240.0}, std::pair{600.25, 17.75}}) {
      const Ray r = c.rayThrough(x, y);
      EXPECT_NEAR(r.direction.norm(), 1.0, 1e-12);
      const Eigen::Vector2d back = c.project(r.origin + 250 * r.direction);
      EXPECT_NEAR(back.x(), x, 1e-6);
      EXPECT_NEAR(back.y(), y, 1e-6);
    }
  }
}

TEST(Camera, presets_face_the_limb_from_their_side_with_the_axis_up) {
  const SceneFrame f = limbFrame();
  const Camera front = presetCamera(f, ViewPreset::Front, 800, 800);
  EXPECT_GT((front.eye() - f.centre).normalized().dot(f.front), 0.999);
  const Camera back = presetCamera(f, ViewPreset::Back, 800, 800);
  EXPECT_LT((back.eye() - f.centre).normalized().dot(f.front), -0.999);
  const Camera left = presetCamera(f, ViewPreset::Left, 800, 800);
  EXPECT_NEAR((left.eye() - f.centre).normalized().dot(f.front), 0, 1e-9);
  // The centre is in the middle of the image; up the axis is up on screen (smaller y).
  const Eigen::Vector2d centre = front.project(f.centre);
  EXPECT_NEAR(centre.x(), 400, 1e-6);
  EXPECT_NEAR(centre.y(), 400, 1e-6);
  EXPECT_LT(front.project(f.centre + 50 * f.axis).y(), centre.y());
  // The whole bounding sphere is inside the image.
  const Eigen::Vector3d side = f.axis.cross(f.front);
  for (const Eigen::Vector3d& d : {f.axis, Eigen::Vector3d(-f.axis), side, Eigen::Vector3d(-side)}) {
    const Eigen::Vector2d p = front.project(f.centre + f.radius_mm * d);
    EXPECT_GT(p.x(), 0);
    EXPECT_LT(p.x(), 800);
    EXPECT_GT(p.y(), 0);
    EXPECT_LT(p.y(), 800);
  }
}

TEST(Camera, zoom_and_orbit_keep_their_limits) {
  Camera c = presetCamera(limbFrame(), ViewPreset::Front, 400, 300);
  const double d = c.distance_mm;
  c.zoom(0.5);
  EXPECT_NEAR(c.distance_mm, 0.5 * d, 1e-9);
  c.zoom(1e-6);
  EXPECT_NEAR(c.distance_mm, 0.05 * c.frame.radius_mm, 1e-9);
  c.orbit(0, 10);
  EXPECT_NEAR(c.pitch_rad, 89 * std::numbers::pi / 180, 1e-12);
}

}  // namespace
}  // namespace castforge::viewer
