// Whole-file reads and atomic whole-file writes. The CSV and JSON readers are
// built on these so that parsing never goes through an iostream per field.
#ifndef HANDLIFT_IO_FILE_H_
#define HANDLIFT_IO_FILE_H_

#include <cstddef>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace handlift::io {

// The bytes of the file at `path`. NotFound if it does not exist,
// InvalidArgument if it is not a regular file or cannot be read; the message
// names the path and the OS error.
absl::StatusOr<std::string> ReadFile(const std::string& path);

// A read-only view of a whole file, memory-mapped (no copy, pages populated
// up front): the way to read large CSV files. Move-only; the view is valid
// while the object lives. Errors as ReadFile().
class FileContents {
 public:
  static absl::StatusOr<FileContents> Open(const std::string& path);
  FileContents(FileContents&& other) noexcept;
  FileContents& operator=(FileContents&& other) noexcept;
  FileContents(const FileContents&) = delete;
  FileContents& operator=(const FileContents&) = delete;
  ~FileContents();

  absl::string_view data() const { return {data_, size_}; }

 private:
  FileContents() = default;
  const char* data_ = nullptr;
  size_t size_ = 0;
  bool mapped_ = false;  // else data_ points into fallback_
  std::string fallback_;
};

// Writes a file atomically: appends go to a temporary file beside `path`,
// Commit() renames it over `path`, so readers never see a half-written file.
// Destroying an uncommitted writer removes the temporary file. Not
// thread-safe. Errors: InvalidArgument naming the path and the OS error.
class FileWriter {
 public:
  static absl::StatusOr<std::unique_ptr<FileWriter>> Create(const std::string& path);
  ~FileWriter();
  FileWriter(const FileWriter&) = delete;
  FileWriter& operator=(const FileWriter&) = delete;

  absl::Status Append(absl::string_view data);
  // Closes and renames. Reports the first error of any Append() as well.
  absl::Status Commit();

 private:
  FileWriter(std::string path, std::string tmp, int fd)
      : path_(std::move(path)), tmp_(std::move(tmp)), fd_(fd) {}
  std::string path_, tmp_;
  int fd_ = -1;
  absl::Status status_;
};

// FileWriter: Create, one Append, Commit.
absl::Status WriteFile(const std::string& path, absl::string_view content);

}  // namespace handlift::io

#endif  // HANDLIFT_IO_FILE_H_
