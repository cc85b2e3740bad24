// Status helpers shared by every cosafe library and service.
//
// Every boundary (files, DDS, SQLite, gRPC, serial, config, environment
// actions) returns absl::Status or absl::StatusOr<T>; these macros keep the
// propagation terse without exceptions.
#pragma once

#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"

#define COSAFE_STATUS_CONCAT_INNER_(a, b) a##b
#define COSAFE_STATUS_CONCAT_(a, b) COSAFE_STATUS_CONCAT_INNER_(a, b)

// Returns from the enclosing function if `expr` (an absl::Status) is not OK.
#define COSAFE_RETURN_IF_ERROR(expr)                 \
  do {                                               \
    ::absl::Status cosafe_status_ = (expr);          \
    if (!cosafe_status_.ok()) return cosafe_status_; \
  } while (false)

// COSAFE_ASSIGN_OR_RETURN(lhs, expr): evaluates `expr` (an absl::StatusOr<T>);
// on error returns its status, else moves the value into `lhs`, which may be
// a declaration (`auto x`) or an existing variable.
#define COSAFE_ASSIGN_OR_RETURN(lhs, expr) \
  COSAFE_ASSIGN_OR_RETURN_IMPL_(COSAFE_STATUS_CONCAT_(cosafe_statusor_, __LINE__), lhs, expr)

#define COSAFE_ASSIGN_OR_RETURN_IMPL_(tmp, lhs, expr) \
  auto tmp = (expr);                                  \
  if (!tmp.ok()) return std::move(tmp).status();      \
  lhs = std::move(tmp).value()

namespace cosafe::core {

// Prefixes a non-OK status's message with `context` ("loading x: ...");
// keeps the code. OK passes through.
absl::Status Annotate(const absl::Status& status, absl::string_view context);

}  // namespace cosafe::core
