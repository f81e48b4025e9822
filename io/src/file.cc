#include "handlift/io/file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <utility>

#include "absl/strings/str_cat.h"

namespace handlift::io {
namespace {

std::string OsError(int err) { return std::strerror(err); }

// Opens `path` for reading and checks that it is a regular file.
absl::StatusOr<int> OpenRegular(const std::string& path, size_t* size) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    const std::string msg = absl::StrCat(path, ": cannot open: ", OsError(err));
    return err == ENOENT ? absl::NotFoundError(msg) : absl::InvalidArgumentError(msg);
  }
  struct stat st;
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    return absl::InvalidArgumentError(absl::StrCat(path, ": not a regular file"));
  }
  *size = static_cast<size_t>(st.st_size);
  return fd;
}

absl::Status ReadAll(int fd, const std::string& path, std::string* out) {
  size_t done = 0;
  while (true) {
    if (done == out->size()) out->resize(out->size() + 65536);  // file grew or size unknown
    const ssize_t n = ::read(fd, out->data() + done, out->size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      return absl::InvalidArgumentError(absl::StrCat(path, ": read failed: ", OsError(errno)));
    }
    if (n == 0) break;
    done += static_cast<size_t>(n);
  }
  out->resize(done);
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  size_t size = 0;
  absl::StatusOr<int> fd = OpenRegular(path, &size);
  if (!fd.ok()) return fd.status();
  std::string content(size, '\0');
  absl::Status s = ReadAll(*fd, path, &content);
  ::close(*fd);
  if (!s.ok()) return s;
  return content;
}

absl::StatusOr<FileContents> FileContents::Open(const std::string& path) {
  size_t size = 0;
  absl::StatusOr<int> fd = OpenRegular(path, &size);
  if (!fd.ok()) return fd.status();
  FileContents c;
  if (size > 0) {
    void* p = ::mmap(nullptr, size, PROT_READ, MAP_PRIVATE | MAP_POPULATE, *fd, 0);
    if (p != MAP_FAILED) {
      ::madvise(p, size, MADV_SEQUENTIAL);
      c.data_ = static_cast<const char*>(p);
      c.size_ = size;
      c.mapped_ = true;
      ::close(*fd);
      return c;
    }
  }
  // Empty files and files that cannot be mapped (e.g. some pseudo files).
  absl::Status s = ReadAll(*fd, path, &c.fallback_);
  ::close(*fd);
  if (!s.ok()) return s;
  c.data_ = c.fallback_.data();
  c.size_ = c.fallback_.size();
  return c;
}

FileContents::FileContents(FileContents&& other) noexcept { *this = std::move(other); }

FileContents& FileContents::operator=(FileContents&& other) noexcept {
  if (this == &other) return *this;
  if (mapped_) ::munmap(const_cast<char*>(data_), size_);
  mapped_ = std::exchange(other.mapped_, false);
  fallback_ = std::move(other.fallback_);
  size_ = std::exchange(other.size_, 0);
  data_ = mapped_ ? other.data_ : fallback_.data();
  other.data_ = nullptr;
  return *this;
}

FileContents::~FileContents() {
  if (mapped_) ::munmap(const_cast<char*>(data_), size_);
}

absl::StatusOr<std::unique_ptr<FileWriter>> FileWriter::Create(const std::string& path) {
  static std::atomic<int> counter{0};
  std::string tmp = absl::StrCat(path, ".tmp.", ::getpid(), ".", counter++);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": cannot create: ", OsError(errno)));
  }
  return std::unique_ptr<FileWriter>(new FileWriter(path, std::move(tmp), fd));
}

FileWriter::~FileWriter() {
  if (fd_ >= 0) {
    ::close(fd_);
    ::unlink(tmp_.c_str());
  }
}

absl::Status FileWriter::Append(absl::string_view data) {
  if (!status_.ok()) return status_;
  if (fd_ < 0) return absl::FailedPreconditionError(absl::StrCat(path_, ": already committed"));
  size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd_, data.data() + done, data.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      status_ = absl::InvalidArgumentError(absl::StrCat(path_, ": write failed: ", OsError(errno)));
      return status_;
    }
    done += static_cast<size_t>(n);
  }
  return absl::OkStatus();
}

absl::Status FileWriter::Commit() {
  if (fd_ < 0) return absl::FailedPreconditionError(absl::StrCat(path_, ": already committed"));
  const int fd = std::exchange(fd_, -1);
  if (::close(fd) != 0 && status_.ok()) {
    status_ = absl::InvalidArgumentError(absl::StrCat(path_, ": write failed: ", OsError(errno)));
  }
  if (status_.ok() && std::rename(tmp_.c_str(), path_.c_str()) != 0) {
    status_ = absl::InvalidArgumentError(absl::StrCat(path_, ": cannot replace: ", OsError(errno)));
  }
  if (!status_.ok()) ::unlink(tmp_.c_str());
  return status_;
}

absl::Status WriteFile(const std::string& path, absl::string_view content) {
  absl::StatusOr<std::unique_ptr<FileWriter>> w = FileWriter::Create(path);
  if (!w.ok()) return w.status();
  if (absl::Status s = (*w)->Append(content); !s.ok()) return s;
  return (*w)->Commit();
}

}  // namespace handlift::io
