// Private to handlift_io: a parsed JSON document that remembers on which
// line every value starts, so that errors can say "file:line: reason"
// (nlohmann::json keeps no positions). Nothing here throws.
#ifndef HANDLIFT_IO_SRC_JSON_DOC_H_
#define HANDLIFT_IO_SRC_JSON_DOC_H_

#include <initializer_list>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

#define HANDLIFT_IO_CONCAT_INNER(a, b) a##b
#define HANDLIFT_IO_CONCAT(a, b) HANDLIFT_IO_CONCAT_INNER(a, b)
// NOLINTBEGIN(bugprone-macro-parentheses): lhs is a declaration, not an expression.
#define HANDLIFT_IO_ASSIGN_OR_RETURN_IMPL(tmp, lhs, expr) \
  auto tmp = (expr);                                      \
  if (!tmp.ok()) return tmp.status();                     \
  lhs = *std::move(tmp)
// lhs = *expr, or returns expr's status.
#define HANDLIFT_IO_ASSIGN_OR_RETURN(lhs, expr) \
  HANDLIFT_IO_ASSIGN_OR_RETURN_IMPL(HANDLIFT_IO_CONCAT(status_or_, __LINE__), lhs, expr)
// NOLINTEND(bugprone-macro-parentheses)
#define HANDLIFT_IO_RETURN_IF_ERROR(expr) \
  do {                                    \
    absl::Status status_ = (expr);        \
    if (!status_.ok()) return status_;    \
  } while (0)

namespace handlift::io::internal {

// A value inside a JsonDoc: the value and its path ("" for the root,
// "limits.theta_min_deg.index[2]" below it).
struct JsonNode {
  const nlohmann::json* value = nullptr;
  std::string path;
};

class JsonDoc {
 public:
  // InvalidArgument "<source>:<line>:<column>: invalid JSON: ..." on a syntax
  // error.
  static absl::StatusOr<JsonDoc> Parse(absl::string_view content, absl::string_view source);

  JsonNode Root() const { return {&root_, ""}; }
  // The line the value at `path` starts on (1 if unknown).
  int LineOf(const std::string& path) const;
  // "<source>:<line of path>: <reason>".
  absl::Status Error(const std::string& path, absl::string_view reason) const;

  // Requires `node` to be an object.
  absl::Status ExpectObject(const JsonNode& node) const;
  // obj[key]; errors: missing field (at obj's line).
  absl::StatusOr<JsonNode> Member(const JsonNode& obj, absl::string_view key) const;
  // Whether obj has `key`.
  static bool Has(const JsonNode& obj, absl::string_view key);
  // Typed members. Numbers must be finite; integers must be integral.
  absl::StatusOr<double> Number(const JsonNode& obj, absl::string_view key) const;
  absl::StatusOr<int64_t> Integer(const JsonNode& obj, absl::string_view key) const;
  absl::StatusOr<std::string> String(const JsonNode& obj, absl::string_view key) const;
  // An array of min_size..max_size finite numbers.
  absl::StatusOr<std::vector<double>> NumberArray(const JsonNode& obj, absl::string_view key,
                                                  size_t min_size, size_t max_size) const;
  // Fails on the first key of `obj` not in `allowed`.
  absl::Status OnlyKeys(const JsonNode& obj,
                        std::initializer_list<absl::string_view> allowed) const;

  const std::string& source() const { return source_; }

 private:
  JsonDoc() = default;
  static std::string Child(const std::string& path, absl::string_view key);
  static std::string Display(const std::string& path);
  nlohmann::json root_;
  std::string source_;
  absl::flat_hash_map<std::string, int> lines_;
};

// Writes `value` as indented JSON: one object member per line, arrays of
// scalars on one line. Floating-point numbers get `significant_digits`
// digits (12 is exact enough for millimetres and degrees converted from SI
// units and avoids 81.19999999999999); 0 gives the shortest exact form. Bytes
// of strings that are not valid UTF-8 are written as U+FFFD; nothing throws.
std::string FormatJson(const nlohmann::ordered_json& value, int significant_digits);

}  // namespace handlift::io::internal

#endif  // HANDLIFT_IO_SRC_JSON_DOC_H_
