// Starting a child process from a test that runs gRPC.
#ifndef HANDLIFT_TESTS_SPAWN_PROCESS_H_
#define HANDLIFT_TESTS_SPAWN_PROCESS_H_

#include <spawn.h>
#include <unistd.h>

#include <string>
#include <vector>

extern char** environ;

namespace handlift {

// Runs args[0] (a path) with `args`, this process's environment, `stdout_fd`
// and `stderr_fd` (when >= 0) as its stdout and stderr, and no other file
// descriptor of this process's: a server holding, say, a death test's pipe
// would keep its parent waiting for as long as the server lives. The pid, or
// -1. The caller still owns (and closes) the descriptors it passed.
//
// posix_spawn, not fork: gRPC's pthread_atfork handlers would pause this
// process's gRPC threads around every fork (stalling the code under test for
// seconds), and glibc's posix_spawn runs no atfork handlers.
inline pid_t SpawnProcess(std::vector<std::string> args, int stdout_fd, int stderr_fd) {
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  if (stdout_fd >= 0) posix_spawn_file_actions_adddup2(&actions, stdout_fd, STDOUT_FILENO);
  if (stderr_fd >= 0) posix_spawn_file_actions_adddup2(&actions, stderr_fd, STDERR_FILENO);
  posix_spawn_file_actions_addclosefrom_np(&actions, STDERR_FILENO + 1);
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = -1;
  if (posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ) != 0) pid = -1;
  posix_spawn_file_actions_destroy(&actions);
  return pid;
}

}  // namespace handlift

#endif  // HANDLIFT_TESTS_SPAWN_PROCESS_H_
