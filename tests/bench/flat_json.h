// A strict parser for the one-level JSON objects cosafe-loop-bench prints
// ({"key": number | "string" | true | false | null, ...}), so the tests
// check that the line is well-formed JSON, not just that it contains keys.
#pragma once

#include <cctype>
#include <cstdlib>
#include <map>
#include <optional>
#include <string>

namespace cosafe::bench::testing {

// A value: `text` is the string's contents or the literal as written.
struct FlatJsonValue {
  enum class Kind { kNumber, kString, kBool, kNull } kind = Kind::kNull;
  std::string text;
  double number = 0.0;  // kNumber only
};

// nullopt unless `line` is exactly one such object (surrounding spaces allowed).
inline std::optional<std::map<std::string, FlatJsonValue>> ParseFlatJson(const std::string& line) {
  size_t i = 0;
  auto skip = [&] {
    while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
  };
  auto string = [&](std::string* out) {
    if (i >= line.size() || line[i] != '"') return false;
    ++i;
    while (i < line.size() && line[i] != '"') {
      if (line[i] == '\\' || static_cast<unsigned char>(line[i]) < 0x20) return false;
      out->push_back(line[i++]);
    }
    if (i >= line.size()) return false;
    ++i;
    return true;
  };
  std::map<std::string, FlatJsonValue> out;
  skip();
  if (i >= line.size() || line[i++] != '{') return std::nullopt;
  skip();
  if (i < line.size() && line[i] == '}') {
    ++i;
  } else {
    for (;;) {
      skip();
      std::string key;
      if (!string(&key) || out.count(key) != 0) return std::nullopt;
      skip();
      if (i >= line.size() || line[i++] != ':') return std::nullopt;
      skip();
      FlatJsonValue v;
      if (i < line.size() && line[i] == '"') {
        v.kind = FlatJsonValue::Kind::kString;
        if (!string(&v.text)) return std::nullopt;
      } else {
        for (const char* lit : {"true", "false", "null"}) {
          if (line.compare(i, std::string(lit).size(), lit) == 0) {
            v.kind = lit[0] == 'n' ? FlatJsonValue::Kind::kNull : FlatJsonValue::Kind::kBool;
            v.text = lit;
            i += v.text.size();
            break;
          }
        }
        if (v.text.empty()) {
          const char* begin = line.c_str() + i;
          char* end = nullptr;
          v.number = std::strtod(begin, &end);
          if (end == begin || *begin == '+' || *begin == '.' || std::isspace(*begin)) {
            return std::nullopt;
          }
          v.kind = FlatJsonValue::Kind::kNumber;
          v.text.assign(begin, static_cast<size_t>(end - begin));
          i += static_cast<size_t>(end - begin);
        }
      }
      out[key] = v;
      skip();
      if (i < line.size() && line[i] == ',') {
        ++i;
        continue;
      }
      if (i < line.size() && line[i] == '}') {
        ++i;
        break;
      }
      return std::nullopt;
    }
  }
  skip();
  if (i != line.size()) return std::nullopt;
  return out;
}

}  // namespace cosafe::bench::testing
