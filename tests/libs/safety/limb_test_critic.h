// An analytic Q_safe for the gateway's tests, independent of any training:
// Q(x, u) = margin - ||theta + step * dir(u)|| with dir(u) the unit vector
// of quadrant move u (u1 = (+1, +1)/sqrt 2: up + right bends +x and +y), so
// pi_safe points back to the origin and a move that bends further out
// scores lower.
#pragma once

#include <cmath>

#include "Eigen/Core"
#include "libs/safety/q_filter.h"

namespace cosafe::safety::testing {

class AnalyticLimbCritic final : public SafetyCritic {
 public:
  AnalyticLimbCritic(double margin = 20.0, double step = 5.0) : margin_(margin), step_(step) {}
  static Eigen::Vector2d Direction(int move) {
    constexpr double k = 0.7071067811865476;
    switch (move) {
      case 0: return {k, k};
      case 1: return {-k, k};
      case 2: return {-k, -k};
      default: return {k, -k};
    }
  }
  double Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) override {
    const int move = static_cast<int>(std::lround(u(0)));
    return margin_ - (x.head<2>() + step_ * Direction(move)).norm();
  }
  void SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) override {
    u->resize(1);
    int best = 0;
    Eigen::VectorXd m(1);
    double best_q = -1e300;
    for (int k = 0; k < 4; ++k) {
      m(0) = k;
      const double q = Q(x, m);
      if (q > best_q) {
        best_q = q;
        best = k;
      }
    }
    (*u)(0) = best;
  }
  double V(const Eigen::VectorXd& x) override {
    Eigen::VectorXd u(1);
    SafeAction(x, &u);
    return Q(x, u);
  }
  void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) override { *g = Eigen::VectorXd::Zero(x.size()); }

 private:
  double margin_, step_;
};

}  // namespace cosafe::safety::testing
