#include "json_doc.h"

#include <cmath>
#include <cstdio>

#include "absl/strings/str_cat.h"

namespace handlift::io::internal {
namespace {

using Json = nlohmann::json;

// Records the line of every value of an already validated JSON text, keyed
// by JsonDoc path. Nesting deeper than kMaxDepth is skipped, not recorded.
class LineScanner {
 public:
  LineScanner(absl::string_view s, absl::flat_hash_map<std::string, int>* out) : s_(s), out_(out) {}

  void Run() { Value("", 0); }

 private:
  static constexpr int kMaxDepth = 32;

  void SkipSpace() {
    while (i_ < s_.size()) {
      const char c = s_[i_];
      if (c == '\n') {
        ++line_;
      } else if (c != ' ' && c != '\t' && c != '\r') {
        return;
      }
      ++i_;
    }
  }
  std::string StringToken() {  // at the opening quote
    std::string raw;
    ++i_;
    while (i_ < s_.size() && s_[i_] != '"') {
      if (s_[i_] == '\\' && i_ + 1 < s_.size()) ++i_;
      raw.push_back(s_[i_]);
      ++i_;
    }
    ++i_;
    return raw;
  }
  // Skips a value of any depth without recursion.
  void SkipNested() {
    int depth = 0;
    do {
      if (i_ >= s_.size()) return;
      const char c = s_[i_];
      if (c == '"') {
        StringToken();
        continue;
      }
      if (c == '{' || c == '[') ++depth;
      if (c == '}' || c == ']') --depth;
      if (c == '\n') ++line_;
      ++i_;
    } while (depth > 0);
  }
  void Value(const std::string& path, int depth) {
    SkipSpace();
    if (i_ >= s_.size()) return;
    out_->emplace(path, line_);
    const char c = s_[i_];
    if (depth >= kMaxDepth && (c == '{' || c == '[')) {
      SkipNested();
      return;
    }
    if (c == '{') {
      ++i_;
      while (true) {
        SkipSpace();
        if (i_ >= s_.size()) return;
        if (s_[i_] == '}') {
          ++i_;
          return;
        }
        if (s_[i_] == ',') {
          ++i_;
          continue;
        }
        const std::string key = StringToken();
        SkipSpace();
        if (i_ < s_.size() && s_[i_] == ':') ++i_;
        Value(path.empty() ? key : absl::StrCat(path, ".", key), depth + 1);
      }
    }
    if (c == '[') {
      ++i_;
      int k = 0;
      while (true) {
        SkipSpace();
        if (i_ >= s_.size()) return;
        if (s_[i_] == ']') {
          ++i_;
          return;
        }
        if (s_[i_] == ',') {
          ++i_;
          continue;
        }
        Value(absl::StrCat(path, "[", k++, "]"), depth + 1);
      }
    }
    if (c == '"') {
      StringToken();
      return;
    }
    while (i_ < s_.size() && s_[i_] != ',' && s_[i_] != ']' && s_[i_] != '}' && s_[i_] != ' ' &&
           s_[i_] != '\n' && s_[i_] != '\t' && s_[i_] != '\r') {
      ++i_;
    }
  }

  absl::string_view s_;
  absl::flat_hash_map<std::string, int>* out_;
  size_t i_ = 0;
  int line_ = 1;
};

const char* TypeName(const Json& v) {
  switch (v.type()) {
    case Json::value_t::null:
      return "null";
    case Json::value_t::object:
      return "an object";
    case Json::value_t::array:
      return "an array";
    case Json::value_t::string:
      return "a string";
    case Json::value_t::boolean:
      return "a boolean";
    case Json::value_t::number_integer:
    case Json::value_t::number_unsigned:
    case Json::value_t::number_float:
      return "a number";
    default:
      return "an unsupported value";
  }
}

// A scalar's JSON text. Strings need not be valid UTF-8 (a comment may hold
// a file path): dump() would throw type_error 316 on a bad byte, `replace`
// writes U+FFFD for it instead.
std::string Dump(const nlohmann::ordered_json& v) {
  return v.dump(-1, ' ', false, nlohmann::ordered_json::error_handler_t::replace);
}

void AppendNumber(const nlohmann::ordered_json& v, int digits, std::string* out) {
  if (v.is_number_float() && digits > 0) {
    const double d = v.get<double>();
    char buf[40];
    std::snprintf(buf, sizeof(buf), "%.*g", digits, d);
    out->append(buf);
  } else {
    out->append(Dump(v));
  }
}

void Emit(const nlohmann::ordered_json& v, int indent, int digits, std::string* out) {
  const std::string pad(static_cast<size_t>(indent + 2), ' ');
  if (v.is_object()) {
    if (v.empty()) {
      out->append("{}");
      return;
    }
    out->append("{\n");
    bool first = true;
    for (auto it = v.begin(); it != v.end(); ++it) {
      if (!first) out->append(",\n");
      first = false;
      out->append(pad);
      out->append(Dump(nlohmann::ordered_json(it.key())));
      out->append(": ");
      Emit(it.value(), indent + 2, digits, out);
    }
    out->append("\n");
    out->append(static_cast<size_t>(indent), ' ');
    out->append("}");
    return;
  }
  if (v.is_array()) {
    bool scalars = true;
    for (const auto& e : v) scalars = scalars && !e.is_structured();
    if (scalars) {
      out->append("[");
      for (size_t k = 0; k < v.size(); ++k) {
        if (k) out->append(", ");
        Emit(v[k], indent, digits, out);
      }
      out->append("]");
      return;
    }
    out->append("[\n");
    for (size_t k = 0; k < v.size(); ++k) {
      if (k) out->append(",\n");
      out->append(pad);
      Emit(v[k], indent + 2, digits, out);
    }
    out->append("\n");
    out->append(static_cast<size_t>(indent), ' ');
    out->append("]");
    return;
  }
  if (v.is_number()) {
    AppendNumber(v, digits, out);
    return;
  }
  out->append(Dump(v));
}

}  // namespace

absl::StatusOr<JsonDoc> JsonDoc::Parse(absl::string_view content, absl::string_view source) {
  JsonDoc doc;
  doc.source_ = std::string(source);
  try {
    doc.root_ = Json::parse(content.begin(), content.end());
  } catch (const Json::parse_error& e) {
    // e.byte is 1-based and points at the offending character.
    const size_t byte = e.byte == 0 ? 0 : std::min<size_t>(e.byte - 1, content.size());
    int line = 1, column = 1;
    for (size_t i = 0; i < byte; ++i) {
      if (content[i] == '\n') {
        ++line;
        column = 1;
      } else {
        ++column;
      }
    }
    std::string what = e.what();
    // Drop nlohmann's "[json.exception.parse_error.101] parse error at line 3, column 5: ".
    if (const size_t p = what.find(": "); p != std::string::npos && what.rfind("[json", 0) == 0) {
      what = what.substr(p + 2);
    }
    return absl::InvalidArgumentError(
        absl::StrCat(source, ":", line, ":", column, ": invalid JSON: ", what));
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(source, ": invalid JSON: ", e.what()));
  }
  LineScanner(content, &doc.lines_).Run();
  return doc;
}

int JsonDoc::LineOf(const std::string& path) const {
  auto it = lines_.find(path);
  return it == lines_.end() ? 1 : it->second;
}

std::string JsonDoc::Child(const std::string& path, absl::string_view key) {
  return path.empty() ? std::string(key) : absl::StrCat(path, ".", key);
}

std::string JsonDoc::Display(const std::string& path) {
  return path.empty() ? std::string("the top level") : absl::StrCat("'", path, "'");
}

absl::Status JsonDoc::Error(const std::string& path, absl::string_view reason) const {
  return absl::InvalidArgumentError(absl::StrCat(source_, ":", LineOf(path), ": ", reason));
}

absl::Status JsonDoc::ExpectObject(const JsonNode& node) const {
  if (!node.value->is_object()) {
    return Error(node.path, absl::StrCat(Display(node.path), " must be an object, got ",
                                         TypeName(*node.value)));
  }
  return absl::OkStatus();
}

bool JsonDoc::Has(const JsonNode& obj, absl::string_view key) {
  return obj.value->is_object() && obj.value->contains(key);
}

absl::StatusOr<JsonNode> JsonDoc::Member(const JsonNode& obj, absl::string_view key) const {
  HANDLIFT_IO_RETURN_IF_ERROR(ExpectObject(obj));
  const auto it = obj.value->find(key);
  if (it == obj.value->end()) {
    return Error(obj.path, absl::StrCat("missing field '", Child(obj.path, key), "'"));
  }
  return JsonNode{&*it, Child(obj.path, key)};
}

absl::StatusOr<double> JsonDoc::Number(const JsonNode& obj, absl::string_view key) const {
  HANDLIFT_IO_ASSIGN_OR_RETURN(JsonNode n, Member(obj, key));
  if (!n.value->is_number()) {
    return Error(n.path,
                 absl::StrCat("field '", n.path, "' must be a number, got ", TypeName(*n.value)));
  }
  const double v = n.value->get<double>();
  if (!std::isfinite(v)) {
    return Error(n.path, absl::StrCat("field '", n.path, "' is not finite"));
  }
  return v;
}

absl::StatusOr<int64_t> JsonDoc::Integer(const JsonNode& obj, absl::string_view key) const {
  HANDLIFT_IO_ASSIGN_OR_RETURN(JsonNode n, Member(obj, key));
  if (n.value->is_number_integer() || n.value->is_number_unsigned()) {
    if (n.value->is_number_unsigned() &&
        n.value->get<uint64_t>() > static_cast<uint64_t>(INT64_MAX)) {
      return Error(n.path, absl::StrCat("field '", n.path, "' is out of range"));
    }
    return n.value->get<int64_t>();
  }
  if (n.value->is_number_float()) {
    const double v = n.value->get<double>();
    if (std::isfinite(v) && v == std::floor(v) && std::abs(v) < 9e15) {
      return static_cast<int64_t>(v);
    }
  }
  return Error(n.path, absl::StrCat("field '", n.path, "' must be an integer, got ",
                                    n.value->is_number() ? n.value->dump() : TypeName(*n.value)));
}

absl::StatusOr<std::string> JsonDoc::String(const JsonNode& obj, absl::string_view key) const {
  HANDLIFT_IO_ASSIGN_OR_RETURN(JsonNode n, Member(obj, key));
  if (!n.value->is_string()) {
    return Error(n.path,
                 absl::StrCat("field '", n.path, "' must be a string, got ", TypeName(*n.value)));
  }
  return n.value->get<std::string>();
}

absl::StatusOr<std::vector<double>> JsonDoc::NumberArray(const JsonNode& obj, absl::string_view key,
                                                         size_t min_size, size_t max_size) const {
  HANDLIFT_IO_ASSIGN_OR_RETURN(JsonNode n, Member(obj, key));
  const std::string want =
      min_size == max_size ? absl::StrCat(min_size) : absl::StrCat(min_size, " to ", max_size);
  if (!n.value->is_array() || n.value->size() < min_size || n.value->size() > max_size) {
    return Error(n.path,
                 absl::StrCat("field '", n.path, "' must be an array of ", want, " numbers"));
  }
  std::vector<double> out;
  for (size_t k = 0; k < n.value->size(); ++k) {
    const Json& e = (*n.value)[k];
    const std::string path = absl::StrCat(n.path, "[", k, "]");
    if (!e.is_number() || !std::isfinite(e.get<double>())) {
      return Error(path,
                   absl::StrCat("field '", path, "' must be a finite number, got ", TypeName(e)));
    }
    out.push_back(e.get<double>());
  }
  return out;
}

absl::Status JsonDoc::OnlyKeys(const JsonNode& obj,
                               std::initializer_list<absl::string_view> allowed) const {
  HANDLIFT_IO_RETURN_IF_ERROR(ExpectObject(obj));
  for (auto it = obj.value->begin(); it != obj.value->end(); ++it) {
    bool known = false;
    for (absl::string_view a : allowed) known = known || a == it.key();
    if (!known) {
      const std::string path = Child(obj.path, it.key());
      return Error(path, absl::StrCat("unknown field '", path, "'"));
    }
  }
  return absl::OkStatus();
}

std::string FormatJson(const nlohmann::ordered_json& value, int significant_digits) {
  std::string out;
  Emit(value, 0, significant_digits, &out);
  out.push_back('\n');
  return out;
}

}  // namespace handlift::io::internal
