#pragma once
// L-BFGS (two-loop recursion, H0 = s'y / y'y) with an Armijo backtracking line search, for the
// planar layout's augmented-Lagrangian subproblems. Not a public header.

#include <Eigen/Core>
#include <cmath>
#include <deque>

namespace castforge::inner::detail {

/// Minimizes f from x (f(x, grad) returns the value and fills the gradient). Returns the iterations
/// taken; stops when |grad|_inf <= gradient_tolerance or no step lowers f.
template <class F>
int minimizeLbfgs(Eigen::VectorXd& x, F&& f, int max_iterations, double gradient_tolerance, int memory = 8) {
  Eigen::VectorXd g(x.size()), g_next(x.size()), x_next(x.size());
  double fx = f(x, g);
  std::deque<std::pair<Eigen::VectorXd, Eigen::VectorXd>> pairs;  // (s, y)
  int it = 0;
  for (; it < max_iterations; ++it) {
    if (g.lpNorm<Eigen::Infinity>() <= gradient_tolerance) break;
    Eigen::VectorXd q = g;
    std::vector<double> alpha(pairs.size());
    for (int i = int(pairs.size()) - 1; i >= 0; --i) {
      const auto& [s, y] = pairs[i];
      alpha[i] = s.dot(q) / y.dot(s);
      q -= alpha[i] * y;
    }
    if (!pairs.empty()) q *= pairs.back().first.dot(pairs.back().second) / pairs.back().second.squaredNorm();
    else q *= 1.0 / std::max(1.0, g.norm());
    for (std::size_t i = 0; i < pairs.size(); ++i) {
      const auto& [s, y] = pairs[i];
      const double beta = y.dot(q) / y.dot(s);
      q += (alpha[i] - beta) * s;
    }
    Eigen::VectorXd direction = -q;
    double slope = g.dot(direction);
    if (!(slope < 0)) {
      pairs.clear();
      direction = -g / std::max(1.0, g.norm());
      slope = g.dot(direction);
    }
    double step = 1, f_next = 0;
    bool accepted = false;
    for (int k = 0; k < 40; ++k) {
      x_next = x + step * direction;
      f_next = f(x_next, g_next);
      if (std::isfinite(f_next) && f_next <= fx + 1e-4 * step * slope) {
        accepted = true;
        break;
      }
      step *= 0.5;
    }
    if (!accepted) break;
    Eigen::VectorXd s = x_next - x, y = g_next - g;
    x.swap(x_next);
    g.swap(g_next);
    const double previous = fx;
    fx = f_next;
    if (y.dot(s) > 1e-12 * y.squaredNorm()) {
      pairs.emplace_back(std::move(s), std::move(y));
      if (int(pairs.size()) > memory) pairs.pop_front();
    }
    if (std::abs(previous - fx) <= 1e-15 * std::max(1.0, std::abs(fx))) break;
  }
  return it;
}

}  // namespace castforge::inner::detail
