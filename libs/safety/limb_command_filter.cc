#include "libs/safety/limb_command_filter.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace cosafe::safety {
namespace {

constexpr int kUp = 0, kDown = 1, kLeft = 2, kRight = 3;
// The two coils of each quadrant move (thesis Fig. 3.6).
constexpr std::array<std::array<int, 2>, 4> kMoveCoils = {{
    {kUp, kRight}, {kUp, kLeft}, {kDown, kLeft}, {kDown, kRight}}};

}  // namespace

CoilDuty MoveDuties(int move, double duty) {
  CoilDuty out{};
  if (move < 0 || move > 3) return out;
  for (int c : kMoveCoils[static_cast<size_t>(move)]) out[static_cast<size_t>(c)] = duty;
  return out;
}

int QuadrantOf(const CoilDuty& duties) {
  int best = -1;
  double best_sum = 0.0;
  for (int m = 0; m < 4; ++m) {
    const auto& coils = kMoveCoils[static_cast<size_t>(m)];
    const double sum = duties[static_cast<size_t>(coils[0])] + duties[static_cast<size_t>(coils[1])];
    if (sum > best_sum) {
      best_sum = sum;
      best = m;
    }
  }
  return best;
}

ThetaRateEstimator::ThetaRateEstimator(int window) : window_(std::clamp(window, 2, 16)) {}

std::array<double, 2> ThetaRateEstimator::Add(double time_ms, double theta_x_deg,
                                              double theta_y_deg) {
  if (count_ > 0) {
    const int last = (head_ + window_ - 1) % window_;
    if (time_ms <= t_[static_cast<size_t>(last)]) count_ = 0;
  }
  t_[static_cast<size_t>(head_)] = time_ms;
  x_[static_cast<size_t>(head_)] = theta_x_deg;
  y_[static_cast<size_t>(head_)] = theta_y_deg;
  head_ = (head_ + 1) % window_;
  count_ = std::min(count_ + 1, window_);
  if (count_ < 2) return {0.0, 0.0};
  double mt = 0.0, mx = 0.0, my = 0.0;
  for (int k = 0; k < count_; ++k) {
    const size_t i = static_cast<size_t>((head_ + window_ - 1 - k) % window_);
    mt += t_[i];
    mx += x_[i];
    my += y_[i];
  }
  mt /= count_;
  mx /= count_;
  my /= count_;
  double stt = 0.0, stx = 0.0, sty = 0.0;
  for (int k = 0; k < count_; ++k) {
    const size_t i = static_cast<size_t>((head_ + window_ - 1 - k) % window_);
    const double dt = t_[i] - mt;
    stt += dt * dt;
    stx += dt * (x_[i] - mx);
    sty += dt * (y_[i] - my);
  }
  if (stt <= 0.0) return {0.0, 0.0};
  return {1000.0 * stx / stt, 1000.0 * sty / stt};  // per ms -> per s
}

absl::Status ValidateLimbFilterOptions(const LimbFilterOptions& o) {
  const auto unit = [](double v) { return std::isfinite(v) && v > 0.0 && v <= 1.0; };
  if (!unit(o.discrete_duty)) {
    return absl::InvalidArgumentError(
        absl::StrCat("LimbFilterOptions.discrete_duty must be in (0, 1], got ", o.discrete_duty));
  }
  if (!unit(o.max_duty)) {
    return absl::InvalidArgumentError(
        absl::StrCat("LimbFilterOptions.max_duty must be in (0, 1], got ", o.max_duty));
  }
  if (!std::isfinite(o.eps2)) {
    return absl::InvalidArgumentError("LimbFilterOptions.eps2 must be finite");
  }
  return absl::OkStatus();
}

LimbCommandFilter::LimbCommandFilter(SafetyCritic* critic, const LimbFilterOptions& options)
    : critic_(critic), options_(options), x_(4), u_(1), u_safe_(1) {}

CoilDuty LimbCommandFilter::Capped(const CoilDuty& duty) const {
  CoilDuty out{};
  for (size_t c = 0; c < 4; ++c) {
    const double d = std::isfinite(duty[c]) ? duty[c] : 0.0;
    out[c] = std::clamp(d, 0.0, options_.max_duty);
  }
  return out;
}

LimbDecision LimbCommandFilter::Decide(const Eigen::Vector4d& x, const LimbNominal& nominal,
                                       bool bypass) {
  LimbDecision d;
  const bool off_move = nominal.move == 4;
  const int quadrant = nominal.move >= 0 ? (off_move ? -1 : nominal.move) : QuadrantOf(nominal.duty);
  d.nominal_move = off_move && options_.include_off_action ? 4 : quadrant;
  const CoilDuty requested =
      nominal.move >= 0 ? MoveDuties(nominal.move, options_.discrete_duty) : nominal.duty;
  if (quadrant < 0 || bypass) {  // all off is the safe state; bypass = unfiltered sequence
    d.applied = Capped(requested);
    d.applied_move = nominal.move >= 0 ? nominal.move : -1;
    return d;
  }
  if (critic_ == nullptr) {
    d.no_critic = true;
    d.intervened = true;
    return d;
  }
  x_ = x;
  u_(0) = static_cast<double>(quadrant);
  QSafetyFilter filter(critic_, options_.eps2);
  const FilterResult r = filter.Filter(x_, u_, &u_safe_);
  d.filtered = true;
  d.q = std::isfinite(r.q_task) ? r.q_task : 0.0;
  d.v = critic_->V(x_);
  if (!std::isfinite(d.v)) d.v = 0.0;
  if (!r.intervened) {
    d.applied = Capped(requested);
    d.applied_move = nominal.move >= 0 ? nominal.move : -1;
    return d;
  }
  d.intervened = true;
  const int safe_move = static_cast<int>(std::lround(u_safe_(0)));
  d.applied_move = safe_move;
  d.applied = safe_move >= 0 && safe_move <= 3 ? Capped(MoveDuties(safe_move, options_.discrete_duty))
                                               : CoilDuty{};
  return d;
}

}  // namespace cosafe::safety
