// Validation helpers for options structs and boundary inputs: each returns
// InvalidArgument naming the offending field, so every component validates
// its options once with the same wording.
#pragma once

#include <cmath>
#include <span>
#include "absl/strings/string_view.h"

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace cosafe::core {

// `field` must be finite.
absl::Status RequireFinite(absl::string_view field, double value);
// Every element of `values` must be finite; the error names the index.
absl::Status RequireAllFinite(absl::string_view field, std::span<const double> values);
// `field` must be finite and > 0.
absl::Status RequirePositive(absl::string_view field, double value);
// `field` must be finite and >= 0.
absl::Status RequireNonNegative(absl::string_view field, double value);
// `field` must be finite and lie in [lo, hi].
absl::Status RequireInRange(absl::string_view field, double value, double lo, double hi);
// `field` must satisfy lo < field (strictly), used for ordered pairs.
absl::Status RequireLess(absl::string_view lo_field, double lo, absl::string_view hi_field,
                         double hi);

}  // namespace cosafe::core
