#include "libs/core/validate.h"

namespace cosafe::core {

absl::Status RequireFinite(absl::string_view field, double value) {
  if (std::isfinite(value)) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(field, " must be finite, got ", value));
}

absl::Status RequireAllFinite(absl::string_view field, std::span<const double> values) {
  for (size_t i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, "[", i, "] must be finite, got ", values[i]));
    }
  }
  return absl::OkStatus();
}

absl::Status RequirePositive(absl::string_view field, double value) {
  if (std::isfinite(value) && value > 0.0) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(field, " must be > 0, got ", value));
}

absl::Status RequireNonNegative(absl::string_view field, double value) {
  if (std::isfinite(value) && value >= 0.0) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(field, " must be >= 0, got ", value));
}

absl::Status RequireInRange(absl::string_view field, double value, double lo, double hi) {
  if (std::isfinite(value) && value >= lo && value <= hi) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(field, " must be in [", lo, ", ", hi, "], got ", value));
}

absl::Status RequireLess(absl::string_view lo_field, double lo, absl::string_view hi_field,
                         double hi) {
  if (std::isfinite(lo) && std::isfinite(hi) && lo < hi) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(lo_field, " (", lo, ") must be < ", hi_field, " (", hi, ")"));
}

}  // namespace cosafe::core
