// A directory of a test's own for the files it writes, removed with
// everything in it when the object goes, so a suite leaves nothing behind.
// It is made by mkdtemp under GoogleTest's TempDir() (TEST_TMPDIR when set,
// else /tmp), so two runs of the same test at once (two builds' suites, or
// ctest -j) never share a file. Not thread-safe to destroy while another
// thread writes into it.
#ifndef HANDLIFT_TESTS_SCOPED_TEMP_DIR_H_
#define HANDLIFT_TESTS_SCOPED_TEMP_DIR_H_

#include <gtest/gtest.h>
#include <stdlib.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <string_view>
#include <system_error>

namespace handlift {

class ScopedTempDir {
 public:
  // `prefix` names the directory (prefix_XXXXXX) so a leftover one, from a
  // run killed before its destructors ran, says which test it was.
  explicit ScopedTempDir(std::string_view prefix = "handlift_test") {
    std::string pattern = ::testing::TempDir();
    if (!pattern.empty() && pattern.back() != '/') pattern += '/';
    pattern.append(prefix).append("_XXXXXX");
    path_ = pattern;
    if (::mkdtemp(path_.data()) == nullptr) {
      // Nothing a test writes could work; say where rather than fail later.
      std::perror(("mkdtemp " + pattern).c_str());
      std::abort();
    }
  }
  ~ScopedTempDir() {
    std::error_code ignored;  // best effort: a test that failed may hold files open
    std::filesystem::remove_all(path_, ignored);
  }
  ScopedTempDir(const ScopedTempDir&) = delete;
  ScopedTempDir& operator=(const ScopedTempDir&) = delete;

  const std::string& path() const { return path_; }
  // path()/name.
  std::string File(std::string_view name) const { return path_ + "/" + std::string(name); }

 private:
  std::string path_;
};

}  // namespace handlift

#endif  // HANDLIFT_TESTS_SCOPED_TEMP_DIR_H_
